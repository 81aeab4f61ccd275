"""How each kind of node output is stored: images and maps through OpenImageIO, the rest as files.

| kind    | value                                  | file                                  |
|---------|----------------------------------------|---------------------------------------|
| image   | (H, W, C) uint8 / uint16 / float32     | TIFF for integers, EXR for float      |
| map     | (H, W) float32, NaN = unknown          | single-channel float32 TIFF           |
| preview | (H, W, 3) uint8, for a person          | TIFF                                  |
| table   | JSON-able dicts and lists              | JSON                                  |
| array   | any numpy array                        | .npy; .npz (deflated) from 1 MB       |

Images, maps and previews are written uncompressed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from starfx.engine.imageio import read_image, write_image

# Images, maps and previews are stored uncompressed: zlib would cost more time than some stages
# take (a 960 px PNG preview takes 20 ms to write, the TIFF 4 ms), and saves little on float
# maps (about 15 %). Maps are float TIFF: OpenImageIO writes a 24 MP one in 0.05 s, an
# uncompressed EXR in 0.33 s. Reports encode what a browser shows.
_UNCOMPRESSED = {"compression": "none"}
# Larger arrays are deflated: the one that large, a label map, is nearly all zeros (a 2400 x
# 1600 one: 3.8 MB as .npy, 6 KB as .npz, 15 ms more to write).
_DEFLATED_ARRAY_BYTES = 1 << 20


def write_artifact(directory: Path, name: str, kind: str, value: Any) -> Path:
    """Write ``value`` of ``kind`` into ``directory``; return the file's path."""
    if kind == "image":
        value = np.asarray(value)
        path = directory / f"{name}{'.exr' if value.dtype == np.float32 else '.tif'}"
        write_image(path, value, _UNCOMPRESSED)
    elif kind == "map":
        path = directory / f"{name}.tif"
        write_image(path, np.asarray(value, dtype=np.float32), _UNCOMPRESSED)
    elif kind == "preview":
        path = directory / f"{name}.tif"
        write_image(path, np.asarray(value, dtype=np.uint8), _UNCOMPRESSED)
    elif kind == "table":
        path = directory / f"{name}.json"
        path.write_text(json.dumps(to_json(value), indent=1, sort_keys=True))
    elif kind == "array":
        value = np.asarray(value)
        if value.nbytes >= _DEFLATED_ARRAY_BYTES:
            path = directory / f"{name}.npz"
            np.savez_compressed(path, array=value)
        else:
            path = directory / f"{name}.npy"
            np.save(path, value, allow_pickle=False)
    else:
        raise ValueError(f"unknown artifact kind {kind!r}")
    return path


def read_artifact(path: Path, kind: str) -> Any:
    if kind in ("image", "preview"):
        return read_image(path).pixels
    if kind == "map":
        return read_image(path).pixels[:, :, 0]
    if kind == "table":
        return json.loads(path.read_text())
    if kind == "array" and path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as archive:
            return archive["array"]
    if kind == "array":
        return np.load(path, allow_pickle=False)
    raise ValueError(f"unknown artifact kind {kind!r}")


def to_json(value: Any) -> Any:
    """Plain JSON values from numpy scalars and arrays; non-finite floats become null."""
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value
