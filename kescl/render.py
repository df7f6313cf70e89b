"""Preview renders of a fabric BRDF: a sphere, a flat swatch or a draped cloth (`kescl render`).

The picture is the direct lighting of one orthographic view:

    L(pixel) = sum over lights of (f(wi, wo) + dye / pi) * max(cos theta_i, 0) * E

with wi, wo the light and view directions in the fabric frame of the surface
point (x weft, y warp, z normal; ARCHITECTURE.md), E each light's irradiance
at normal incidence (RGB) and f the model or table being previewed. There are
no cast shadows and no interreflection: a preview shows the BRDF, not a scene.

World frame: z up. The swatch is the square [-1, 1]^2 in the xy plane with
its weft along x, so a swatch render of light (theta_i, phi_i) and camera
(theta_o, phi_o) shows f at exactly those fabric-frame angles. The sphere
(unit radius) takes the weft as world x projected onto its tangent plane
(the frame is undefined at the two points n = +-x, on the limb in the default
view). The drape is a heightfield of soft folds over the same square whose
weft follows the cloth's x lines, t = normalize(1, 0, dh/dx), so the threads
and the anisotropic highlight bend with the folds.

Division of work: the host computes the ray hits and tangent frames once
per image (NumPy, float64); the OpenCL pass (kernels/render.cl) shades them,
one launch per light, with the model's own kescl_brdf or a table lookup
(kernels/table_merl.cl). Fabric orientation psi (the weft's angle from the
geometric tangent) is two kernel arguments, so a turntable reuses the
geometry. An environment map (lat-long EXR) becomes a set of directional
lights by median cut.
"""

from __future__ import annotations

import functools
import heapq
import math
import os
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.fileio import atomic_write

SHAPES = ("sphere", "swatch", "drape")
DEFAULT_VIEW_DEG = (40.0, -90.0)     # camera: theta from the world zenith, phi from +x toward +y
# Light, same angles, per shape: on the sphere from above the camera's left; behind the flat
# cloths, so that the camera sees their sheen (a grazing satin highlight).
DEFAULT_LIGHT_DEG = {"sphere": (55.0, -130.0), "swatch": (45.0, 75.0), "drape": (45.0, 75.0)}
DEFAULT_ENV_LIGHTS = 64
PLASTIC = 1.32471795724474602596     # R2 low-discrepancy sequence for sub-pixel offsets
FRAME_MARGIN = 1.05                  # the view's half-size over the shape's projected half-size
ORTHO_START = 10.0                   # orthographic rays start this far toward the camera
DEFAULT_FOV_DEG = 30.0               # vertical field of view (0: orthographic)
MAX_FOV_DEG = 90.0

# Drape heightfield: (amplitude, kx, ky, phase, wander amplitude, wander ky, wander phase).
# Folds run mostly along the warp (y) and wander; a broad bump lifts one side.
DRAPE_FOLDS = ((0.07, 7.0, 0.0, 0.0, 1.0, 1.9, 0.3),
               (0.05, 1.5, 3.0, 0.7, 0.0, 0.0, 0.0))
DRAPE_BUMP = (0.12, 0.35, -0.25, 0.45)     # (height, x0, y0, width)
DRAPE_STEP = 0.04                          # ray-march step along the view ray (world units)
DRAPE_ON_SURFACE = 1e-4                    # a hit's height error, well above the bisection's
DRAPE_BISECTIONS = 8          # then one linear step: ~1e-6 of a unit


def direction(theta: float, phi: float) -> np.ndarray:
    """World unit vector at polar angle theta from +z and azimuth phi from +x (radians)."""
    return geo.sph_to_vec(theta, phi)


def _unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(v))
    if not np.isfinite(norm) or norm == 0.0:
        raise KesclError(f"the {what} direction {v.tolist()} is not a usable vector.")
    return v / norm


# --- BRDF sources ---------------------------------------------------------------------
#
# A table renders through the same shading pass as a model: each table class
# below duck-types the parts of kescl.models.Model that rendering uses
# (kernel_file, kernel_headers, pack, reference), its kernel file defines
# kescl_brdf as the table's own lookup, and reference() is the format's
# float64 NumPy lookup, so a table can be checked by eye against its model.

class MerlTableBRDF:
    """A MERL isotropic table: nearest bin by the canonical reader's index maps (kernels/table_merl.cl)."""

    kernel_file = "table_merl.cl"
    kernel_headers = ("table_angles.h",)

    def __init__(self, table, source: str = "table"):
        if table.shape != geo.MERL_SHAPE:
            raise KesclError(f"{source}: rendering reads isotropic tables of the MERL shape "
                             f"{geo.MERL_SHAPE}, this one is {table.shape}.")
        self.table = table
        self.source = source
        self.name = "merl-table"
        self._flat = np.where(table.valid[..., None], table.rgb, 0.0).reshape(-1, 3)

    def pack(self) -> np.ndarray:
        return self._flat.reshape(-1)

    def reference(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """float64 lookup (N, 3) in 1/sr (cells below the horizon read 0)."""
        th, _, td, pd = geo.dirs_to_half_diff(wi, wo)
        return self._flat[geo.merl_flat_index(th, td, pd)]


class AnisoTableBRDF:
    """An anisotropic 4D table: MoonRay's piecewise-constant lookup (kernels/table_aniso.cl)."""

    kernel_file = "table_aniso.cl"
    kernel_headers = ("table_angles.h",)
    HEADER = 8

    def __init__(self, table, source: str = "table"):
        self.table = table
        self.source = source
        self.name = "aniso-table"

    def pack(self) -> np.ndarray:
        head = np.zeros(self.HEADER)
        head[:4] = self.table.shape
        head[4] = math.pi if self.table.reciprocal else 2.0 * math.pi
        return np.concatenate([head, np.asarray(self.table.rgb, dtype=np.float64).reshape(-1)])

    def reference(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        from kescl.io.aniso import lookup
        return lookup(self.table, wi, wo)


def _table_source(table, where: str):
    from kescl.tables import AnisoTable

    return (AnisoTableBRDF if isinstance(table, AnisoTable) else MerlTableBRDF)(table, where)


def load_source(source):
    """A model or a table to render: a Model, a table object, or a path to a model file (.json)
    or to a table in any format the registry marks renderable (told apart by content)."""
    from kescl.models import Model
    from kescl.tables import AnisoTable, IsoTable

    if isinstance(source, (Model, MerlTableBRDF, AnisoTableBRDF)):
        return source
    if isinstance(source, (IsoTable, AnisoTable)):
        return _table_source(source, source.meta.get("path", "table"))
    path = Path(source)
    if not path.is_file():
        raise KesclError(f"{path}: no such model or table file; check the path.")
    if path.suffix.lower() == ".json":
        from kescl.models import load_model
        return load_model(path)
    from kescl.io import registry
    if not registry.by_suffix(path) and not any(f.sniff(path) for f in registry.FORMATS):
        raise KesclError(f"{path}: neither a model file (.json) nor a table kescl reads (its content "
                         f"and extension match none of {', '.join(registry.suffixes())}).")
    fmt = registry.detect(path)
    if not fmt.renderable:
        raise KesclError(f"{path}: a {fmt.title} cannot be rendered; render a model file (.json) or a "
                         "table.")
    return _table_source(registry.read_table(path), str(path))


# --- geometry (host, float64) -----------------------------------------------------------

@dataclass
class SurfaceSamples:
    """The surface points one image sees (float64 host twin of the geometry pass): hits only.

    An image has m = width * height * spp sub-pixel samples, sample s = k * pixels + pixel
    (one image-sized plane per sub-pixel offset k), pixel = row * width + col.
    sample: (n,) index of each hit sample; frame: (9, n)
    world-space tangent t and normal n (with b = n x t, the fabric frame at
    orientation 0), then the direction toward the camera in (t, b, n)
    coordinates; points: (n, 3) world positions of the hits.
    """

    shape: str
    width: int
    height: int
    spp: int
    sample: np.ndarray
    frame: np.ndarray
    points: np.ndarray

    @property
    def n(self) -> int:
        return int(self.sample.shape[0])

    @property
    def m(self) -> int:
        return self.width * self.height * self.spp

    @property
    def pixel(self) -> np.ndarray:
        return self.sample % (self.width * self.height)

    def hit(self) -> np.ndarray:
        """(m,) bool: which samples hit the surface."""
        out = np.zeros(self.m, bool)
        out[self.sample] = True
        return out

    def _rotate(self, wt, wb, wn, orientation):
        c, s = math.cos(orientation), math.sin(orientation)
        return np.stack([c * wt + s * wb, c * wb - s * wt, wn], axis=-1)

    @property
    def tangent(self) -> np.ndarray:
        return self.frame[0:3].T

    @property
    def normal(self) -> np.ndarray:
        return self.frame[3:6].T

    @property
    def bitangent(self) -> np.ndarray:
        return np.cross(self.normal, self.tangent)

    def local(self, w: np.ndarray, orientation: float = 0.0) -> np.ndarray:
        """World direction w (3,) in each sample's fabric frame at orientation psi: (n, 3)."""
        return self._rotate(self.tangent @ w, self.bitangent @ w, self.normal @ w, orientation)

    def local_view(self, orientation: float = 0.0) -> np.ndarray:
        """The direction toward the camera in each sample's fabric frame: (n, 3)."""
        return self._rotate(*self.frame[6:9], orientation)

    def coverage(self) -> np.ndarray:
        """Fraction of each pixel's samples that hit the surface: (height, width)."""
        return _coverage(self.sample, self.width, self.height, self.spp)

    def resolve(self, radiance: np.ndarray) -> np.ndarray:
        """Per-hit radiance (n, 3) -> image (height, width, 3): the mean over each pixel's spp samples."""
        return _resolve(self.sample, radiance, self.width, self.height, self.spp)


def _coverage(sample: np.ndarray, width: int, height: int, spp: int) -> np.ndarray:
    hit = np.zeros(width * height * spp)
    hit[sample] = 1.0
    return hit.reshape(spp, height, width).mean(axis=0)


def _resolve(sample: np.ndarray, radiance: np.ndarray, width: int, height: int, spp: int) -> np.ndarray:
    """Radiance of the hit samples (n, 3) -> (height, width, 3) float64, misses black."""
    full = np.zeros((width * height * spp, 3))
    full[sample] = radiance
    return full.reshape(spp, height, width, 3).mean(axis=0)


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


def _frame(t: np.ndarray, n: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(9, m) planes: unit t, n, and -d (toward the camera) in (t, b = n x t, n) coordinates."""
    t = t / np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    v = -d
    wt, wb, wn = (np.einsum("ij,ij->i", v, a) for a in (t, b, n))
    return np.concatenate([t.T, n.T, np.stack([wt, wb, wn])])


def _sphere(o, d):
    od = np.einsum("ij,ij->i", o, d)
    c = o - od[:, None] * d                        # the ray's closest approach to the centre
    disc = 1.0 - np.einsum("ij,ij->i", c, c)       # (not od^2 - |o|^2 + 1: that cancels at the limb)
    hit = disc >= 0.0
    p = o[hit] + (-od[hit] - np.sqrt(disc[hit]))[:, None] * d[hit]
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    t = np.array([1.0, 0.0, 0.0]) - n[:, :1] * n   # weft: world x projected onto the tangent plane
    weak = np.linalg.norm(t, axis=1) < 1e-9        # n = +-x: the hairy-ball point; any tangent will do
    t[weak] = np.array([0.0, 1.0, 0.0]) - n[weak, 1:2] * n[weak]
    return hit, p, t, n


def _to_height(o, d, z):
    """Ray parameter at which o + s d reaches height z (d pointing down)."""
    return (z - o[:, 2]) / d[:, 2]


def _swatch(o, d):
    p = o + _to_height(o, d, 0.0)[:, None] * d
    hit = (np.abs(p[:, 0]) <= 1.0) & (np.abs(p[:, 1]) <= 1.0)
    m = int(hit.sum())
    return hit, p[hit], np.tile([1.0, 0.0, 0.0], (m, 1)), np.tile([0.0, 0.0, 1.0], (m, 1))


def drape_height(x: np.ndarray, y: np.ndarray, slopes: bool = True):
    """The drape's height h(x, y) and, with slopes, (dh/dx, dh/dy): wandering folds and a bump."""
    h = np.zeros_like(x)
    hx = np.zeros_like(x) if slopes else None
    hy = np.zeros_like(x) if slopes else None
    for amp, kx, ky, phase, wamp, wky, wphase in DRAPE_FOLDS:
        arg = kx * x + ky * y + phase
        if wamp:
            arg = arg + wamp * np.sin(wky * y + wphase)
        h += amp * np.sin(arg)
        if slopes:
            ca = amp * np.cos(arg)
            hx += ca * kx
            hy += ca * (ky + wamp * wky * np.cos(wky * y + wphase))
    height, x0, y0, width = DRAPE_BUMP
    g = height * np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / width ** 2)
    h += g
    if slopes:
        hx += g * (-2.0 * (x - x0) / width ** 2)
        hy += g * (-2.0 * (y - y0) / width ** 2)
    return h, hx, hy


def _drape_bound() -> float:
    return sum(f[0] for f in DRAPE_FOLDS) + DRAPE_BUMP[0]


def _drape(o, d, steps: int):
    """First hit of each ray with the heightfield: march the slab |z| <= bound in ``steps`` equal
    steps, bisect, interpolate."""
    a = _drape_bound()
    s_top, s_bot = _to_height(o, d, a), _to_height(o, d, -a)
    # Rays that miss the slab's square footprint cannot hit the cloth.
    p_top, p_bot = o + s_top[:, None] * d, o + s_bot[:, None] * d
    lo_xy, hi_xy = np.minimum(p_top[:, :2], p_bot[:, :2]), np.maximum(p_top[:, :2], p_bot[:, :2])
    cand = np.nonzero(np.all((lo_xy <= 1.0) & (hi_xy >= -1.0), axis=1))[0]

    def gap(s, idx):
        p = o[idx] + s[:, None] * d[idx]
        inside = (np.abs(p[:, 0]) <= 1.0) & (np.abs(p[:, 1]) <= 1.0)
        h = drape_height(p[:, 0], p[:, 1], slopes=False)[0]
        return np.where(inside, p[:, 2] - h, 1.0)     # outside the square: no cloth to hit

    ds = (s_bot - s_top) / steps
    found = np.full(len(o), -1)
    g_prev = np.ones(len(o))                           # gap at the last step above the cloth
    g_hit = np.zeros(len(o))
    idx = cand
    k = 0
    while len(idx):                                     # march only the rays still searching
        k += 1
        g = gap(s_top[idx] + k * ds[idx], idx)
        below = g <= 0.0
        found[idx[below]] = k
        g_hit[idx[below]] = g[below]
        g_prev[idx[~below]] = g[~below]
        idx = idx[~below & (s_top[idx] + k * ds[idx] < s_bot[idx])]
    idx = np.nonzero(found > 0)[0]
    lo = s_top[idx] + (found[idx] - 1) * ds[idx]       # still above the cloth
    hi = lo + ds[idx]                                  # below it
    g_lo, g_hi = np.where(found[idx] > 1, g_prev[idx], gap(lo, idx)), g_hit[idx]
    for _ in range(DRAPE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        g = gap(mid, idx)
        above = g > 0.0
        lo, g_lo = np.where(above, mid, lo), np.where(above, g, g_lo)
        hi, g_hi = np.where(above, hi, mid), np.where(above, g_hi, g)
    s_hit = lo + (hi - lo) * g_lo / np.maximum(g_lo - g_hi, 1e-300)   # last step: linear
    p = o[idx] + s_hit[:, None] * d[idx]
    h, sx, sy = drape_height(p[:, 0], p[:, 1])
    # A ray that enters the square under the cloth "crosses" at the square's edge, not on the
    # cloth: it passes beneath the sheet (whose underside is not shaded), so it is a miss.
    on = np.abs(p[:, 2] - h) < DRAPE_ON_SURFACE
    idx, p, sx, sy = idx[on], p[on], sx[on], sy[on]
    n = np.stack([-sx, -sy, np.ones_like(sx)], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t = np.stack([np.ones_like(sx), np.zeros_like(sx), sx], axis=1)  # the weft follows the cloth's x lines
    hit = np.zeros(len(o), bool)
    hit[idx] = True
    return hit, p, t, n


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


def surface_samples(shape: str = "sphere", width: int = 256, height: int | None = None,
                    view_dir=None, fov: float = 0.0, spp: int = 1) -> SurfaceSamples:
    """Ray-cast one view of a shape on the host, float64 (fov: vertical field of view in radians,
    0 = orthographic): the hit samples and their frames. The geometry pass computes the same."""
    height, view, extent, dist = _view_setup(shape, width, height, view_dir, fov, spp)
    o, d = _rays(width, height, spp, view, extent, dist)
    if shape == "drape":
        hit, points, t, n = _drape(o, d, _drape_march(view, extent, dist, width, height))
    else:
        hit, points, t, n = {"sphere": _sphere, "swatch": _swatch}[shape](o, d)
    frame = np.ascontiguousarray(_frame(t, n, d[hit]))
    return SurfaceSamples(shape, width, height, spp, np.nonzero(hit)[0], frame, points)


# --- lights -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Light:
    """A directional light: unit world direction toward the light, RGB irradiance at normal incidence."""

    direction: np.ndarray
    irradiance: np.ndarray


def read_exr_rgb(path) -> np.ndarray:
    """An EXR image's R, G, B channels as float64 (H, W, 3)."""
    import OpenEXR

    path = Path(path)
    if not path.exists():
        raise KesclError(f"{path}: no such environment map; check the path.")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            ch = f.channels()
            planes = [ch[c].pixels for c in "RGB"] if all(c in ch for c in "RGB") else None
            if planes is None and "Y" in ch:
                planes = [ch["Y"].pixels] * 3
    except Exception as exc:  # OpenEXR raises plain exceptions for unreadable files
        raise KesclError(f"{path}: not a readable EXR image ({exc}).") from None
    if planes is None:
        raise KesclError(f"{path}: the EXR image has no R, G, B (or Y) channels.")
    rgb = np.stack(planes, axis=-1).astype(np.float64)
    if not np.all(np.isfinite(rgb)) or np.any(rgb < 0):
        raise KesclError(f"{path}: the environment map holds NaN, Inf or negative radiance.")
    return rgb


def environment_lights(env: np.ndarray, count: int = DEFAULT_ENV_LIGHTS, scale: float = 1.0) -> list[Light]:
    """A lat-long environment (H, W, 3 radiance) as ``count`` directional lights by median cut.

    Row 0 is the world zenith (+z), the last row the nadir; column u sits at
    azimuth phi = 2 pi (u + 1/2) / W from +x toward +y. The region holding the
    most energy (luminance x solid angle) is split at its energy median along
    its longer angular side until there are ``count`` regions; each becomes a
    light at its energy centroid carrying the region's integral of L d omega,
    so the lights' total irradiance equals the map's (Debevec 2005, "A median
    cut algorithm for light probe sampling").
    """
    env = np.asarray(env, dtype=np.float64) * scale
    if env.ndim != 3 or env.shape[2] != 3:
        raise KesclError(f"an environment map is an (H, W, 3) RGB image, got shape {list(env.shape)}.")
    if count < 1:
        raise KesclError(f"--env-lights must be at least 1, got {count}.")
    H, W, _ = env.shape
    theta = (np.arange(H) + 0.5) * (math.pi / H)
    phi = (np.arange(W) + 0.5) * (2.0 * math.pi / W)
    d_omega = (math.pi / H) * (2.0 * math.pi / W) * np.sin(theta)
    power = env * d_omega[:, None, None]                      # L d omega per pixel, RGB
    energy = power @ np.array([0.2126, 0.7152, 0.0722])       # luminance weight of each pixel
    sat = np.zeros((H + 1, W + 1))
    sat[1:, 1:] = energy.cumsum(0).cumsum(1)

    def total(r0, r1, c0, c1):
        return sat[r1, c1] - sat[r0, c1] - sat[r1, c0] + sat[r0, c0]

    heap = [(-total(0, H, 0, W), 0, H, 0, W)]
    done = []
    while heap and len(heap) + len(done) < count:
        e, r0, r1, c0, c1 = heapq.heappop(heap)
        if r1 - r0 == 1 and c1 - c0 == 1:
            done.append((r0, r1, c0, c1))
            continue
        width_ang = (c1 - c0) * math.sin(theta[(r0 + r1) // 2])
        if (c1 - c0 > 1 and width_ang >= (r1 - r0)) or r1 - r0 == 1:
            cum = np.array([total(r0, r1, c0, c) for c in range(c0 + 1, c1)])
            cut = c0 + 1 + int(np.argmin(np.abs(cum - 0.5 * (-e))))
            parts = [(r0, r1, c0, cut), (r0, r1, cut, c1)]
        else:
            cum = np.array([total(r0, r, c0, c1) for r in range(r0 + 1, r1)])
            cut = r0 + 1 + int(np.argmin(np.abs(cum - 0.5 * (-e))))
            parts = [(r0, cut, c0, c1), (cut, r1, c0, c1)]
        for p in parts:
            heapq.heappush(heap, (-total(*p), *p))
    lights = []
    for _, *region in heap:
        done.append(tuple(region))
    for r0, r1, c0, c1 in done:
        block = power[r0:r1, c0:c1]
        w = energy[r0:r1, c0:c1]
        dirs = direction(*np.meshgrid(theta[r0:r1], phi[c0:c1], indexing="ij"))
        centroid = (dirs * (w if w.sum() > 0 else np.ones_like(w))[..., None]).sum((0, 1))
        lights.append(Light(_unit(centroid, "environment light"), block.sum((0, 1))))
    return lights


# --- shading --------------------------------------------------------------------------------

@dataclass
class Scene:
    """Everything a preview needs besides the BRDF (angles in radians, directions as world vectors).

    shape: sphere, swatch or drape. width, height: pixels (height defaults to
    width). view_dir, light_dir: unit vectors toward the camera and the light
    (None: theta 40, phi -90 and theta 50, phi -50 degrees). fov: vertical
    field of view, 0 for an orthographic camera. spp: sub-pixel samples.
    light_rgb: the light's irradiance at normal incidence (0: environment only).
    env: a lat-long EXR path or (H, W, 3) radiance array, sampled by
    env_lights median-cut lights, times env_scale. orientation: the weft's
    angle psi from the shape's reference tangent. tint: a Lambertian dye
    albedo (RGB) added to the BRDF as tint / pi (the seed's black fabric, dyed).
    precision: float32 or float64 kernel.
    """

    shape: str = "sphere"
    width: int = 256
    height: int | None = None
    view_dir: object = None
    light_dir: object = None
    fov: float = math.radians(DEFAULT_FOV_DEG)
    spp: int = 4
    light_rgb: object = (1.0, 1.0, 1.0)
    env: object = None
    env_lights: int = DEFAULT_ENV_LIGHTS
    env_scale: float = 1.0
    orientation: float = 0.0
    tint: object = None
    precision: str = "float32"

    def samples(self) -> SurfaceSamples:
        return surface_samples(self.shape, self.width, self.height, self.view_dir, self.fov, self.spp)

    def lights(self) -> list[Light]:
        lights = []
        rgb = np.broadcast_to(np.asarray(self.light_rgb, dtype=np.float64), (3,))
        if np.any(rgb != 0):
            d = (direction(*np.radians(DEFAULT_LIGHT_DEG[self.shape])) if self.light_dir is None
                 else self.light_dir)
            lights.append(Light(_unit(d, "light"), rgb.copy()))
        if self.env is not None:
            image = read_exr_rgb(self.env) if isinstance(self.env, (str, os.PathLike)) else self.env
            lights += environment_lights(image, self.env_lights, self.env_scale)
        if not lights:
            raise KesclError("nothing lights the scene: give a light (non-zero --light-rgb) or --env.")
        return lights


def _dye(tint) -> np.ndarray:
    return np.zeros(3) if tint is None else np.broadcast_to(np.asarray(tint, dtype=np.float64), (3,))


def reference_radiance(source, samples: SurfaceSamples, lights, orientation: float = 0.0,
                       tint=None) -> np.ndarray:
    """float64 NumPy twin of the shading pass: per-sample radiance (n, 3)."""
    source = load_source(source)
    dye = _dye(tint)
    wo = samples.local_view(orientation)
    out = np.zeros((samples.n, 3))
    for light in lights:
        wi = samples.local(light.direction, orientation)
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        f = source.reference(wi, wo) + np.where(up, 1.0 / math.pi, 0.0)[:, None] * dye
        out += f * np.where(up, wi[:, 2], 0.0)[:, None] * light.irradiance
    return out


def _view_source() -> str:
    from kescl.cl.context import kernel_source

    return kernel_source("common.h") + "\n" + kernel_source("render_view.cl")


@functools.lru_cache(maxsize=None)
def _view_program(double: bool):
    import pyopencl as cl

    from kescl.cl.context import get_context

    src = ("#define KESCL_DOUBLE 1\n" if double else "") + _view_source()
    return cl.Program(get_context(), src).build(options=["-cl-std=CL1.2"])


class _BufferPool:
    """Device buffers handed back by finished renderers, reused by the next of the same size.

    A fresh buffer's first touch page-faults (about 10 ms per 36 MB here, as long
    as the sphere's whole geometry pass), so a turntable, a report's renders or a
    benchmark's repeats reuse them. A buffer is never shared: take() removes it
    from the pool, and only a renderer that has been freed gives its buffers back.
    """

    KEEP = 8                                # at most this many idle buffers are kept

    def __init__(self):
        self._free: list = []

    def take(self, nbytes: int):
        import pyopencl as cl

        from kescl.cl.context import get_context

        for k, buf in enumerate(self._free):
            if buf.size == nbytes:
                return self._free.pop(k)
        return cl.Buffer(get_context(), cl.mem_flags.READ_WRITE, nbytes)

    def give(self, buffers) -> None:
        self._free = (list(buffers) + self._free)[: self.KEEP]


_POOL = _BufferPool()


class Renderer:
    """One view's m = width * height * spp samples on the OpenCL device; render() and shade() light them.

    Renderer(scene) runs the geometry pass (kernels/render_view.cl) on the
    device; Renderer.from_samples(samples) uploads host geometry instead (its
    float64 twin, for tests and references). Either way the device holds the
    9 frame planes and the hit byte of every sample, zeros where the ray missed.
    """

    def __init__(self, scene, precision: str | None = None):
        import pyopencl as cl

        from kescl.cl.context import get_context, get_queue

        if isinstance(scene, SurfaceSamples):
            raise TypeError("use Renderer.from_samples for host geometry")
        sc = scene if isinstance(scene, Scene) else Scene(**scene)
        height, view, extent, dist = _view_setup(sc.shape, sc.width, sc.height, sc.view_dir, sc.fov, sc.spp)
        self._setup(sc.shape, height, sc.width, sc.spp, precision or sc.precision)
        right, up = _camera_basis(view)
        cam = np.zeros(16)
        cam[0:3], cam[3:6], cam[6:9] = right, up, view
        cam[9] = 2.0 * extent / min(self.width, self.height)
        cam[10] = 0.0 if math.isinf(dist) else dist
        cam[11], cam[12] = self.width, self.height
        ctx, q = get_context(), get_queue()
        to_dev = lambda a: cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                                     hostbuf=np.ascontiguousarray(a, dtype=self.dtype))
        args = [to_dev(cam), to_dev(_subpixel_offsets(self.spp))]
        if sc.shape == "drape":
            table = np.concatenate([[len(DRAPE_FOLDS)], np.ravel(DRAPE_FOLDS), DRAPE_BUMP])
            args += [to_dev(table), self.dtype(_drape_bound()),
                     np.uint32(_drape_march(view, extent, dist, self.width, self.height)),
                     np.uint32(DRAPE_BISECTIONS), self.dtype(DRAPE_ON_SURFACE)]
        cl.Kernel(_view_program(self.double), f"geometry_{sc.shape}")(
            q, (self.width, self.height * self.spp), None, *args, self._frame, self._hits)

    @classmethod
    def from_samples(cls, samples: SurfaceSamples, precision: str = "float32") -> "Renderer":
        import pyopencl as cl

        from kescl.cl.context import get_queue

        self = cls.__new__(cls)
        self._setup(samples.shape, samples.height, samples.width, samples.spp, precision)
        frame = np.zeros((9, self.m), dtype=self.dtype)
        frame[:, samples.sample] = samples.frame
        q = get_queue()
        cl.enqueue_copy(q, self._frame, frame)
        cl.enqueue_copy(q, self._hits, samples.hit().astype(np.uint8))
        return self

    def _setup(self, shape, height, width, spp, precision):
        self.shape, self.width, self.height, self.spp = shape, width, height, spp
        self.m = width * height * spp
        self.double = precision == "float64"
        self.dtype = np.float64 if self.double else np.float32
        size = np.dtype(self.dtype).itemsize
        self._frame, self._hits, self._acc = (_POOL.take(9 * self.m * size), _POOL.take(self.m),
                                              _POOL.take(3 * self.m * size))
        weakref.finalize(self, _POOL.give, (self._frame, self._hits, self._acc))
        self._params = (None, None)              # (source, device buffer): one-entry cache
        self._kernels = {}

    @functools.cached_property
    def sample(self) -> np.ndarray:
        """Indices of the samples that hit the surface (as SurfaceSamples.sample)."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        hit = np.empty(self.m, dtype=np.uint8)
        cl.enqueue_copy(get_queue(), hit, self._hits)
        return np.flatnonzero(hit)

    @property
    def hit(self) -> np.ndarray:
        """(m,) bool: which samples hit the surface."""
        out = np.zeros(self.m, bool)
        out[self.sample] = True
        return out

    def frames(self) -> np.ndarray:
        """The 9 frame planes of the hit samples, (9, n), as the device holds them."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        out = np.empty((9, self.m), dtype=self.dtype)
        cl.enqueue_copy(get_queue(), out, self._frame)
        return out[:, self.sample]

    def _param_buffer(self, source):
        import pyopencl as cl

        from kescl.cl.context import get_context

        if self._params[0] is not source:
            p = np.ascontiguousarray(source.pack(), dtype=self.dtype)
            limit = get_context().devices[0].max_mem_alloc_size
            if p.nbytes > limit:
                raise KesclError(f"{getattr(source, 'source', 'the table')}: {p.nbytes / 2**30:.1f} GiB "
                                 f"in {np.dtype(self.dtype).name} exceeds the OpenCL device's "
                                 f"{limit / 2**30:.1f} GiB buffer limit; render a smaller table.")
            buf = cl.Buffer(get_context(), cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=p)
            self._params = (source, buf)
        return self._params[1]

    def _kernel(self, source):
        import pyopencl as cl

        from kescl.cl.context import program_for

        cls = type(source)
        if cls not in self._kernels:
            self._kernels[cls] = cl.Kernel(program_for(cls, self.double, extra=("render.cl",)),
                                           "render_light")
        return self._kernels[cls]

    def _shade_on_device(self, source, lights, orientation, tint) -> None:
        """Run the shading pass, one launch per light, into the device's acc planes."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        source = load_source(source)
        q = get_queue()
        kernel, pbuf, dt = self._kernel(source), self._param_buffer(source), self.dtype
        cl.enqueue_fill_buffer(q, self._acc, dt(0), 0, 3 * self.m * np.dtype(dt).itemsize)
        c, s = math.cos(orientation), math.sin(orientation)
        dye = _dye(tint)
        for light in lights:
            kernel(q, (self.m,), None, self._frame, np.uint32(self.m), *map(dt, light.direction),
                   *map(dt, light.irradiance), dt(c), dt(s), *map(dt, dye), pbuf, self._acc)

    def shade(self, source, lights, orientation: float = 0.0, tint=None) -> np.ndarray:
        """Radiance of the hit samples, (n, 3), in the order of ``sample``."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        self._shade_on_device(source, lights, orientation, tint)
        out = np.empty((3, self.m), dtype=self.dtype)
        cl.enqueue_copy(get_queue(), out, self._acc)
        return out[:, self.sample].T

    def render(self, source, lights, orientation: float = 0.0, tint=None) -> tuple[np.ndarray, np.ndarray]:
        """(rgb (height, width, 3), alpha (height, width)), float64, resolved on the device."""
        import pyopencl as cl

        from kescl.cl.context import get_context, get_queue

        self._shade_on_device(source, lights, orientation, tint)
        ctx, q, dt, mf = get_context(), get_queue(), self.dtype, cl.mem_flags
        pixels = self.width * self.height
        size = np.dtype(dt).itemsize
        rgb_buf = cl.Buffer(ctx, mf.WRITE_ONLY, 3 * pixels * size)
        alpha_buf = cl.Buffer(ctx, mf.WRITE_ONLY, pixels * size)
        cl.Kernel(_view_program(self.double), "resolve_pixels")(
            q, (pixels,), None, np.uint32(self.spp), self._acc, self._hits, rgb_buf, alpha_buf)
        rgb, alpha = np.empty((3, pixels), dtype=dt), np.empty(pixels, dtype=dt)
        cl.enqueue_copy(q, rgb, rgb_buf)
        cl.enqueue_copy(q, alpha, alpha_buf)
        return (rgb.T.reshape(self.height, self.width, 3).astype(np.float64),
                alpha.reshape(self.height, self.width).astype(np.float64))

    def image(self, radiance: np.ndarray) -> np.ndarray:
        """Per-hit radiance (n, 3) -> (height, width, 3) float64 on the host (render() does it on
        the device): each pixel's mean over its samples."""
        return _resolve(self.sample, radiance, self.width, self.height, self.spp)

    def coverage(self) -> np.ndarray:
        """Fraction of each pixel's samples that hit the surface: (height, width)."""
        return _coverage(self.sample, self.width, self.height, self.spp)


@dataclass
class RenderResult:
    """Linear RGB radiance (H, W, 3) and coverage alpha (H, W) of one image."""

    rgb: np.ndarray
    alpha: np.ndarray
    seconds: float


def render_layers(source, **scene) -> RenderResult:
    """Render and return radiance and alpha; the keywords are :class:`Scene`'s."""
    t0 = time.perf_counter()
    sc = Scene(**scene)
    source = load_source(source)
    rgb, alpha = Renderer(sc).render(source, sc.lights(), sc.orientation, sc.tint)
    return RenderResult(rgb, alpha, time.perf_counter() - t0)


def render(source, **scene) -> np.ndarray:
    """Linear RGB radiance (H, W, 3) of a fabric preview (background 0).

    source: a Model, a table, or a path to either; keywords: :class:`Scene`
    (shape, width, height, view_dir, light_dir, fov, spp, light_rgb, env,
    env_lights, env_scale, orientation, tint, precision).
    """
    return render_layers(source, **scene).rgb


# --- images -----------------------------------------------------------------------------------

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
AUTO_PERCENTILE = 99.5        # auto exposure maps this percentile of covered luminance to white...
AUTO_MEDIAN = 0.18            # ...unless that lifts the median above mid-grey (a near-uniform image)


def auto_exposure(rgb: np.ndarray, alpha: np.ndarray | None = None) -> float:
    """Exposure in stops: the bright end of the lit surface (AUTO_PERCENTILE) to 1, but no brighter
    than the median at AUTO_MEDIAN, so a nearly uniform swatch stays mid-grey instead of white."""
    lum = rgb @ LUMINANCE
    mask = (alpha > 0) if alpha is not None else np.ones(lum.shape, bool)
    values = lum[mask & (lum > 0)]
    if not values.size:
        return 0.0
    return float(min(-math.log2(np.percentile(values, AUTO_PERCENTILE)),
                     math.log2(AUTO_MEDIAN / np.median(values))))


def tone_map(rgb: np.ndarray, alpha: np.ndarray | None = None, exposure: float | None = None,
             background=(0.16, 0.16, 0.18)) -> np.ndarray:
    """Linear radiance -> 8-bit sRGB (H, W, 3): exposure (stops; None = auto), ACES-fitted curve
    (Narkowicz 2015), sRGB transfer, then the background (sRGB 0-1) under uncovered pixels."""
    ev = auto_exposure(rgb, alpha) if exposure is None else exposure
    x = np.maximum(rgb, 0.0) * 2.0 ** ev
    y = np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    srgb = np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1 / 2.4) - 0.055)
    if alpha is not None:
        a = np.clip(alpha, 0.0, 1.0)[..., None]
        srgb = a * srgb + (1.0 - a) * np.asarray(background, dtype=np.float64)
    return np.round(np.clip(srgb, 0.0, 1.0) * 255.0).astype(np.uint8)


def save_png(rgb: np.ndarray, path, alpha: np.ndarray | None = None, exposure: float | None = None,
             background=(0.16, 0.16, 0.18), note: str = "") -> Path:
    """Tone-map linear RGB (or write an 8-bit image as is) to an sRGB PNG, atomically."""
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    image = rgb if rgb.dtype == np.uint8 else tone_map(rgb, alpha, exposure, background)
    info = PngInfo()
    if note:
        info.add_text("Description", note)
    with atomic_write(path, "wb") as fh:
        Image.fromarray(image).save(fh, format="PNG", pnginfo=info, optimize=True)
    return Path(path)


def save_exr(rgb: np.ndarray, path, alpha: np.ndarray | None = None) -> Path:
    """Linear RGB (and alpha as A) as a float32 EXR, atomically."""
    import OpenEXR

    channels = {c: np.ascontiguousarray(rgb[..., k], dtype=np.float32) for k, c in enumerate("RGB")}
    if alpha is not None:
        channels["A"] = np.ascontiguousarray(alpha, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_write(path, "wb") as fh:
        OpenEXR.File(header, channels).write(fh)
    return Path(path)


# --- turntable ----------------------------------------------------------------------------------

def turntable(source, frames: int = 8, **scene):
    """Renders over fabric orientation psi = k 180/frames degrees, k = 0..frames-1 (a woven fabric
    repeats after 180): (list of RenderResult, list of psi in radians). One geometry serves all;
    the keywords are :class:`Scene`'s (its orientation is replaced)."""
    if frames < 1:
        raise KesclError(f"--turntable needs at least 1 frame, got {frames}.")
    sc = Scene(**scene)
    source = load_source(source)
    lights, renderer = sc.lights(), Renderer(sc)
    psis = [k * math.pi / frames for k in range(frames)]
    results = []
    for psi in psis:
        t0 = time.perf_counter()
        results.append(RenderResult(*renderer.render(source, lights, psi, sc.tint), time.perf_counter() - t0))
    return results, psis


def contact_sheet(images: list[np.ndarray], labels: list[str], columns: int = 4,
                  gap: int = 4, background=(40, 40, 46)) -> np.ndarray:
    """8-bit tiles (all the same size) in a grid with a label under each: (H, W, 3) uint8."""
    from PIL import Image, ImageDraw

    h, w, _ = images[0].shape
    cols = max(1, min(columns, len(images)))
    rows = -(-len(images) // cols)
    label_h = 14
    sheet = Image.new("RGB", (cols * w + (cols + 1) * gap, rows * (h + label_h) + (rows + 1) * gap),
                      background)
    draw = ImageDraw.Draw(sheet)
    for k, (img, text) in enumerate(zip(images, labels)):
        r, c = divmod(k, cols)
        x, y = gap + c * (w + gap), gap + r * (h + label_h + gap)
        sheet.paste(Image.fromarray(img), (x, y))
        draw.text((x + 2, y + h + 1), text, fill=(225, 225, 225))
    return np.asarray(sheet)


# --- benchmark ------------------------------------------------------------------------------------

def bench_render(model, name: str, width: int = 512, shape: str = "sphere", spp: int = 4,
                 precision: str = "float32", repeats: int = 3) -> dict:
    """One light over a width x width view (spp samples per pixel, the CLI's default preview): OpenCL
    against the float64 NumPy reference for the same samples, in one run.

    Every time is the best of ``repeats`` (the box is shared; the best run is
    the least disturbed), after a warm-up render that compiles: "render_seconds"
    a whole render() call (geometry pass, shading pass, resolve, read-back),
    "reference_render_seconds" its float64 NumPy twin (surface_samples,
    reference_radiance, resolve) for the same pixels; "seconds" the shading
    pass alone and "reference_seconds" reference_radiance alone. Errors
    compare the two pipelines' radiance on the samples both hit, above 1e-6
    of the peak.
    """
    from kescl.cl.context import get_queue

    def best(fn):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        return min(times), out

    sc = Scene(shape=shape, width=width, spp=spp, precision=precision)
    lights = sc.lights()
    render(model, shape=shape, width=width, spp=spp, precision=precision)    # warm-up: build, cache
    t_render, _ = best(lambda: render(model, shape=shape, width=width, spp=spp, precision=precision))
    renderer = Renderer(sc)
    t_cl, _ = best(lambda: (renderer._shade_on_device(model, lights, 0.0, None), get_queue().finish()))
    got = renderer.shade(model, lights)

    def reference_render():
        s = sc.samples()
        return s, s.resolve(reference_radiance(model, s, lights))

    t_ref_render, (samples, _) = best(reference_render)
    t_ref, ref = best(lambda: reference_radiance(model, samples, lights))
    both = renderer.hit & samples.hit()
    want_all, got_all = np.zeros((renderer.m, 3)), np.zeros((renderer.m, 3))
    want_all[samples.sample], got_all[renderer.sample] = ref, got
    got, want = got_all[both], want_all[both]
    floor = 1e-6 * float(want.max())
    big = want > floor
    rel = np.abs(got - want)[big] / want[big]
    return {
        "name": name, "model": getattr(model, "name", "table"), "shape": shape,
        "pixels": width * width, "spp": spp, "samples": renderer.m, "hits": int(len(renderer.sample)),
        "precision": precision,
        "render_seconds": round(t_render, 4), "reference_render_seconds": round(t_ref_render, 4),
        "render_speedup": round(t_ref_render / t_render, 1),
        "seconds": round(t_cl, 4), "reference_seconds": round(t_ref, 4), "speedup": round(t_ref / t_cl, 1),
        "hit_mismatch": int(np.sum(renderer.hit != samples.hit())),
        "max_rel_err": float(rel.max()) if rel.size else 0.0,
        "p999_rel_err": float(np.percentile(rel, 99.9)) if rel.size else 0.0,
        "floor": floor,
    }
