# The look of a 4-point star filter in front of the lens (the paper's Fig. 9): the depth-aware
# method with a cross-screen texture of thin, long streaks.
description: Depth-aware stars with a 4-point star-filter texture (paper Fig. 9)
extends: default
nodes:
  render:
    params:
      texture: star-filter-4
      size_fraction: 0.4        # long streaks, as a cross-screen filter draws them
