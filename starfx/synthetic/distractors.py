"""Labelled night scenes with every kind of distractor a real night photo has, and known truth.

Each scene is a ``LabelledPair``: a stereo scene of ``starfx.synthetic.scenes`` (its lamps become
the labelled lights) with more lights and the bright things that are not light sources painted
into both views by ``starfx.synthetic.painter``, which says what each looks like and how it is
labelled.
"""

from __future__ import annotations

from collections.abc import Callable

from starfx.evaluation.labels import LabelledPair
from starfx.synthetic import LAMP_SPECS, Scene, scenes
from starfx.synthetic.layout import LED_WHITE, SODIUM
from starfx.synthetic.painter import AMBER, HEADLIGHT, Painter

_HALOGEN = (1.0, 0.86, 0.62)
_RED_RIM = (230.0, 40.0, 30.0)

# The synthetic street's lamp fixtures (``synthetic.LAMP_SPECS``, in ``Scene.lamps`` order).
_FIXTURE_KINDS = {
    "street": "street-lamp",
    "signal_top": "signal",
    "signal_bottom": "signal",
    "walk": "signal",
    "scooter": "tail-light",
    "mast": "other-light",
    "bracket": "wall-lamp",
    "motorbike": "headlight",
}
_CLASS_KINDS = {
    "yellow": "street-lamp",
    "red": "tail-light",
    "green": "signal",
    "others": "street-lamp",
}


def _synthetic_kinds(scene: Scene) -> list[str]:
    """Kinds of the synthetic street's lamps by their fixture (else by colour class)."""
    if len(LAMP_SPECS) == len(scene.lamps):
        return [_FIXTURE_KINDS[spec.fixture] for spec in LAMP_SPECS]
    return [_CLASS_KINDS[lamp.color_class] for lamp in scene.lamps]


def synthetic_street_distractors() -> LabelledPair:
    """The synthetic night street (hand-held match) with two oncoming cars, oval lamps and
    every kind of distractor."""
    scene = scenes.synthetic_scene(True)
    p = Painter(scene, _synthetic_kinds(scene), seed=11)
    # an oncoming car in the left lane and a far one in the middle, each with its plate and
    # the wet-road reflections of its headlights
    p.car_front(480, 615, 200, 7.0, (26.0, 30.0, 40.0), 0.8, reflection_drop=75)
    p.car_front(590, 455, 110, 4.0, (40.0, 34.0, 30.0), 0.5, reflection_drop=45, colour=_HALOGEN)
    # motion-blurred lamps: the camera moved during the exposure
    p.light("street-lamp", 560, 40, 4.5, SODIUM, 0.7, None, 2.0, 25)
    p.light("street-lamp", 860, 40, 4.0, LED_WHITE, 0.5, None, 1.7, -35)
    p.light("headlight", 1162, 720, 5.0, HEADLIGHT, 0.9, None, 1.8)
    # glints on car bodies and on the wet road
    p.glint(870, 445, 12, irregular=True)
    p.glint(940, 432, 9, irregular=False)
    p.glint(470, 352, 8, irregular=False)
    p.glint(480, 580, 10, irregular=True)
    p.glint(760, 640, 9, irregular=True)
    # reflections of lamps in a rear window and a windscreen
    p.streak(1000, 383, 7, 22, SODIUM)
    p.streak(515, 566, 6, 16, HEADLIGHT)
    # retroreflective signs on posts (with reflectors on the posts), more reflectors
    p.sign(180, 330, 22, diamond=True, post_rgb=(60.0, 60.0, 64.0))
    p.sign(760, 260, 20, diamond=False, post_rgb=(60.0, 60.0, 64.0))
    p.reflector(143, 580, 3.5, _RED_RIM)
    p.reflector(1005, 480, 3.0, AMBER)
    p.reflector(1120, 480, 3.0, AMBER)
    # lit windows on the facades
    p.window(1040, 55, 30, 45)
    p.window(300, 150, 30, 45)
    return p.finish("synthetic street distractors")


def motorcycle_distractors() -> LabelledPair:
    """The Middlebury motorcycle at night (hand-held match, six of its lamps) with two car fronts,
    oval lamps, reflections in the shiny floor and every kind of distractor."""
    scene = scenes.motorcycle_scene(True, lamp_count=6)
    p = Painter(scene, [_CLASS_KINDS[lamp.color_class] for lamp in scene.lamps], seed=12)
    p.car_front(650, 455, 140, 5.0, (30.0, 32.0, 44.0), 0.7, reflection_drop=None)
    p.car_front(245, 462, 110, 4.0, (44.0, 40.0, 36.0), 0.5, reflection_drop=None, colour=_HALOGEN)
    # the two floor lamps' reflections, right below them at their disparity
    for lamp in scene.lamps[2:4]:
        y = lamp.y + 4.0 * lamp.radius_px + 2.4 * lamp.radius_px
        p.reflection_below(lamp.x, y, lamp.radius_px, lamp.rgb, lamp.disparity)
    p.light("street-lamp", 380, 100, 4.0, SODIUM, 0.6, None, 2.0, 20)
    p.light("street-lamp", 520, 45, 4.0, LED_WHITE, 0.8, None, 1.7, -30)
    p.light("headlight", 30, 150, 5.0, HEADLIGHT, 0.9, None, 1.8, 75)
    p.glint(650, 420, 11, irregular=True)
    p.glint(250, 330, 10, irregular=True)
    p.glint(478, 176, 8, irregular=False)
    p.glint(245, 434, 8, irregular=False)
    p.streak(430, 190, 6, 18, SODIUM)
    p.sign(700, 300, 20, diamond=False, post_rgb=(70.0, 70.0, 74.0))
    p.sign(90, 70, 22, diamond=True, post_rgb=(70.0, 70.0, 74.0))
    p.window(200, 55, 30, 45)
    p.window(700, 50, 30, 45)
    return p.finish("motorcycle distractors")


DISTRACTOR_SCENES: dict[str, Callable[[], LabelledPair]] = {
    "synthetic street distractors": synthetic_street_distractors,
    "motorcycle distractors": motorcycle_distractors,
}
