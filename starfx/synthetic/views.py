"""Both views of a stack of layers: the base by direct compositing, the rectified match by
inverse mapping, each with an exact z-test on disparity."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from starfx.synthetic.camera import Camera


@dataclass(frozen=True)
class Layer:
    x0: int  # base-frame column of the patch's left edge
    y0: int
    rgb: np.ndarray  # (h, w, 3) float32 in 0..255, texture in the base frame
    coverage: np.ndarray  # (h, w) float32, 1 where the layer exists
    plane: tuple[float, float, float]  # disparity d = a + b*x + c*y at base pixel (x, y)
    blown_out: bool = False  # every covered pixel is clipped to (255, 255, 255)


def _z_composite(
    rgb: np.ndarray,
    depth: np.ndarray,
    blown: np.ndarray,
    window: tuple[slice, slice],
    layer: Layer,
    layer_rgb: np.ndarray,
    layer_coverage: np.ndarray,
    layer_disparity: np.ndarray,
) -> None:
    """Write a layer's pixels into a view's window where it exists and is not behind (in place)."""
    wins = (layer_coverage > 0.5) & (layer_disparity >= depth[window])
    np.copyto(depth[window], layer_disparity, where=wins)
    np.copyto(rgb[window], layer_rgb, where=wins[..., None])
    np.copyto(blown[window], layer.blown_out, where=wins)


def _empty_view(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB, z-buffer (disparity, -inf = empty) and blown-out mask of a view with no layers."""
    rgb = np.zeros((cam.height, cam.width, 3), np.float32)
    depth = np.full((cam.height, cam.width), -np.inf, np.float32)
    return rgb, depth, np.zeros((cam.height, cam.width), bool)


def render_base(layers: list[Layer], cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Composite layers in the base view: RGB, truth disparity (NaN where empty), blown mask."""
    rgb, depth, blown = _empty_view(cam)
    for layer in layers:
        h, w = layer.coverage.shape
        x1 = min(layer.x0 + w, cam.width)
        if x1 <= layer.x0:
            continue
        a, b, c = layer.plane
        ys = np.arange(layer.y0, layer.y0 + h, dtype=np.float32)[:, None]
        xs = np.arange(layer.x0, x1, dtype=np.float32)[None, :]
        disparity = (a + b * xs + c * ys).astype(np.float32)
        window = (slice(layer.y0, layer.y0 + h), slice(layer.x0, x1))
        visible = slice(0, x1 - layer.x0)
        _z_composite(
            rgb,
            depth,
            blown,
            window,
            layer,
            layer.rgb[:, visible],
            layer.coverage[:, visible],
            disparity,
        )
    depth[np.isinf(depth)] = np.nan
    return rgb, depth, blown


def render_ideal_match(layers: list[Layer], cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Composite layers in the rectified match view by inverse mapping: RGB and blown mask.

    Match pixel (xm, y) shows the layer point at base column xb with xb - d(xb, y) = xm, which
    for d = a + b*xb + c*y gives xb = (xm + a + c*y) / (1 - b).
    """
    rgb, depth, blown = _empty_view(cam)
    for layer in layers:
        h, w = layer.coverage.shape
        a, b, c = layer.plane
        corner_x = np.array([layer.x0, layer.x0 + w - 1], np.float64)[:, None]
        corner_y = np.array([layer.y0, layer.y0 + h - 1], np.float64)[None, :]
        corner_xm = corner_x * (1.0 - b) - a - c * corner_y  # the plane is linear: corners bound
        xm0 = max(int(np.floor(corner_xm.min())), 0)
        xm1 = min(int(np.ceil(corner_xm.max())) + 1, cam.width)
        if xm1 <= xm0:
            continue
        ys = np.arange(layer.y0, layer.y0 + h, dtype=np.float32)[:, None]
        xm = np.arange(xm0, xm1, dtype=np.float32)[None, :]
        xb = (xm + a + c * ys) / (1.0 - b)
        map_x = (xb - layer.x0).astype(np.float32)
        map_y = np.broadcast_to(ys - layer.y0, xb.shape).astype(np.float32)
        sampled_rgb = cv2.remap(
            layer.rgb, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        sampled_coverage = cv2.remap(
            layer.coverage, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        disparity = (a + b * xb + c * ys).astype(np.float32)
        window = (slice(layer.y0, layer.y0 + h), slice(xm0, xm1))
        _z_composite(rgb, depth, blown, window, layer, sampled_rgb, sampled_coverage, disparity)
    return rgb, blown
