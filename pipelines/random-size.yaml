# Baseline of the paper's Fig. 8 (bottom left): the paper's highlights, colours and rendering,
# but star sizes drawn at random instead of from depth (Eq. 11 with a random d). Near and far
# lamps look alike: the "false logic" the paper points out.
description: Baseline, the paper's stars with random sizes and no depth (paper Fig. 8)
extends: default
nodes:
  luminance:
    impl: random
    inputs: [highlights, color]
    params:
      seed: 0                   # the same draw on every run
      min_disparity_percent: 0.5
      max_disparity_percent: 2.5
      c_intensity: 1.0          # Eq. 11: C_intensity
