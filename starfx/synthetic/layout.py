"""Where everything in the synthetic street stands, in metres: the lamps and their fixtures,
the buildings, walls and road, the shape of a parked car."""

from __future__ import annotations

from dataclasses import dataclass

SKY_Z_M = 93.0
FAR_Z_M = 70.0
LEFT_WALL_X_M = -4.0
RIGHT_WALL_X_M = 5.0
ROAD_X_M = (-2.8, 3.2)

SODIUM = (1.0, 0.75, 0.2)
_SODIUM_DEEP = (1.0, 0.72, 0.18)
_SIGNAL_RED = (1.0, 0.12, 0.06)
_TAIL_RED = (1.0, 0.16, 0.1)
_BEACON_RED = (1.0, 0.2, 0.12)
_SIGNAL_GREEN = (0.15, 1.0, 0.4)
_WALK_GREEN = (0.25, 1.0, 0.35)
LED_WHITE = (0.6, 0.8, 1.0)
_LED_COOL = (0.62, 0.76, 1.0)
_HEADLIGHT = (0.7, 0.85, 1.0)


@dataclass(frozen=True)
class LampSpec:
    # "street", "signal_top", "signal_bottom", "walk", "bracket", "mast", "scooter", "motorbike"
    fixture: str
    x_m: float
    height_m: float
    z_m: float
    rgb: tuple[float, float, float]


# Positions are chosen so that, at 1200 x 800, the disparities within each colour class differ
# by >= 3.5 px and no lamp sits in front of a nearer surface or near another lamp's glow.
LAMP_SPECS = (
    LampSpec("street", -3.3, 5.0, 17.5, SODIUM),
    LampSpec("street", -3.3, 5.0, 32.9, _SODIUM_DEEP),
    LampSpec("street", 4.0, 5.5, 23.3, SODIUM),
    LampSpec("street", 4.0, 5.5, 56.0, _SODIUM_DEEP),
    LampSpec("signal_top", 4.0, 3.0, 10.0, _SIGNAL_RED),
    LampSpec("scooter", 1.0, 0.9, 14.0, _TAIL_RED),
    LampSpec("mast", 0.3, 13.2, 65.0, _BEACON_RED),
    LampSpec("signal_bottom", -3.0, 4.5, 40.0, _SIGNAL_GREEN),
    LampSpec("walk", -3.2, 2.6, 10.8, _WALK_GREEN),
    LampSpec("bracket", -3.46, 3.2, 8.5, LED_WHITE),
    LampSpec("motorbike", -1.5, 1.0, 6.2, _HEADLIGHT),
    LampSpec("bracket", 4.5, 4.2, 15.6, _LED_COOL),
)


@dataclass(frozen=True)
class Building:
    z_start_m: float  # near corner, along the street
    z_end_m: float
    roof_m: float
    wall_rgb: tuple[float, float, float]
    block_courses: bool  # masonry joints, else smooth plaster
    lit_fraction: float  # share of lit windows


LEFT_BUILDINGS = (
    Building(3.0, 14.0, 13.0, (64, 42, 34), True, 0.35),
    Building(14.8, 24.0, 16.0, (50, 50, 54), False, 0.45),
    Building(26.0, 38.0, 11.0, (60, 54, 44), True, 0.3),
    Building(38.0, 46.0, 19.0, (38, 40, 46), False, 0.5),
)
RIGHT_BUILDINGS = (
    Building(3.0, 10.0, 12.0, (52, 48, 46), False, 0.4),
    Building(10.0, 19.0, 14.0, (62, 40, 32), True, 0.35),
    Building(21.0, 33.0, 18.0, (46, 48, 56), False, 0.45),
    Building(33.0, 52.0, 10.0, (58, 52, 42), True, 0.3),
)


def fixture_parts(spec: LampSpec) -> list[tuple]:
    """Pole, housing or vehicle around a lamp, in metres (see _flat_object_layer)."""
    x, h = spec.x_m, spec.height_m
    metal = (34.0, 34.0, 37.0)
    housing = (22.0, 22.0, 20.0)
    if spec.fixture == "street":
        pole_x = x - 0.5 if x < 0 else x + 0.6
        return [
            ("rect", (pole_x - 0.07, pole_x + 0.07, 0.0, h + 0.37), metal),
            ("rect", (min(pole_x, x), max(pole_x, x), h + 0.3, h + 0.37), metal),
            (
                "poly",
                (
                    (x - 0.4, h + 0.12),
                    (x + 0.4, h + 0.12),
                    (x + 0.3, h + 0.34),
                    (x - 0.3, h + 0.34),
                ),
                (46.0, 46.0, 50.0),
            ),
        ]
    if spec.fixture in ("signal_top", "signal_bottom"):
        # three lenses 0.33 m apart; the lit one is at the top (red) or bottom (green)
        top = h + 0.2 if spec.fixture == "signal_top" else h + 0.86
        unlit = [(45.0, 32.0, 8.0), (8.0, 40.0, 20.0)]
        if spec.fixture == "signal_bottom":
            unlit = [(50.0, 8.0, 8.0), (45.0, 32.0, 8.0)]
        lens_heights = [top - 0.2 - 0.33 * k for k in range(3)]
        unlit_heights = lens_heights[1:] if spec.fixture == "signal_top" else lens_heights[:2]
        parts = [
            ("rect", (x - 0.06, x + 0.06, 0.0, top - 1.05), metal),
            ("rect", (x - 0.18, x + 0.18, top - 1.05, top), housing),
        ]
        return parts + [
            ("disc", (x, lh, 0.1), c) for lh, c in zip(unlit_heights, unlit, strict=True)
        ]
    if spec.fixture == "walk":
        return [
            ("rect", (x - 0.05, x + 0.05, 0.0, h - 0.2), metal),
            ("rect", (x - 0.17, x + 0.17, h - 0.2, h + 0.5), housing),
            ("rect", (x - 0.09, x + 0.09, h + 0.22, h + 0.4), (48.0, 9.0, 8.0)),
        ]
    if spec.fixture == "bracket":
        wall_x = LEFT_WALL_X_M if x < 0 else RIGHT_WALL_X_M
        return [
            ("rect", (min(wall_x, x), max(wall_x, x), h + 0.15, h + 0.2), metal),
            ("rect", (x - 0.15, x + 0.15, h + 0.08, h + 0.25), (40.0, 40.0, 44.0)),
        ]
    if spec.fixture == "mast":
        return [
            ("rect", (x - 0.12, x + 0.12, 0.0, h - 0.3), (26.0, 26.0, 30.0)),
            ("rect", (x - 0.35, x + 0.35, h - 0.45, h - 0.3), (26.0, 26.0, 30.0)),
        ]
    if spec.fixture == "scooter":
        # seen from behind: wheel, tail fairing carrying the light, rider, helmet
        return [
            ("rect", (x - 0.06, x + 0.06, 0.0, 0.55), (10.0, 10.0, 10.0)),
            (
                "poly",
                ((x - 0.22, 0.55), (x + 0.22, 0.55), (x + 0.18, 1.02), (x - 0.18, 1.02)),
                (36.0, 38.0, 66.0),
            ),
            ("rect", (x - 0.09, x + 0.09, 0.6, 0.7), (96.0, 96.0, 88.0)),
            ("rect", (x - 0.24, x + 0.24, 1.0, 1.55), (46.0, 38.0, 32.0)),
            ("disc", (x, 1.68, 0.14), (62.0, 62.0, 66.0)),
        ]
    # motorbike seen from the front: wheel, fork, fairing around the headlight, rider
    return [
        ("rect", (x - 0.07, x + 0.07, 0.0, 0.62), (12.0, 12.0, 12.0)),
        ("rect", (x - 0.12, x + 0.12, 0.55, 0.85), (50.0, 50.0, 55.0)),
        (
            "poly",
            ((x - 0.3, 1.1), (x + 0.3, 1.1), (x + 0.25, 1.7), (x - 0.25, 1.7)),
            (36.0, 34.0, 40.0),
        ),
        ("rect", (x - 0.42, x + 0.42, 1.18, 1.23), (30.0, 30.0, 30.0)),
        ("disc", (x - 0.4, 1.3, 0.05), (60.0, 60.0, 64.0)),
        ("disc", (x + 0.4, 1.3, 0.05), (60.0, 60.0, 64.0)),
        (
            "poly",
            ((x - 0.28, 0.78), (x + 0.28, 0.78), (x + 0.2, 1.22), (x - 0.2, 1.22)),
            (28.0, 28.0, 34.0),
        ),
        ("disc", (x, 1.85, 0.16), (82.0, 82.0, 88.0)),
        ("rect", (x - 0.11, x + 0.11, 1.8, 1.9), (14.0, 14.0, 18.0)),
    ]


def car_rear_parts(x_m: float, body_rgb: tuple[float, float, float]) -> list[tuple]:
    """Rear face of a parked car centred at lateral offset x_m, unlit tail lights."""
    cabin = tuple(0.85 * c for c in body_rgb)
    return [
        ("rect", (x_m - 0.85, x_m - 0.6, 0.0, 0.35), (12.0, 12.0, 12.0)),
        ("rect", (x_m + 0.6, x_m + 0.85, 0.0, 0.35), (12.0, 12.0, 12.0)),
        ("rect", (x_m - 0.9, x_m + 0.9, 0.25, 0.95), body_rgb),
        (
            "poly",
            ((x_m - 0.86, 0.95), (x_m + 0.86, 0.95), (x_m + 0.64, 1.45), (x_m - 0.64, 1.45)),
            cabin,
        ),
        (
            "poly",
            ((x_m - 0.72, 1.0), (x_m + 0.72, 1.0), (x_m + 0.56, 1.38), (x_m - 0.56, 1.38)),
            (18.0, 20.0, 27.0),
        ),
        ("rect", (x_m - 0.88, x_m - 0.6, 0.7, 0.9), (70.0, 14.0, 12.0)),
        ("rect", (x_m + 0.6, x_m + 0.88, 0.7, 0.9), (70.0, 14.0, 12.0)),
        ("rect", (x_m - 0.9, x_m + 0.9, 0.25, 0.38), (20.0, 20.0, 22.0)),
        ("rect", (x_m - 0.26, x_m + 0.26, 0.42, 0.55), (104.0, 104.0, 96.0)),
    ]
