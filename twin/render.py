"""Offscreen rendering of the twin (MUJOCO_GL=egl works headless)."""

from __future__ import annotations

import zlib
from pathlib import Path

import mujoco
import numpy as np

from twin.files import atomic_write

DEFAULT_CAMERA = "cell/overview"


def render(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera: str = DEFAULT_CAMERA,
    width: int = 960,
    height: int = 720,
) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 from a named camera."""
    with mujoco.Renderer(model, height=height, width=width) as r:
        r.update_scene(data, camera=camera)
        return r.render().copy()


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG (atomically: temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[i].tobytes() for i in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        c = tag + body
        return len(body).to_bytes(4, "big") + c + zlib.crc32(c).to_bytes(4, "big")

    png = b"\x89PNG\r\n\x1a\n" + chunk(
        b"IHDR", w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    )
    png += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    return atomic_write(path, png)
