"""Star textures alpha for the star-pattern renderer (paper Sect. 2.1 and Sect. 5, Eq. (12)).

A star effect is Fraunhofer diffraction: the far-field intensity of a point light seen through an
aperture A is I(f) = |F{A}(f)|^2, the squared modulus of the aperture's Fourier transform
(Goodman, *Introduction to Fourier Optics*, Sect. 4.3). Each straight edge of an iris spreads light
into a streak perpendicular to it (paper Eq. (1), the sinc^2 of a slit), so parallel edge pairs of
an even-bladed iris share their streaks (N rays) while an odd-bladed iris gives 2 N rays.

Both textures follow the paper's convention for alpha: an N x N float tile, peak 1 at the centre
pixel (size // 2, size // 2), added to the image as I(p + p_S) += alpha(p) (R_S, G_S, B_S). Angles
are counter-clockwise as displayed (x right, y up); at rotation 0 one ray points straight up.

With `dispersion` > 0 a texture is an N x N x 3 linear-RGB tile: the far field of wavelength
lambda is the pattern scaled by lambda (Fraunhofer), so each visible wavelength's scaled pattern is
weighted by the CIE 1931 colour matching functions, converted to linear sRGB and summed. Each
channel peaks at 1 in the centre (white), and the rays' fine structure shows a faint rainbow.
"""

from __future__ import annotations

import cv2
import numpy as np

# The look of the iris star is fixed in optical units, so every tile size shows the same star.
# Ray width ~ 2 / edge_length cycles/px and the core (Airy) radius ~ 1.22 / diameter cycles/px,
# so a large aperture in pixels gives thin rays relative to the tile.
_APERTURE_DIAMETER_PX = 1024
# Twice the diameter: |FFT|^2 is the transform of the aperture's autocorrelation, which spans
# 2 x diameter, so this padding samples I(f) without circular aliasing.
_FFT_SIZE = 2048
# Spatial frequency (cycles per aperture pixel) shown at the tile's inscribed circle. Kept well
# below Nyquist (0.5) so the periodic copies of the rays, centred 1 cycle/px away, never reach it.
_TILE_EDGE_FREQUENCY = 0.25
# Logistic edge of the iris mask: it anti-aliases the mask and damps its spectrum beyond the tile
# edge exponentially, which is what keeps the rays from wrapping around the FFT grid.
_IRIS_EDGE_SOFTNESS_PX = 0.5
# White light: wavelengths 0.9..1.1 x the mean scale the pattern, washing out the sinc^2 speckle.
# Steps fine enough that neighbouring scales shift the tile edge by under 3 bins, so the average
# does not re-form the lobes it should smooth.
_WAVELENGTH_SCALES = np.linspace(0.9, 1.1, 41)
# Fringes of period ~2 bins (the beat of two parallel edges) are finer than the tile shows.
_MIN_BLUR_BINS = 1.0
# Radial window: flat up to this fraction of the inscribed radius, then a smoothstep to 0.
_WINDOW_FLAT_FRACTION = 0.5
# A highlight overexposes its own core (paper Sect. 5): intensity E * I / I(0) saturates at 1.
_EXPOSURE = 3e4

# Star filter (cross-screen): thin, slowly widening, 1/r-decaying streaks plus a core glow.
_STREAK_SIGMA_CENTRE_PX = 0.25  # under 2 px wide at half maximum once toned with gamma 0.3
_STREAK_WIDENING_AT_EDGE = 2.0  # the streak's sigma grows by this factor at the tile edge
_STREAK_DECAY_RADIUS_FRACTION = 0.01  # the 1/r decay starts this far out (fraction of radius)
_STREAK_INTENSITY = 5e-4  # relative to the core peak: saturated near the core, then decaying
_CORE_WIDTH_FRACTION = 0.004  # Moffat width, fraction of the inscribed radius
_CORE_MOFFAT_BETA = 2.5
STAR_FILTER_POINTS = (4, 6, 8)

# Spectral dispersion: visible wavelengths, and the one at which the pattern has its nominal scale.
_VISIBLE_NM = np.arange(400.0, 701.0, 10.0)
_REFERENCE_NM = 550.0
# CIE 1931 2-degree colour matching functions as sums of piecewise Gaussians
# (mu_nm, sigma_below_nm, sigma_above_nm, weight): Wyman, Sloan and Shirley 2013, "Simple analytic
# approximations to the CIE XYZ color matching functions", JCGT 2(2), Table 1.
_CIE_XYZ_LOBES = (
    ((599.8, 37.9, 31.0, 1.056), (442.0, 16.0, 26.7, 0.362), (501.1, 20.4, 26.2, -0.065)),
    ((568.8, 46.9, 40.5, 0.821), (530.9, 16.3, 31.1, 0.286)),
    ((437.0, 11.8, 36.0, 1.217), (459.0, 26.0, 13.8, 0.681)),
)
# XYZ to linear sRGB (IEC 61966-2-1, D65).
_XYZ_TO_LINEAR_SRGB = np.array(
    [[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]]
)

MIN_SIZE_PX = 32  # the smallest star tile the generator makes
MIN_BLADES = 3  # an iris of fewer blades is no iris


def aperture_star(
    blades: int = 6,
    roundness: float = 0.0,
    rotation_deg: float = 0.0,
    size: int = 512,
    gamma: float = 0.3,
    dispersion: float = 0.0,
) -> np.ndarray:
    """Star texture alpha of an iris with `blades` blades (size x size float32, peak 1 at centre).

    I(f) = |FFT(A)|^2 (Fraunhofer) of a regular iris A of `blades` blades whose edges are arcs
    bulging outward by `roundness` (0: straight blades, 1: a circle, giving the Airy pattern),
    averaged over wavelengths 0.9..1.1 x the mean, then exposed, toned with `gamma` and windowed
    (see `_tone`). Even `blades` give `blades` rays, odd give 2 * `blades`; `rotation_deg` turns
    the iris and so the star (counter-clockwise; at 0 one ray points straight up). `dispersion`
    in [0, 1] spreads the wavelengths (see `_wavelength_scales`): above 0 the tile is RGB.
    """
    if blades < MIN_BLADES:
        raise ValueError(f"blades must be at least {MIN_BLADES}, got {blades}")
    if not 0.0 <= roundness <= 1.0:
        raise ValueError(f"roundness must be in [0, 1], got {roundness}")
    _check_tile(size, gamma, dispersion)
    aperture = _iris_aperture(blades, roundness, np.deg2rad(rotation_deg), _APERTURE_DIAMETER_PX)
    smallest_scale = _WAVELENGTH_SCALES.min() * _wavelength_scales(dispersion).min()
    half_width_bins = int(np.ceil(_FFT_SIZE * _TILE_EDGE_FREQUENCY / smallest_scale)) + 2
    spectrum_intensity = _fraunhofer_intensity(aperture, _FFT_SIZE, half_width_bins)
    white_light = _white_light_average(spectrum_intensity)
    bins_per_tile_px = _FFT_SIZE * _TILE_EDGE_FREQUENCY / _inscribed_radius(size)
    if dispersion == 0.0:
        intensity = _resample_to_tile(white_light, bins_per_tile_px, size)
    else:
        # The pattern of scale s reads the unscaled one at f / s: I_s(f) = I(f / s) / s^2.
        intensity = _spectral_sum(
            lambda scale: _resample_to_tile(white_light, bins_per_tile_px / scale, size) / scale**2,
            dispersion,
        )
    return _tone(intensity, gamma)


def star_filter(
    points: int = 4,
    rotation_deg: float = 0.0,
    size: int = 512,
    gamma: float = 0.3,
    dispersion: float = 0.0,
) -> np.ndarray:
    """Cross-screen star-filter texture: `points` thin rays (4, 6 or 8), same conventions.

    A grating of grooves diffracts a point light into orders along the line perpendicular to the
    grooves; in white light the orders merge into a continuous streak. Modelled directly as
    I = (1 + (r / w)^2)^-beta + sum over points/2 lines of
    A * r_d / (r_d + r) * (sigma_0 / sigma(r)) * exp(-d^2 / (2 sigma(r)^2)): a Moffat core (the
    profile of a photographed star; Moffat 1969, A&A 3, 455) plus streaks decaying as 1/r, d the
    distance to the line, sigma(r) widening with r. Toned and windowed as in `aperture_star`;
    `dispersion` as there (a grating's orders spread with wavelength, so its streaks go RGB).
    """
    if points not in STAR_FILTER_POINTS:
        raise ValueError(f"points must be one of {STAR_FILTER_POINTS}, got {points}")
    _check_tile(size, gamma, dispersion)
    rotation_rad = np.deg2rad(rotation_deg)
    if dispersion == 0.0:
        intensity = _star_filter_intensity(points, rotation_rad, size)
    else:
        intensity = _spectral_sum(
            lambda scale: _star_filter_intensity(points, rotation_rad, size, scale) / scale**2,
            dispersion,
        )
    return _tone(intensity, gamma)


def linear_intensity(alpha: np.ndarray, gamma: float) -> np.ndarray:
    """The Fraunhofer intensity I / I(0) a texture's alpha was toned from: the inverse of `_tone`.

    alpha ** (1 / gamma) is the shoulder s(E I / I(0)) / s(E), so I / I(0) = x / E with
    x = s / (1 - s), s = alpha ** (1 / gamma) * s(E). It spans many decades (1 at the centre),
    as light does; the window stays in it, so it is still 0 at the tile border.
    """
    shoulder = np.clip(alpha, 0.0, 1.0) ** (1.0 / gamma) * (_EXPOSURE / (1.0 + _EXPOSURE))
    return (shoulder / (1.0 - shoulder) / _EXPOSURE).astype(np.float32)


def _check_tile(size: int, gamma: float, dispersion: float) -> None:
    if size < MIN_SIZE_PX:
        raise ValueError(f"size must be at least {MIN_SIZE_PX} px, got {size}")
    if gamma <= 0.0:
        raise ValueError(f"gamma must be positive, got {gamma}")
    if not 0.0 <= dispersion <= 1.0:
        raise ValueError(f"dispersion must be in [0, 1], got {dispersion}")


def _wavelength_scales(dispersion: float) -> np.ndarray:
    """Scale of the pattern at each of `_VISIBLE_NM`: s = 1 + dispersion (lambda / 550 nm - 1).

    Dispersion 1 is the physical spread of 400..700 nm (0.73..1.27), 0 none at all.
    """
    return 1.0 + dispersion * (_VISIBLE_NM / _REFERENCE_NM - 1.0)


def _linear_srgb_weights() -> np.ndarray:
    """(wavelengths, 3) weights of `_VISIBLE_NM` in linear sRGB; each channel sums to 1.

    A monochromatic light outside the sRGB gamut has negative components: they are clipped, and
    the normalisation makes an equal-energy white (1, 1, 1).
    """
    xyz = np.zeros((len(_VISIBLE_NM), 3))
    for channel, lobes in enumerate(_CIE_XYZ_LOBES):
        for mu_nm, sigma_below_nm, sigma_above_nm, weight in lobes:
            sigma = np.where(mu_nm > _VISIBLE_NM, sigma_below_nm, sigma_above_nm)
            xyz[:, channel] += weight * np.exp(-0.5 * ((_VISIBLE_NM - mu_nm) / sigma) ** 2)
    rgb = np.clip(xyz @ _XYZ_TO_LINEAR_SRGB.T, 0.0, None)
    return rgb / rgb.sum(axis=0)


def _spectral_sum(intensity_at_scale, dispersion: float) -> np.ndarray:
    """(size, size, 3) linear-RGB intensity: sum over wavelengths of weight * pattern at scale."""
    weights = _linear_srgb_weights()
    total = None
    for scale, weight in zip(_wavelength_scales(dispersion), weights, strict=True):
        band = intensity_at_scale(scale)[..., np.newaxis] * weight
        total = band if total is None else total + band
    return total


def _inscribed_radius(size: int) -> int:
    """Distance from the centre pixel size // 2 to the nearest border pixel."""
    return size - 1 - size // 2


def _tile_offsets(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets (x right, y up) from the centre pixel size // 2, as broadcastable grids."""
    steps = np.arange(size, dtype=np.float64) - size // 2
    return steps[np.newaxis, :], -steps[:, np.newaxis]


def _iris_aperture(
    blades: int, roundness: float, rotation_rad: float, diameter_px: int
) -> np.ndarray:
    """Transmission of the iris: 1 inside, 0 outside, logistic edge of `_IRIS_EDGE_SOFTNESS_PX`.

    Each blade edge is a circular arc through two adjacent vertices of the regular polygon
    inscribed in the circle of radius R, bulging outward by the sagitta h = roundness (R - a),
    a = R cos(pi / N) the apothem (h = 0: straight chord, h = R - a: the circle itself). In the
    frame of an edge (u along its normal, measured from the arc's apex, v along the chord), the
    signed distance to an arc of curvature k = 2 h / (h^2 + (R sin(pi / N))^2) is
    d = (k (u^2 + v^2) + 2 u) / (sqrt((k u + 1)^2 + (k v)^2) + 1), and the iris, the
    intersection of the N arc discs, has the signed distance max_k d_k.
    """
    margin_px = 16 * _IRIS_EDGE_SOFTNESS_PX + 2
    grid_px = int(np.ceil(diameter_px + 2 * margin_px))
    steps = np.arange(grid_px, dtype=np.float64) - (grid_px - 1) / 2
    x, y = steps[np.newaxis, :], -steps[:, np.newaxis]
    circumradius = diameter_px / 2
    apothem = circumradius * np.cos(np.pi / blades)
    half_chord = circumradius * np.sin(np.pi / blades)
    sagitta = roundness * (circumradius - apothem)
    curvature = 2 * sagitta / (sagitta**2 + half_chord**2)
    signed_distance = np.full((grid_px, grid_px), -np.inf)
    for blade in range(blades):
        # Edge normals at pi/2 + rotation + k 2 pi / N: a ray (perpendicular to an edge) points up.
        normal_angle = np.pi / 2 + rotation_rad + blade * 2 * np.pi / blades
        along_normal = x * np.cos(normal_angle) + y * np.sin(normal_angle) - apothem - sagitta
        along_chord = -x * np.sin(normal_angle) + y * np.cos(normal_angle)
        edge_distance = (curvature * (along_normal**2 + along_chord**2) + 2 * along_normal) / (
            np.hypot(curvature * along_normal + 1, curvature * along_chord) + 1
        )
        np.maximum(signed_distance, edge_distance, out=signed_distance)
    transmission = 0.5 * (1 - np.tanh(signed_distance / (2 * _IRIS_EDGE_SOFTNESS_PX)))
    return transmission.astype(np.float32)


def _fraunhofer_intensity(aperture: np.ndarray, fft_size: int, half_width_bins: int) -> np.ndarray:
    """Centred crop of I = |FFT(aperture)|^2, zero frequency at (half_width, half_width).

    The aperture is real, so I(-f) = I(f): the half spectrum of rfft2 gives every frequency.
    """
    half_spectrum = np.fft.rfft2(aperture, s=(fft_size, fft_size))
    half_intensity = half_spectrum.real**2 + half_spectrum.imag**2
    row_frequencies = np.arange(-half_width_bins, half_width_bins + 1)
    non_negative_columns = half_intensity[row_frequencies % fft_size, : half_width_bins + 1]
    # I(ky, -kx) = I(-ky, kx): the negative-kx half is the point mirror of the stored half.
    negative_columns = half_intensity[-row_frequencies % fft_size, half_width_bins:0:-1]
    return np.hstack([negative_columns, non_negative_columns])


def _white_light_average(spectrum_intensity: np.ndarray) -> np.ndarray:
    """Average of the centred intensity over the wavelengths in `_WAVELENGTH_SCALES`.

    A wavelength s times the mean scales the far field by s: I_s(f) = I(f / s) / s^2 (energy kept).
    """
    centre_bin = (spectrum_intensity.shape[0] - 1) / 2
    average = np.zeros_like(spectrum_intensity)
    for scale in _WAVELENGTH_SCALES:
        to_unscaled = np.array(
            [
                [1 / scale, 0, centre_bin * (1 - 1 / scale)],
                [0, 1 / scale, centre_bin * (1 - 1 / scale)],
            ]
        )
        average += _warp(spectrum_intensity, to_unscaled, spectrum_intensity.shape[0]) / scale**2
    return average / len(_WAVELENGTH_SCALES)


def _resample_to_tile(
    spectrum_intensity: np.ndarray, bins_per_tile_px: float, size: int
) -> np.ndarray:
    """Sample the centred intensity on the tile, its centre bin on the centre pixel size // 2."""
    # Blur by at least one bin: the fringes of period ~2 bins (the beat of parallel edges) are
    # finer than the pattern the tile shows; when downsampling the blur is also the anti-alias.
    blur_sigma_bins = max(_MIN_BLUR_BINS, 0.5 * bins_per_tile_px)
    blurred = cv2.GaussianBlur(spectrum_intensity, (0, 0), sigmaX=blur_sigma_bins)
    centre_bin = (spectrum_intensity.shape[0] - 1) / 2
    offset = centre_bin - bins_per_tile_px * (size // 2)
    to_spectrum = np.array([[bins_per_tile_px, 0, offset], [0, bins_per_tile_px, offset]])
    return _warp(blurred, to_spectrum, size)


def _warp(image: np.ndarray, output_to_input: np.ndarray, size: int) -> np.ndarray:
    """Bilinear resampling: output pixel p reads the input at output_to_input @ (p, 1), else 0."""
    return cv2.warpAffine(
        image,
        output_to_input,
        (size, size),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def _star_filter_intensity(
    points: int, rotation_rad: float, size: int, scale: float = 1.0
) -> np.ndarray:
    """Intensity of a cross-screen star: Moffat core + points/2 streaks through the centre,
    at `scale` times its nominal size."""
    x, y = _tile_offsets(size)
    x, y = x / scale, y / scale
    edge_radius = _inscribed_radius(size)
    radius = np.hypot(x, y)
    core_width = _CORE_WIDTH_FRACTION * edge_radius
    intensity = (1 + (radius / core_width) ** 2) ** -_CORE_MOFFAT_BETA
    streak_sigma = _STREAK_SIGMA_CENTRE_PX * (
        1 + (_STREAK_WIDENING_AT_EDGE - 1) * radius / edge_radius
    )
    # Box-filtering by the pixel adds 1/12 px^2 of variance; the factor keeps the streak's energy.
    sampled_sigma = np.sqrt(streak_sigma**2 + 1 / 12)
    decay_radius = _STREAK_DECAY_RADIUS_FRACTION * edge_radius
    streak_peak = (
        _STREAK_INTENSITY
        * (decay_radius / (decay_radius + radius))
        * (_STREAK_SIGMA_CENTRE_PX / sampled_sigma)
    )
    for line in range(points // 2):
        angle = np.pi / 2 + rotation_rad + line * 2 * np.pi / points
        distance_to_line = x * np.sin(angle) - y * np.cos(angle)
        intensity += streak_peak * np.exp(-0.5 * (distance_to_line / sampled_sigma) ** 2)
    return intensity


def _tone(intensity: np.ndarray, gamma: float) -> np.ndarray:
    """alpha = (s(E I / I(0)) / s(E)) ** gamma * w(r), s(x) = x / (1 + x): exposure and tone.

    A highlight is far brighter than the sensor's range, so its core saturates and only its rays
    show how bright it is (paper Sect. 5, Fig. 5). E exposes the intensity, the shoulder s rolls
    the saturated core off smoothly to 1 (Reinhard et al. 2002, "Photographic tone reproduction
    for digital images"), and the power law gamma, a film-like tone curve, lifts the rays spanning
    many decades: where E I << I(0), alpha ~ (E I / I(0)) ** gamma. I(0), at the centre, is the
    maximum (|F(f)| <= F(0) for a non-negative aperture), so alpha peaks at exactly 1 there.
    w = 1 - smoothstep((r / R - t0) / (1 - t0)), R the inscribed radius, is 1 near the centre and
    exactly 0 at and beyond the inscribed circle, so no square edge shows. An RGB intensity is
    exposed as one (its channels keep their balance) and its saturated centre is white.
    """
    size = intensity.shape[0]
    centre_px = size // 2
    x, y = _tile_offsets(size)
    edge_radius = _inscribed_radius(size)
    taper = np.clip(
        (np.hypot(x, y) / edge_radius - _WINDOW_FLAT_FRACTION) / (1 - _WINDOW_FLAT_FRACTION), 0, 1
    )
    window = 1 - taper**2 * (3 - 2 * taper)
    if intensity.ndim == 3:
        window = window[..., np.newaxis]
    # One exposure for all channels: dividing each by its own centre would tint the rays.
    exposed = _EXPOSURE * intensity / np.mean(intensity[centre_px, centre_px])
    shoulder = exposed / (1 + exposed)
    alpha = (shoulder / shoulder[centre_px, centre_px]) ** gamma * window
    return alpha.astype(np.float32)
