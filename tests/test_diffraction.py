"""Star textures: tile conventions, ray counts from the Fraunhofer physics, rotation, Airy case."""

from __future__ import annotations

import numpy as np
import pytest

from starfx.diffraction import aperture_star, star_filter

RING_SAMPLES = 720
RING_RADIUS_FRACTION = 0.3


def angular_profile(alpha: np.ndarray, samples: int = RING_SAMPLES) -> np.ndarray:
    """Bilinear samples of alpha on the circle of radius 0.3 size, counter-clockwise (y up)."""
    centre = alpha.shape[0] // 2
    radius = RING_RADIUS_FRACTION * alpha.shape[0]
    angles = np.arange(samples) * 2 * np.pi / samples
    columns = centre + radius * np.cos(angles)
    rows = centre - radius * np.sin(angles)
    column0, row0 = np.floor(columns).astype(int), np.floor(rows).astype(int)
    fx, fy = columns - column0, rows - row0
    return (
        alpha[row0, column0] * (1 - fx) * (1 - fy)
        + alpha[row0, column0 + 1] * fx * (1 - fy)
        + alpha[row0 + 1, column0] * (1 - fx) * fy
        + alpha[row0 + 1, column0 + 1] * fx * fy
    )


def ray_angles_deg(alpha: np.ndarray) -> np.ndarray:
    """Angles of the rays: the maximum of each run of the profile above median + half its range."""
    profile = angular_profile(alpha)
    median = np.median(profile)
    above = profile > median + 0.5 * (profile.max() - median)
    assert not above.all(), "no gap between rays"
    # Start the scan in a gap so that no run is split by the wrap from 360 to 0 degrees.
    start = int(np.argmin(above))
    above, profile = np.roll(above, -start), np.roll(profile, -start)
    edges = np.flatnonzero(np.diff(np.concatenate([above, [False]]).astype(int)))
    runs = edges.reshape(-1, 2) + 1  # [first, last) of each run above the threshold
    peaks = [first + np.argmax(profile[first:last]) for first, last in runs]
    return np.sort((np.array(peaks) + start) % RING_SAMPLES * 360.0 / RING_SAMPLES)


def angular_error_deg(measured: np.ndarray, expected: np.ndarray) -> float:
    difference = (measured[:, None] - expected[None, :] + 180) % 360 - 180
    return float(np.abs(difference).min(axis=1).max())


def expected_ray_angles_deg(rays: int, rotation_deg: float = 0.0) -> np.ndarray:
    """At rotation 0 one ray points straight up; the others follow at equal angles."""
    return (90 + rotation_deg + np.arange(rays) * 360 / rays) % 360


TEXTURES = {
    "iris 6": lambda size: aperture_star(6, size=size),
    "iris 5": lambda size: aperture_star(5, size=size),
    "iris 8 rounded": lambda size: aperture_star(8, roundness=0.2, size=size),
    "circle": lambda size: aperture_star(6, roundness=1.0, size=size),
    "star filter 4": lambda size: star_filter(4, size=size),
    "star filter 8": lambda size: star_filter(8, size=size),
}


@pytest.mark.parametrize("size", [64, 101, 512])
@pytest.mark.parametrize("name", sorted(TEXTURES))
def test_tile_has_unit_peak_at_centre_and_dark_border(name, size):
    alpha = TEXTURES[name](size)
    assert alpha.shape == (size, size)
    assert alpha.dtype == np.float32
    centre = size // 2
    assert alpha[centre, centre] == 1.0
    assert alpha.max() == 1.0
    assert alpha.min() >= 0.0
    rows, columns = np.indices(alpha.shape)
    inscribed_radius = min(centre, size - 1 - centre)
    outside = np.hypot(rows - centre, columns - centre) >= inscribed_radius
    border_ring = np.ones_like(outside)
    border_ring[1:-1, 1:-1] = False
    assert alpha[outside | border_ring].max() < 1e-3


@pytest.mark.parametrize(("blades", "rays"), [(6, 6), (8, 8), (5, 10), (7, 14), (3, 6), (12, 12)])
def test_even_iris_gives_one_ray_per_blade_and_odd_two(blades, rays):
    angles = ray_angles_deg(aperture_star(blades))
    assert len(angles) == rays
    assert angular_error_deg(angles, expected_ray_angles_deg(rays)) <= 1.0


@pytest.mark.parametrize("points", [4, 6, 8])
def test_star_filter_gives_its_points(points):
    angles = ray_angles_deg(star_filter(points))
    assert len(angles) == points
    assert angular_error_deg(angles, expected_ray_angles_deg(points)) <= 1.0


@pytest.mark.parametrize(
    ("texture", "rays"),
    [
        (lambda rotation: aperture_star(6, rotation_deg=rotation), 6),
        (lambda rotation: aperture_star(5, rotation_deg=rotation), 10),
        (lambda rotation: star_filter(4, rotation_deg=rotation), 4),
    ],
)
@pytest.mark.parametrize("rotation_deg", [17.0, -40.0])
def test_rotation_turns_the_rays_counter_clockwise(texture, rays, rotation_deg):
    angles = ray_angles_deg(texture(rotation_deg))
    assert len(angles) == rays
    assert angular_error_deg(angles, expected_ray_angles_deg(rays, rotation_deg)) <= 1.5


def test_circular_aperture_gives_the_rayless_airy_pattern():
    profile = angular_profile(aperture_star(6, roundness=1.0))
    assert profile.max() / np.median(profile) < 1.05
    # While straight blades on the same circle make rays well above the background.
    straight = angular_profile(aperture_star(6, roundness=0.0))
    assert straight.max() / np.median(straight) > 5


def test_rounder_blades_weaken_the_rays():
    contrasts = []
    for roundness in (0.0, 0.2, 0.5):
        profile = angular_profile(aperture_star(8, roundness=roundness))
        contrasts.append(profile.max() / np.median(profile))
    assert contrasts[0] > contrasts[1] > contrasts[2] > 1.0


def test_fraunhofer_intensity_is_point_symmetric_even_for_odd_blades():
    # |F(-f)| = |F(f)| for a real aperture: the pentagon's star has the symmetry its iris lacks.
    alpha = aperture_star(5, rotation_deg=11.0, size=257)
    np.testing.assert_allclose(alpha, alpha[::-1, ::-1], atol=1e-4)


def test_rays_fade_outward():
    alpha = aperture_star(6)
    centre = alpha.shape[0] // 2
    upward_ray = alpha[:centre, centre][::-1]  # from the centre to the top edge
    samples = upward_ray[[20, 60, 120, 200]]
    assert np.all(np.diff(samples) < 0)
    assert samples[-1] > 0.02  # the ray still shows near the tile edge


def test_star_filter_rays_are_thin_near_the_centre():
    alpha = star_filter(4)
    centre = alpha.shape[0] // 2
    for distance_px in (40, 80):
        across_ray = alpha[centre - distance_px, centre - 10 : centre + 11]  # up the vertical ray
        assert np.argmax(across_ray) == 10
        assert np.count_nonzero(across_ray >= 0.5 * across_ray.max()) <= 2


def test_gamma_lifts_the_rays():
    profile_low_gamma = angular_profile(aperture_star(6, gamma=0.2))
    profile_high_gamma = angular_profile(aperture_star(6, gamma=0.5))
    assert profile_low_gamma.max() > profile_high_gamma.max()


def test_textures_are_deterministic():
    np.testing.assert_array_equal(aperture_star(7, 0.1, 5.0, 128), aperture_star(7, 0.1, 5.0, 128))
    np.testing.assert_array_equal(star_filter(6, 5.0, 128), star_filter(6, 5.0, 128))


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: aperture_star(blades=2), "blades"),
        (lambda: aperture_star(roundness=-0.1), "roundness"),
        (lambda: aperture_star(roundness=1.5), "roundness"),
        (lambda: aperture_star(size=31), "size"),
        (lambda: aperture_star(gamma=0.0), "gamma"),
        (lambda: star_filter(points=5), "points"),
        (lambda: star_filter(points=2), "points"),
        (lambda: star_filter(size=16), "size"),
    ],
)
def test_invalid_arguments_raise_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()
