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
    phi_d axis spans [0, pi) (True) or [0, 2 pi) (False).
    """

    rgb: np.ndarray
    reciprocal: bool = True
    meta: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return tuple(int(n) for n in self.rgb.shape[:4])

    @property
    def valid(self) -> np.ndarray:
        th, _, td, pd = aniso_bin_centers(self.shape, self.reciprocal)
        return geo.above_horizon_mask(th, td, pd)


def phi_d_span(reciprocal: bool) -> float:
    return np.pi if reciprocal else 2.0 * np.pi


def aniso_bin_centers(shape=MOONRAY_SHAPE, reciprocal: bool = True):
    """Per-axis sample angles (radians) of the bins: theta_h, phi_h, theta_d, phi_d."""
    n_th, n_ph, n_td, n_pd = shape
    theta_h, theta_d, _ = geo.merl_bin_centers((n_th, n_td, 1))
    phi_h = (np.arange(n_ph) + 0.5) * (2.0 * np.pi / n_ph)
    phi_d = (np.arange(n_pd) + 0.5) * (phi_d_span(reciprocal) / n_pd)
    return theta_h, phi_h, theta_d, phi_d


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


def isotropize(table: AnisoTable) -> IsoTable:
    """The rotation average of an anisotropic table (midpoint rule over its phi_h bins).

    A non-reciprocal table's phi_d and phi_d + pi halves are averaged too, so the
    result spans phi_d over [0, pi) as the MERL format does.
    """
    n_th, _, n_td, n_pd = table.shape
    n_iso = n_pd if table.reciprocal else n_pd // 2
    rgb = np.empty((n_th, n_td, n_iso, 3))
    for i, slab in enumerate(table.rgb):  # one theta_h slab at a time (tables are mapped)
        mean = np.asarray(slab, dtype=np.float64).mean(axis=0)
        rgb[i] = mean if table.reciprocal else 0.5 * (mean[:, :n_iso] + mean[:, n_iso:])
    th, td, pd = geo.merl_bin_centers((n_th, n_td, n_iso))
    valid = geo.above_horizon_mask(th, td, pd)
    rgb[~valid] = 0.0
    meta = {**table.meta, "isotropized_from": table.meta.get("path", "anisotropic table")}
    return IsoTable(rgb=rgb, valid=valid, meta=meta)


def anisotropize(table: IsoTable, n_phi_h: int = DEFAULT_PHI_H_BINS) -> AnisoTable:
    """An isotropic table as a (reciprocal) anisotropic one: the same at every phi_h.

    The result is a read-only broadcast view, so it costs no memory until written.
    """
    if n_phi_h < 1:
        raise KesclError(f"--phi-h-bins must be at least 1, got {n_phi_h}.")
    n_th, n_td, n_pd = table.shape
    rgb = np.where(table.valid[..., None], table.rgb, 0.0).astype(np.float32)
    view = np.broadcast_to(rgb[:, None], (n_th, n_phi_h, n_td, n_pd, 3))
    return AnisoTable(rgb=view, reciprocal=True, meta=dict(table.meta))
