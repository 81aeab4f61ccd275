# The paper's exact method (Sect. 3: features and self-calibrated stereo; Sect. 4: highlights,
# colour, luminance; Sect. 5: rendering): the default pipeline with the paper's highlights
# (Eq. 4-5) and luminance (Eq. 9-11) at the paper's values; its features, calibration,
# disparity, filtering, colour and render nodes are the default's. `-p paper`.
description: The paper's method as published, depth-aware star sizes by Eq. 4-12
extends: default
nodes:
  highlights:
    impl: paper
    params:
      clip_level: 1.0           # Eq. 4: R = G = B = G_max (JPEG clipping at 250: 0.98)
      max_aspect: 1.5           # Eq. 5: lambda_S < 1.5
      min_radius_px: 2.0        # Eq. 5: 2 < R_S
      max_radius_fraction: 0.03 # Eq. 5: R_S < 0.03 * N_cols
  luminance:
    impl: paper
    params:
      c_intensity: 1.0          # Eq. 11: C_intensity
      color_weights: {red: 0.3, yellow: 1.0, green: 0.4, others: 0.2}   # Eq. 9
      hue_classes:              # Eq. 10: [class, from_deg, to_deg)
        - [red, 0.0, 30.0]
        - [yellow, 30.0, 75.0]
        - [green, 75.0, 165.0]
        - [red, 330.0, 360.0]
      ring_inner_factor: 1.0    # d: a percentile of the filtered disparity in the ring
      ring_outer_factor: 3.0    #   from 1 x to 3 x R_S around the region,
      ring_percentile: 75.0     #   high, as what lies behind a lamp is farther
      halo_level: 0.5           # no depth at all: d guessed from the halo (monocular)
      halo_max_radius_fraction: 0.05
      monocular_disparity_per_halo_px: 2.0
