"""The float64 NumPy twin of the device renderer: ray hits, tangent frames and shading on the host.

Tests and the render benchmark hold the OpenCL passes to it; `kescl render`
itself runs on the device (:mod:`kescl.render.device`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kescl.render.camera import _rays, _view_setup
from kescl.render.drape import DRAPE_BISECTIONS, DRAPE_ON_SURFACE, _drape_bound, drape_height
from kescl.render.camera import _drape_march
from kescl.render.sources import load_source


# --- geometry --------------------------------------------------------------------------------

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
        return _hit_mask(self.sample, self.m)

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


def _hit_mask(sample: np.ndarray, m: int) -> np.ndarray:
    out = np.zeros(m, bool)
    out[sample] = True
    return out


def _coverage(sample: np.ndarray, width: int, height: int, spp: int) -> np.ndarray:
    hit = np.zeros(width * height * spp)
    hit[sample] = 1.0
    return hit.reshape(spp, height, width).mean(axis=0)


def _resolve(sample: np.ndarray, radiance: np.ndarray, width: int, height: int, spp: int) -> np.ndarray:
    """Radiance of the hit samples (n, 3) -> (height, width, 3) float64, misses black."""
    full = np.zeros((width * height * spp, 3))
    full[sample] = radiance
    return full.reshape(spp, height, width, 3).mean(axis=0)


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


def _footprint(o, d):
    """Ray parameters (enter, leave) of the prism over the square |x|, |y| <= 1; enter >= leave:
    the ray never passes over the square."""
    enter, leave = np.full(len(o), -np.inf), np.full(len(o), np.inf)
    for a in (0, 1):
        oa, da = o[:, a], d[:, a]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-1.0 - oa) / da, (1.0 - oa) / da
        still = da == 0.0                                  # parallel to the walls: always or never over
        out = np.abs(oa) > 1.0
        enter = np.maximum(enter, np.where(still, np.where(out, np.inf, -np.inf), np.minimum(t1, t2)))
        leave = np.minimum(leave, np.where(still, np.where(out, -np.inf, np.inf), np.maximum(t1, t2)))
    return enter, leave


def _drape(o, d, steps: int):
    """First hit of each ray with the heightfield: march the ray's stretch over the cloth (the slab
    |z| <= bound, clipped to the square) in ``steps`` equal steps, bisect, interpolate.

    The stretch ends exactly where the ray leaves the square, so a ray that meets the cloth's
    far edge between two steps is found there: the silhouette is exact per sample, and the
    samples of a pixel anti-alias it (a march over the whole slab stair-stepped it).
    """
    a = _drape_bound()
    enter, leave = _footprint(o, d)
    s_top = np.maximum(_to_height(o, d, a), enter)
    s_bot = np.minimum(_to_height(o, d, -a), leave)

    def gap(s, idx):
        p = o[idx] + s[:, None] * d[idx]
        # Over the square by construction: the clip only absorbs rounding at the stretch's ends.
        h = drape_height(np.clip(p[:, 0], -1.0, 1.0), np.clip(p[:, 1], -1.0, 1.0), slopes=False)[0]
        return p[:, 2] - h

    cand = np.nonzero(s_top < s_bot)[0]
    g_top = gap(s_top[cand], cand)
    # A ray that enters the square under the cloth passes beneath the sheet (whose underside is
    # not shaded): a miss.
    cand = cand[g_top > 0.0]
    ds = (s_bot - s_top) / steps
    found = np.full(len(o), -1)
    g_prev = np.ones(len(o))                           # gap at the last step above the cloth
    g_prev[cand] = g_top[g_top > 0.0]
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
        idx = idx[~below & (k < steps)]
    idx = np.nonzero(found > 0)[0]
    lo = s_top[idx] + (found[idx] - 1) * ds[idx]       # still above the cloth
    hi = lo + ds[idx]                                  # below it
    g_lo, g_hi = g_prev[idx], g_hit[idx]
    for _ in range(DRAPE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        g = gap(mid, idx)
        above = g > 0.0
        lo, g_lo = np.where(above, mid, lo), np.where(above, g, g_lo)
        hi, g_hi = np.where(above, hi, mid), np.where(above, g_hi, g)
    s_hit = lo + (hi - lo) * g_lo / np.maximum(g_lo - g_hi, 1e-300)   # last step: linear
    p = o[idx] + s_hit[:, None] * d[idx]
    p[:, :2] = np.clip(p[:, :2], -1.0, 1.0)            # a hit on the far edge, rounded past it
    h, sx, sy = drape_height(p[:, 0], p[:, 1])
    on = np.abs(p[:, 2] - h) < DRAPE_ON_SURFACE         # a guard: the bracket always holds a root
    idx, p, sx, sy = idx[on], p[on], sx[on], sy[on]
    n = np.stack([-sx, -sy, np.ones_like(sx)], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t = np.stack([np.ones_like(sx), np.zeros_like(sx), sx], axis=1)  # the weft follows the cloth's x lines
    hit = np.zeros(len(o), bool)
    hit[idx] = True
    return hit, p, t, n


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


# --- shading --------------------------------------------------------------------------------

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
