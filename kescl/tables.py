"""BRDF tables in memory: the isotropic MERL-style table and the anisotropic 4D table.

One home for what a table *is*, apart from how it is computed (kescl.tabulate,
kescl.tabulate_aniso) and how it is stored (kescl.io): the array layouts, the
bin conventions (where each bin's value is sampled), the horizon masks and the
shape checks, and the two table-to-table operations ``kescl convert`` offers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError

# MoonRay's default anisotropic table (AnisotropicBsdfTable(reciprocal = true)).
MOONRAY_SHAPE = (90, 360, 90, 180)
MAX_AXIS = 65535  # the tabulation kernel packs theta_d | phi_d << 16
DEFAULT_PHI_H_BINS = 360
# Where an anisotropic bin's value is sampled (formats/merl-aniso.md): at its lower
# edge, where MoonRay's writer puts it and its interpolating lookups expect it (the
# default), or at its centre, where a constant (nearest-bin) lookup is best.
LOWER_EDGE, CENTRE = "lower-edge", "centre"
SAMPLINGS = (LOWER_EDGE, CENTRE)


@dataclass
class IsoTable:
    """An isotropic half/difference table: rgb (n_th, n_td, n_pd, 3) in 1/sr, valid mask."""

    rgb: np.ndarray
    valid: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.valid.shape


@dataclass
class AnisoTable:
    """A 4D half/difference table: rgb (n_th, n_ph, n_td, n_pd, 3) in 1/sr.

    Cells whose wi or wo lie below the horizon hold 0; :attr:`valid` is their
    (n_th, n_td, n_pd) mask, the same for every phi_h. ``reciprocal`` says the
    phi_d axis spans [0, pi) (True) or [0, 2 pi) (False); ``sampling`` says
    where each bin's value was sampled (LOWER_EDGE or CENTRE).
    """

    rgb: np.ndarray
    reciprocal: bool = True
    meta: dict = field(default_factory=dict)
    sampling: str = LOWER_EDGE

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return tuple(int(n) for n in self.rgb.shape[:4])

    @property
    def valid(self) -> np.ndarray:
        th, _, td, pd = aniso_sample_angles(self.shape, self.reciprocal, self.sampling)
        return geo.above_horizon_mask(th, td, pd)


def phi_d_span(reciprocal: bool) -> float:
    return np.pi if reciprocal else 2.0 * np.pi


def check_sampling(sampling: str) -> str:
    if sampling not in SAMPLINGS:
        raise KesclError(f"sampling '{sampling}' is not one of {', '.join(SAMPLINGS)}.")
    return sampling


def aniso_sample_angles(shape=MOONRAY_SHAPE, reciprocal: bool = True, sampling: str = LOWER_EDGE):
    """Per-axis sample angles (radians) of the bins: theta_h, phi_h, theta_d, phi_d.

    Bin i of n sits at index variable u = i (lower edge) or i + 1/2 (centre), with
    theta_h = (u / n)^2 pi/2 (the square-root map) and the other axes linear in u.
    """
    n_th, n_ph, n_td, n_pd = shape
    offset = 0.5 if check_sampling(sampling) == CENTRE else 0.0
    theta_h = ((np.arange(n_th) + offset) / n_th) ** 2 * (0.5 * np.pi)
    phi_h = (np.arange(n_ph) + offset) * (2.0 * np.pi / n_ph)
    theta_d = (np.arange(n_td) + offset) * (0.5 * np.pi / n_td)
    phi_d = (np.arange(n_pd) + offset) * (phi_d_span(reciprocal) / n_pd)
    return theta_h, phi_h, theta_d, phi_d


def aniso_bin_centers(shape=MOONRAY_SHAPE, reciprocal: bool = True):
    """The bin centres (the CENTRE sampling's angles)."""
    return aniso_sample_angles(shape, reciprocal, CENTRE)


def mirror_index(n: int, sampling: str) -> np.ndarray:
    """Bin k's image under angle -> -angle (mod the axis' period): n - 1 - k for centres,
    (n - k) mod n for lower edges."""
    k = np.arange(n)
    return n - 1 - k if sampling == CENTRE else (n - k) % n


def check_shape(shape, reciprocal: bool = True) -> tuple[int, int, int, int]:
    """The shape as four ints, or a KesclError saying what is wrong with it."""
    try:
        dims = tuple(int(n) for n in shape)
    except (TypeError, ValueError):
        raise KesclError(f"an anisotropic table shape is four integers, got {shape!r}.") from None
    if len(dims) != 4 or any(n < 1 for n in dims):
        raise KesclError(f"an anisotropic table shape is four positive integers (theta_h, phi_h, "
                         f"theta_d, phi_d), got {dims}.")
    if dims[2] > MAX_AXIS or dims[3] > MAX_AXIS:
        raise KesclError(f"theta_d and phi_d resolutions above {MAX_AXIS} are not supported, got {dims}.")
    if not reciprocal and dims[3] % 2:
        raise KesclError(f"a non-reciprocal table spans phi_d over 360 degrees and needs an even "
                         f"phi_d resolution, got {dims[3]}.")
    return dims


def to_centres(rgb: np.ndarray, periodic_last: bool = True) -> np.ndarray:
    """Lower-edge samples (theta_h, theta_d, phi_d, 3) resampled at the bin centres by
    MoonRay's own linear interpolation: halfway to the next sample on each axis, the
    next clamped on theta_h and theta_d and wrapped on phi_d, as its lookup does."""
    out = rgb
    for axis in range(3):
        nxt = np.roll(out, -1, axis=axis)
        if axis < 2 or not periodic_last:
            last = [slice(None)] * out.ndim
            last[axis] = slice(-1, None)
            nxt[tuple(last)] = out[tuple(last)]
        out = 0.5 * (out + nxt)
    return out


def isotropize(table: AnisoTable) -> IsoTable:
    """The rotation average of an anisotropic table (midpoint rule over its phi_h bins).

    A non-reciprocal table's phi_d and phi_d + pi halves are averaged too, so the
    result spans phi_d over [0, pi) as the MERL format does. A lower-edge table is
    resampled at the bin centres the MERL format uses (:func:`to_centres`), and a
    cell counts as above the horizon when any part of it is (as tabulate_iso does).
    """
    n_th, _, n_td, n_pd = table.shape
    n_iso = n_pd if table.reciprocal else n_pd // 2
    rgb = np.empty((n_th, n_td, n_iso, 3))
    for i, slab in enumerate(table.rgb):  # one theta_h slab at a time (tables are mapped)
        mean = np.asarray(slab, dtype=np.float64).mean(axis=0)
        rgb[i] = mean if table.reciprocal else 0.5 * (mean[:, :n_iso] + mean[:, n_iso:])
    if table.sampling == LOWER_EDGE:
        rgb = to_centres(rgb)
    # MERL's rule: a cell counts when any part of it is above the horizon (a centre table
    # holds 0 in the cells whose centre is below, so they read 0 rather than the marker)
    valid = geo.merl_above_horizon((n_th, n_td, n_iso))
    rgb[~valid] = 0.0
    meta = {**table.meta, "isotropized_from": table.meta.get("path", "anisotropic table")}
    return IsoTable(rgb=rgb, valid=valid, meta=meta)


def anisotropize(table: IsoTable, n_phi_h: int = DEFAULT_PHI_H_BINS) -> AnisoTable:
    """An isotropic table as a (reciprocal) anisotropic one: the same at every phi_h.

    The result is a read-only broadcast view, so it costs no memory until written;
    its samples stay where the MERL table's are, at the bin centres.
    """
    if n_phi_h < 1:
        raise KesclError(f"--phi-h-bins must be at least 1, got {n_phi_h}.")
    n_th, n_td, n_pd = table.shape
    rgb = np.where(table.valid[..., None], table.rgb, 0.0).astype(np.float32)
    view = np.broadcast_to(rgb[:, None], (n_th, n_phi_h, n_td, n_pd, 3))
    return AnisoTable(rgb=view, reciprocal=True, meta=dict(table.meta), sampling=CENTRE)


def aniso_interpolation(sampling: str) -> str:
    """MoonRay's lookup for where an anisotropic table's samples sit (kescl.io.aniso.lookup):
    quadrilinear for lower edges, whose weights put sample k at index k; the nearest bin
    (constant) for centres, which it reads without a half-bin offset."""
    return "quadrilinear" if check_sampling(sampling) == LOWER_EDGE else "constant"


def table_brdf(table):
    """The table as a BRDF f(wi, wo) -> (N, 3) in 1/sr: MoonRay's quadrilinear lookup of a
    lower-edge anisotropic table, its nearest-bin lookup of a centre one, and the nearest bin
    (the MERL index maps scaled to the table's shape) of an isotropic table."""
    if isinstance(table, AnisoTable):
        from kescl.io.aniso import lookup

        interp = aniso_interpolation(table.sampling)
        return lambda wi, wo: lookup(table, wi, wo, interp)
    n_th, n_td, n_pd = table.shape
    flat = np.where(table.valid[..., None], table.rgb, 0.0).reshape(-1, 3)

    def f(wi, wo):
        with np.errstate(invalid="ignore", divide="ignore"):
            th, _, td, pd = (np.nan_to_num(a) for a in geo.dirs_to_half_diff(wi, wo))
        pd = np.where(pd < 0, pd + np.pi, pd)
        i = np.clip((np.sqrt(np.maximum(th, 0) / (0.5 * np.pi)) * n_th).astype(np.int64), 0, n_th - 1)
        j = np.clip((td / (0.5 * np.pi) * n_td).astype(np.int64), 0, n_td - 1)
        k = np.clip((pd / np.pi * n_pd).astype(np.int64), 0, n_pd - 1)
        up = (np.asarray(wi)[:, 2] > 0) & (np.asarray(wo)[:, 2] > 0)
        return np.where(up[:, None], flat[(i * n_td + j) * n_pd + k], 0.0)

    return f
