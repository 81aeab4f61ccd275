# The paper's method, stage by stage (Sect. 3: features and self-calibrated stereo; Sect. 4:
# highlights, colour, luminance; Sect. 5: rendering), made for real photos: highlights found
# where a PNG or JPEG actually clips, with shape tests lamps pass, and star sizes from depth
# checked against each light's own photometric evidence; a lone shot's lights found by the
# fitted light model. `-p paper` is the method as published. Every param a node does not list keeps its implementation's default;
# `starfx list` names the implementations; `starfx list STAGE` gives their params.
description: Star effects for real night photos, depth-aware star sizes
nodes:
  features:
    stage: features
    impl: orb
    inputs: [base, match]
    params:
      n_features: 5000
      fast_threshold: 20
      stretch_percentiles: [0.5, 99.5]   # contrast stretch of dark night images first
      max_side_px: 1600         # larger images are shrunk to find features (0: never)
  calibration:
    stage: calibration
    impl: align-rows          # the paper's Hartley rectification: impl: hartley
    inputs: [base, match, features]
    params:
      ratio: 0.8                # Eq. 3: T_distance
      cross_x_fraction: 0.15    # Eq. 3: T_cross,x = 0.15 * N_cols
      cross_y_fraction: 0.01    # Eq. 3: T_cross,y = 0.01 * N_rows
      ransac_threshold_px: 1.0
      on_depth_failure: fallback  # or error: a pair without depth fails instead
  disparity:
    stage: disparity
    impl: sgbm                # SGM [5]; also sgbm-3way, bm
    inputs: [base, match, calibration]
    params:
      block_size: 5
      uniqueness: 15            # % the best cost must beat the second best by
      lr_tolerance_px: 1.0      # left-right check; 0 turns it off
      hole_pass_factor: 3       # holes looked up in a match at 1/3 size (0: not)
      colour: auto              # match on rgb, or on luma when the photo is noisy; or rgb, luma
      working_scale: 1.0        # match at this share of full size at most,
      working_max_side_px: 896  #   and at most this long a side (0: no limit)
  filtering:
    stage: filtering
    # Edge-aware weighted-least-squares smoothing guided by the base image; the paper's joint
    # bilateral filter is impl: joint-bilateral (diameter_px 9, sigma_color 25, sigma_space_px 9).
    # `starfx eval depth --set filtering.impl=joint-bilateral` compares them.
    impl: wls
    inputs: [base, disparity]
    params:
      smoothness: 500.0
      sigma_color: 1.5
      fill: occlusion           # holes: occlusion, smooth or none
      fill_smoothness: 2000.0   # how far the smooth fill reaches (FGS lambda)
  highlights:
    stage: highlights
    impl: lights              # the paper's Eq. 4-5 as published: impl: paper
    inputs: [base]
    params:
      clip_level: auto          # Eq. 4 where the image clips: 0.96 x its white level (or a number)
      min_glow: 0.1             # glare 2-4 px out under 10 % of the way from background to clip
      max_elongation: 4.0       # Eq. 5 by second moments: oval and motion-blurred lamps pass
      max_rectangularity: 0.9   # boxes (lit windows, plates, signs) are no lamps
      min_radius_px: 1.5        # Eq. 5: 2 < R_S; a JPEG's small lamp cores shrink
      max_radius_fraction: 0.04 # Eq. 5: R_S < 0.04 * N_cols
  color:
    stage: color
    impl: paper
    inputs: [base, highlights]
    params:
      neighbourhood_factor: 1.5 # Eq. 8: disc of radius 1.5 * R_S
  luminance:
    stage: luminance
    impl: photometric         # Eq. 11 alone: impl: paper
    inputs: [base, highlights, color, filtering]
    params:
      normalise: pair           # strongest star of each pair at strongest_luminance; or none
      strongest_luminance: 1.5
      compression: 0.4          # the others as (V / V_max)^0.4: far lamps stay visible
      c_intensity: 1.0          # Eq. 11: C_intensity, a strength on top of the normalisation
      color_weights: {red: 0.3, yellow: 1.0, green: 0.4, others: 0.2}   # Eq. 9
      hue_classes:              # Eq. 10 with sodium lamps (25-40 deg) as yellow
        - [red, 0.0, 25.0]
        - [yellow, 25.0, 75.0]
        - [green, 75.0, 165.0]
        - [red, 330.0, 360.0]
      min_evidence: 0.05        # clipped area per d^2 under 5 % of the pair's median: a glint
      depth_trust: 4.0          # depth rules within 4 x of the photometric estimate
      ring_inner_factor: 1.0    # d: a percentile of the filtered disparity in the ring
      ring_outer_factor: 3.0    #   from 1 x to 3 x R_S around the region,
      ring_percentile: 75.0     #   high, as what lies behind a lamp is farther
      halo_level: 0.5           # no depth at all: d guessed from the halo (monocular)
      halo_max_radius_fraction: 0.05
      monocular_disparity_per_halo_px: 2.0
  render:
    stage: render
    impl: eq12                # in linear light: impl: linear (its own params, exposure etc.)
    inputs: [base, highlights, color, luminance]
    params:
      texture: aperture-6
      size_fraction: 0.3
      strength: 1.0
# A lone shot (a photo with no match: no depth) runs these changes: a phone's, an action
# camera's or a web photo's lights found by the fitted light model (`starfx eval lightmodel`),
# which finds signals clipped in one channel and lamps of a few pixels, the lights it is unsure
# of given a small star only.
lone:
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
