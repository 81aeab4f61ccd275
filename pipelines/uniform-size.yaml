# Baseline of the paper's Fig. 8 (top right): uniform-size stars the tutorials' way. Every
# overexposed region of Eq. 4 gets the same white star: no Eq. 5 filter (so blown-out windows,
# sign strips and sparkles get stars too), no colour (the clipped cores have none) and no depth.
# The depth nodes still run, so A/B runs line up node by node with the default pipeline.
description: Baseline, uniform-size white stars on every overexposed region (paper Fig. 8)
extends: default
nodes:
  highlights:
    impl: all-overexposed
    params:
      clip_level: 1.0           # Eq. 4: R = G = B = G_max
  color:
    impl: white
    inputs: [highlights]
  luminance:
    impl: uniform
    inputs: [highlights]
    params:
      value: 4.0                # V_S of every star, in units of full scale
