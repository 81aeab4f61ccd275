# Single night photos from any camera (phones, action cameras, small web photos): the default
# pipeline with highlights found by the fitted light model (`starfx eval lightmodel`), which
# finds signals clipped in one channel and lamps of a few pixels, and gives the lights it is
# unsure of a small star only.
extends: default
description: Star effects for night photos from any camera, highlights by the light model
nodes:
  highlights:
    impl: light-sources
    params:
      min_probability: 0.2      # bright cores the light model deems less likely sources: no star
      max_lights: 100           # the likeliest first
      spacing_fraction: 0.01    # a core this near a likelier light (share of the width): none
  luminance:
    params:
      compression: 0.1          # without depth, the sure lights' stars near one size
      sure_probability: 0.7     # less likely sources get a small star,
      unsure_luminance: 0.12    #   of at most this V_S
