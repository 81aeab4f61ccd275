"""Deterministic synthetic night-street stereo pair with known truth.

The scene is a street at night seen by a pinhole camera: focal length = image width in px,
principal point at the image centre, horizon at 42 % of the height, camera 1.5 m above the
ground. The match camera is displaced to the RIGHT of the base camera, so a scene point at base
column x appears at ideal (rectified) match column x - d with d = f * B / Z > 0. The baseline B
is chosen such that the ground plane reaches d = 0.06 * width at the bottom row; the sky sits at
d ~ 3 px (at 1200 x 800).

Geometry is a stack of planar layers ordered far to near. Each layer has an RGB texture and a
coverage mask defined in the base frame, plus a disparity plane d = a + b*x + c*y over base
pixels: sky, a far skyline closing the street, the ground (road, sidewalks, markings, light
pools; d grows linearly toward the bottom), a facade on each side receding along the street
(d linear in x, with gaps between buildings), parked cars, a scooter, a motorbike, street
furniture and the lamp fixtures (poles, signal housings, brackets). Both views are rendered by
inverse-mapping every layer and keeping the nearest one per pixel (z-test on disparity), so
occlusions are exact and disoccluded match pixels show whatever layer lies behind. The base
z-buffer is the truth disparity map, which is defined everywhere because the sky covers all.

Twelve lamps (4 sodium yellow, 3 red, 2 green, 3 bluish-white LED) sit at distinct depths. Each
has a core disc that is exactly (255, 255, 255) in both views and a bloom of the lamp's colour
that is blended in around the lamp's image position in each view, i.e. it moves with the lamp's
disparity; the truth disparity within 3 core radii of a lamp is the lamp's. Lamp.x/y is the exact
centroid of the core's saturated pixels in the base image.

Apart from lamp cores the base image is capped at 254, except for deliberate distractors that a
highlight filter (paper Eq. 5) must reject: a lit sign strip (elongated), a blown-out shop window
(too large) and three hot pixels (too small; at the same sensor positions in both views).

The hand-held misalignment is a homography (roll and zoom about the image centre, then a
vertical shift) applied to the ideal match with cv2.warpPerspective: a point p of the ideal match
lands at match_homography @ p in the match.

Photometric chain per view: composite layers -> lens blur -> lamp glow -> (match only: warp)
-> sensor noise -> cap at 254 -> paint blown-out regions 255 -> hot pixels.
"""

from __future__ import annotations

from starfx.synthetic.camera import hand_held_homography
from starfx.synthetic.exposure import GLOW_EXTENT_RADII, blend_glow
from starfx.synthetic.layout import LAMP_SPECS
from starfx.synthetic.scene import Lamp, Scene, night_scene

__all__ = [
    "GLOW_EXTENT_RADII",
    "LAMP_SPECS",
    "Lamp",
    "Scene",
    "blend_glow",
    "hand_held_homography",
    "night_scene",
]
