"""The preview camera: view defaults, framing, sub-pixel offsets and the rays of every sample.

Shared by both geometry passes, the device's (kernels/render_view.cl, run by
:class:`kescl.render.device.Renderer`) and its float64 twin (:mod:`kescl.render.reference`).
"""

from __future__ import annotations

import math

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.render.drape import DRAPE_STEP, _drape_bound

SHAPES = ("sphere", "swatch", "drape")
DEFAULT_VIEW_DEG = (40.0, -90.0)     # camera: theta from the world zenith, phi from +x toward +y
PLASTIC = 1.32471795724474602596     # R2 low-discrepancy sequence for sub-pixel offsets
FRAME_MARGIN = 1.05                  # the view's half-size over the shape's projected half-size
ORTHO_START = 10.0                   # orthographic rays start this far toward the camera
DEFAULT_FOV_DEG = 30.0               # vertical field of view (0: orthographic)
MAX_FOV_DEG = 90.0


def direction(theta: float, phi: float) -> np.ndarray:
    """World unit vector at polar angle theta from +z and azimuth phi from +x (radians)."""
    return geo.sph_to_vec(theta, phi)


def _unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(v))
    if not np.isfinite(norm) or norm == 0.0:
        raise KesclError(f"the {what} direction {v.tolist()} is not a usable vector.")
    return v / norm


def _camera_basis(view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(right, up) of a camera looking along -view, world z kept upright."""
    hint = np.array([0.0, 0.0, 1.0]) if abs(view[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    up = hint - (hint @ view) * view
    up /= np.linalg.norm(up)
    return np.cross(up, view), up


def _bound_points(shape: str) -> np.ndarray:
    """Points whose images contain the shape's image (the sphere: handled by its radius)."""
    a = _drape_bound() if shape == "drape" else 0.0
    return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-a, a)], dtype=np.float64)


def _framing(shape: str, view: np.ndarray, fov: float) -> tuple[float, float]:
    """(half-size of the view on the plane through the origin, camera distance; inf = orthographic)."""
    right, up = _camera_basis(view)
    if shape == "sphere":
        ortho = 1.0
    else:
        pts = _bound_points(shape)
        ortho = float(np.max(np.abs(np.stack([pts @ right, pts @ up]))))
    if fov <= 0.0:
        return FRAME_MARGIN * ortho, math.inf
    dist = FRAME_MARGIN * ortho / math.tan(0.5 * fov) + 1.0
    if shape == "sphere":
        seen = 1.0 / math.sqrt(1.0 - 1.0 / dist ** 2)   # the limb circle, projected onto the origin plane
    else:
        pts = _bound_points(shape)
        depth = dist - pts @ view
        seen = float(np.max(np.abs(np.stack([pts @ right, pts @ up]) * dist / depth)))
    return FRAME_MARGIN * seen, dist


def _subpixel_offsets(spp: int) -> np.ndarray:
    """(spp, 2) offsets in [0, 1) of each pixel's samples (R2 sequence; k = 0 is the pixel centre)."""
    k = np.arange(spp)
    return np.stack([(0.5 + k / PLASTIC) % 1.0, (0.5 + k / PLASTIC ** 2) % 1.0], axis=1)


def _rays(width: int, height: int, spp: int, view: np.ndarray, extent: float, dist: float):
    """Ray origins and unit directions (m, 3) of every sample, s = k * pixels + row * width + col."""
    off = _subpixel_offsets(spp)
    pixel_size = 2.0 * extent / min(width, height)
    col = np.arange(width)[None, None, :] + off[:, 0, None, None]
    row = np.arange(height)[None, :, None] + off[:, 1, None, None]
    X = ((col - 0.5 * width) * pixel_size).repeat(height, 1).reshape(-1, 1)
    Y = ((0.5 * height - row) * pixel_size).repeat(width, 2).reshape(-1, 1)
    right, up = _camera_basis(view)
    q = X * right + Y * up                     # on the plane through the origin normal to view
    if math.isinf(dist):
        return q + ORTHO_START * view, np.broadcast_to(-view, q.shape)
    eye = dist * view
    d = q - eye
    return np.broadcast_to(eye, q.shape), d / np.linalg.norm(d, axis=1, keepdims=True)


def _drape_march(view: np.ndarray, extent: float, dist: float, width: int, height: int) -> int:
    """March steps for the drape: the NumPy twin's rule (the longest slab crossing over DRAPE_STEP),
    over a 9 x 9 grid of rays spanning the image (the crossing grows toward the image's edges)."""
    o, d = _rays(9, 9, 1, view, extent * max(width, height) / min(width, height), dist)
    return max(8, int(math.ceil((2.0 * _drape_bound() / np.abs(d[:, 2])).max() / DRAPE_STEP)))


def _view_setup(shape: str, width: int, height: int | None, view_dir, fov: float, spp: int):
    """Checked (height, view, extent, camera distance) of one view; shared by both geometry passes."""
    if shape not in SHAPES:
        raise KesclError(f"unknown shape '{shape}'; choose one of {', '.join(SHAPES)}.")
    height = width if height is None else height
    if width < 1 or height < 1 or width * height > 1 << 24:
        raise KesclError(f"image size {width} x {height} must be at least 1 x 1 and at most 16M pixels.")
    if spp < 1:
        raise KesclError(f"samples per pixel must be at least 1, got {spp}.")
    if not 0.0 <= fov <= math.radians(MAX_FOV_DEG):
        raise KesclError(f"the field of view must lie in [0, {MAX_FOV_DEG:g}] degrees, got "
                         f"{math.degrees(fov):g}.")
    view = _unit(direction(*np.radians(DEFAULT_VIEW_DEG)) if view_dir is None else view_dir, "camera")
    if shape != "sphere" and view[2] < 0.05:
        raise KesclError(f"the camera must look down on the {shape} (theta below 87 degrees from the "
                         "normal), or use --shape sphere.")
    return (height, view, *_framing(shape, view, fov))
