description: Principal lights and non-sources of the Oxford RobotCar night pairs (left images), positions in base-image pixels
pairs:
  "00001":
    lights:
      - {x: 1006, y: 136, kind: street-lamp, radius_px: 18}   # near sodium lamp, right
      - {x: 622, y: 296, kind: street-lamp}                   # mid lamp, left
      - {x: 755, y: 360, kind: street-lamp}                   # mid lamp, right
      - {x: 677, y: 381, kind: street-lamp}                   # farther lamp
      - {x: 327, y: 521, kind: tail-light}                    # bicycle rear light (orange-red, R/G clipped)
      # lamps on the building hoarding (the packed ones at x 808-829, 10 px apart, merge: left out)
      - {x: 839, y: 443, kind: wall-lamp}
      - {x: 852, y: 443, kind: wall-lamp}
      - {x: 865, y: 442, kind: wall-lamp}
      - {x: 880, y: 442, kind: wall-lamp}
      - {x: 897, y: 441, kind: wall-lamp}
      - {x: 918, y: 441, kind: wall-lamp}
      - {x: 941, y: 440, kind: wall-lamp}
    non_sources:
      - {x: 948, y: 240, kind: other, radius_px: 22}          # lit scaffold sheeting (red channel clipped)
      - {x: 1045, y: 152, kind: glint}                        # specular streak on the lamp post
      - {x: 857, y: 483, kind: reflection}                    # glow of the hoarding lamps on the barrier
  "00094":
    lights:
      - {x: 406, y: 25, kind: street-lamp, radius_px: 22}     # near lamp, top (core 43x35)
      - {x: 785, y: 248, kind: street-lamp, radius_px: 11}
      - {x: 1224, y: 246, kind: street-lamp, radius_px: 14}
      - {x: 713, y: 328, kind: street-lamp}
      - {x: 718, y: 368, kind: street-lamp}
      - {x: 700, y: 385, kind: street-lamp}
      - {x: 697, y: 403, kind: street-lamp}                   # far lamp, elongated core
      - {x: 546, y: 413, kind: signal}                        # red traffic signal
      - {x: 846, y: 534, kind: headlight, radius_px: 19}      # black car, left headlight
      - {x: 976, y: 543, kind: headlight, radius_px: 15}      # black car, right headlight
      - {x: 735, y: 484, kind: headlight, radius_px: 12}      # second oncoming car
      - {x: 655, y: 456, kind: headlight, radius_px: 13}      # oncoming vehicle, far lane
      - {x: 680, y: 470, kind: headlight, radius_px: 11}
      - {x: 589, y: 452, kind: tail-light}                    # car ahead, left lane
      - {x: 613, y: 453, kind: tail-light}
    non_sources:
      - {x: 920, y: 568, kind: plate, radius_px: 30}          # licence plate of the black car (x 892-948)
      - {x: 678, y: 503, kind: reflection, radius_px: 12}     # wet-road reflection of the oncoming headlights
      - {x: 1151, y: 591, kind: glint}                        # red parked car, right edge
      - {x: 1141, y: 638, kind: glint, radius_px: 14}
      - {x: 1196, y: 707, kind: glint}
      - {x: 27, y: 125, kind: window, radius_px: 14}          # lit windows, left facade
      - {x: 27, y: 94, kind: window, radius_px: 12}
      - {x: 28, y: 70, kind: window, radius_px: 12}
      - {x: 133, y: 98, kind: window, radius_px: 12}
      - {x: 137, y: 152, kind: window, radius_px: 12}
      - {x: 223, y: 154, kind: window}
      - {x: 221, y: 174, kind: window}
      - {x: 220, y: 207, kind: window, radius_px: 12}
      - {x: 218, y: 235, kind: window}
  "00701":
    lights:
      - {x: 1181, y: 33, kind: wall-lamp, radius_px: 24}      # near wall lamp, top right (smeared core 35x56)
      - {x: 912, y: 207, kind: wall-lamp, radius_px: 14}
      - {x: 805, y: 291, kind: wall-lamp, radius_px: 14}      # core elongated 10x31
      - {x: 747, y: 324, kind: wall-lamp}
      - {x: 712, y: 345, kind: wall-lamp}
      - {x: 691, y: 359, kind: wall-lamp}
      - {x: 676, y: 365, kind: wall-lamp}
      - {x: 617, y: 365, kind: wall-lamp, radius_px: 11}
      - {x: 603, y: 379, kind: wall-lamp}
      - {x: 295, y: 19, kind: wall-lamp, radius_px: 18}       # near wall lamp, top left (cut by the frame)
      - {x: 501, y: 254, kind: wall-lamp}
      - {x: 517, y: 295, kind: wall-lamp}
      - {x: 572, y: 363, kind: street-lamp}
      - {x: 677, y: 398, kind: other-light, radius_px: 18}    # far bright light, smeared 19x35 core
      - {x: 733, y: 449, kind: headlight, radius_px: 12}      # oncoming car
      - {x: 768, y: 450, kind: headlight, radius_px: 13}
      - {x: 594, y: 435, kind: headlight, radius_px: 12}      # far oncoming car
      - {x: 608, y: 458, kind: tail-light}                    # blue car ahead
      - {x: 686, y: 460, kind: tail-light}
    non_sources:
      - {x: 753, y: 488, kind: reflection, radius_px: 32}     # wet-road reflection of the oncoming headlights (x 717-802)
      - {x: 726, y: 530, kind: reflection, radius_px: 16}
      - {x: 729, y: 560, kind: reflection, radius_px: 20}
      - {x: 650, y: 482, kind: plate, radius_px: 24}          # rear plate / bumper of the blue car, clipped
      - {x: 343, y: 440, kind: glint}                         # parked cars, left
      - {x: 336, y: 478, kind: glint}
      - {x: 287, y: 502, kind: glint, radius_px: 14}
      - {x: 396, y: 563, kind: glint}
      - {x: 455, y: 475, kind: glint}
      - {x: 461, y: 484, kind: glint}
      - {x: 1220, y: 176, kind: window, radius_px: 12}        # lit windows, right facade
      - {x: 1220, y: 203, kind: window, radius_px: 12}
      - {x: 1074, y: 119, kind: window}
      - {x: 1135, y: 273, kind: window}
