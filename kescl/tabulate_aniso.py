"""Dense evaluation of a model over the anisotropic 4D half/difference grid (OpenCL).

The grid is MoonRay's anisotropic BSDF table (spec: formats/merl-aniso.md):
theta_h (square-root mapped, as MERL) x phi_h over [0, 2 pi) x theta_d x phi_d
over [0, pi) when the table is reciprocal (the default) or [0, 2 pi). Every bin
is sampled at its lower edge by default, where MoonRay's own writer samples and
where its interpolating lookups (linear in phi_h, quadrilinear) put the
sample; ``sampling=CENTRE`` samples bin centres instead, best for a constant
(nearest-bin) lookup (formats/merl-aniso.md compares the two).

The work is done one theta_h slab at a time (that is the file's slowest axis),
so memory stays bounded whatever the resolution. Within a slab, what is
skipped and why it is safe:

* cells with wi or wo below the horizon (their mask does not depend on phi_h);
  they hold 0, which a renderer interpolating the table can use as is;
* reciprocity, f(wi, wo) = f(wo, wi), i.e. phi_d -> phi_d + pi: a reciprocal
  table stores phi_d over [0, pi) only; a non-reciprocal one computes half and
  copies the other half;
* the fabric's 2-fold rotation (a weave is unchanged by a 180-degree turn):
  phi_h -> phi_h + pi, so half the phi_h bins are copies;
* mirror symmetry about the weft when the model has it (rho_45 = rho_135,
  ``model.mirror_symmetric``): (phi_h, phi_d) -> (-phi_h, -phi_d), so half of
  what is left are copies with phi_d mirrored (bin m <-> n - 1 - m for
  centres, (n - m) mod n for lower edges).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from kescl import geometry as geo
from kescl.energy import energy_provenance
from kescl.errors import KesclError
from kescl.models.base import Model
from kescl.tables import (LOWER_EDGE, MAX_AXIS, MOONRAY_SHAPE, AnisoTable,  # noqa: F401
                          aniso_bin_centers, aniso_sample_angles, check_shape, mirror_index,
                          phi_d_span)
from kescl.tabulate import (GRID_LOCAL, GRID_PAD, GRID_PLANES, GRID_VW, grid_kernels, grid_planes, padded,
                            rotation_buffer)

# The pair list is padded to a multiple of this so PoCL can pick a wide work-group.
PAIR_PAD = 64

@dataclass(frozen=True)
class SymmetryPlan:
    """Which phi_h bins are computed, and where every bin's values come from.

    Bin k of a slab is ``computed[source[k]]``, with phi_d mirrored where ``flip[k]``:
    its phi_d bin m holds the source's bin ``phi_d_mirror[m]`` (phi_d -> -phi_d).
    ``phi_d_computed`` is how many leading phi_d bins the kernel evaluates (the
    rest follow by reciprocity in a non-reciprocal table).
    """

    computed: np.ndarray
    source: np.ndarray
    flip: np.ndarray
    phi_d_computed: int
    phi_d_mirror: np.ndarray


def symmetry_plan(model: Model, shape, reciprocal: bool = True,
                  sampling: str = LOWER_EDGE) -> SymmetryPlan:
    """The phi_h / phi_d bins a slab needs computed, given the model's symmetries."""
    _, n_ph, _, n_pd = check_shape(shape, reciprocal)
    two_fold = model.two_fold_symmetric and n_ph % 2 == 0
    mirror = bool(model.mirror_symmetric)
    half = n_ph // 2
    phi_h_mirror = mirror_index(n_ph, sampling)
    # The symmetry group acting on phi_h bins (sample points map onto sample points):
    # identity, the 180-degree turn k -> k + n/2, the mirror phi_h -> -phi_h
    # (phi_d -> -phi_d too) and their product.
    ops = [(lambda k: k, False)]
    if two_fold:
        ops.append((lambda k: (k + half) % n_ph, False))
    if mirror:
        ops.append((lambda k: phi_h_mirror[k], True))
    if two_fold and mirror:
        ops.append((lambda k: phi_h_mirror[(k + half) % n_ph], True))
    k = np.arange(n_ph)
    images = np.stack([op(k) for op, _ in ops])               # (n_ops, n_ph)
    flips = np.array([f for _, f in ops])
    # Representative = smallest bin in the orbit; identity wins ties (no flip).
    key = images * 2 + flips[:, None]
    best = np.argmin(key, axis=0)
    rep = images[best, k]
    flip = flips[best]
    computed = np.unique(rep)
    source = np.searchsorted(computed, rep)
    phi_d_computed = n_pd if reciprocal else n_pd // 2
    return SymmetryPlan(computed=computed, source=source, flip=flip, phi_d_computed=phi_d_computed,
                        phi_d_mirror=mirror_index(n_pd, sampling))


def _horizon_pairs(theta_h: float, theta_d: np.ndarray, phi_d: np.ndarray):
    """(j, m) indices of the (theta_d, phi_d) cells above the horizon at one theta_h."""
    mask = geo.above_horizon_mask(np.array([theta_h]), theta_d, phi_d)[0]
    return np.nonzero(mask)


class SlabEvaluator:
    """The OpenCL side: evaluates one theta_h slab's distinct cells per call.

    :meth:`block` returns the computed phi_h bins only, (n_k, n_td, n_pd, 3);
    :meth:`bins` walks the full slab from it in file order without building it,
    which is what keeps the streaming writer's memory small.
    """

    def __init__(self, model: Model, shape, reciprocal: bool, precision: str,
                 sampling: str = LOWER_EDGE):
        import pyopencl as cl

        from kescl.cl.context import get_context, get_queue, program_for

        self.model = model
        self.dtype = np.float64 if precision == "float64" else np.float32
        self.shape = shape
        self.plan = symmetry_plan(model, shape, reciprocal, sampling)
        self.theta_h, phi_h, theta_d, phi_d = aniso_sample_angles(shape, reciprocal, sampling)
        self.theta_d, self.phi_d_computed = theta_d, phi_d[: self.plan.phi_d_computed]
        self.ctx, self.q = get_context(), get_queue()
        prog = program_for(model, precision == "float64", specialise=True)
        self.grid = grid_kernels(prog)  # the per-cell interface, else kescl_brdf per cell
        self.kernel = cl.Kernel(prog, "tabulate_aniso_grid" if self.grid else "tabulate_aniso")
        mf = cl.mem_flags
        self._to_dev = lambda a, t=self.dtype: cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,
                                                         hostbuf=np.ascontiguousarray(a, dtype=t))
        ph = phi_h[self.plan.computed]
        if self.grid:
            self.axes = rotation_buffer(model, ph, self.dtype)
            # one geometry and destination buffer for every slab (the largest pair list)
            n_max = len(theta_d) * len(self.phi_d_computed) + GRID_PAD
            self.geom_dev = cl.Buffer(self.ctx, mf.READ_ONLY, GRID_PLANES * n_max * np.dtype(self.dtype).itemsize)
            self.dest_dev = cl.Buffer(self.ctx, mf.READ_ONLY, 2 * n_max * 4)
        else:
            self.axes = [self._to_dev(f(a)) for a in (ph, theta_d, self.phi_d_computed)
                         for f in (np.sin, np.cos)]
        self.pbuf = self._to_dev(model.pack())
        n_k = len(self.plan.computed)
        # The grid kernel also writes the mirror images (phi_d reversed) of the computed
        # bins after them, when some bin needs one: bins() then copies nothing.
        self.mirrored = self.grid and bool(self.plan.flip.any())
        n_planes = 2 * n_k if self.mirrored else n_k
        self.block_host = np.empty((n_planes, shape[2], shape[3], 3), dtype=self.dtype)
        self.block_dev = cl.Buffer(self.ctx, mf.READ_WRITE, self.block_host.nbytes)

    def pairs(self, i: int):
        """(j, m) of the (theta_d, phi_d) cells slab i computes (above the horizon)."""
        return _horizon_pairs(self.theta_h[i], self.theta_d, self.phi_d_computed)

    def distinct_cells(self, i: int) -> int:
        return len(self.pairs(i)[0]) * len(self.plan.computed)

    def block(self, i: int) -> np.ndarray:
        """The computed phi_h bins of slab i, (n_k, n_td, n_pd, 3), followed by their mirror
        images when the grid kernel makes them (``mirrored``); reused by the next call."""
        import pyopencl as cl

        _, _, n_td, n_pd = self.shape
        n_k = len(self.plan.computed)
        cl.enqueue_fill_buffer(self.q, self.block_dev, self.dtype(0), 0, self.block_host.nbytes)
        j, m = self.pairs(i)
        if len(j) and self.grid:
            self._grid_block(i, j, m)
        elif len(j):
            n_pad = -(-len(j) // PAIR_PAD) * PAIR_PAD
            pad = lambda a: np.concatenate([a, np.repeat(a[-1:], n_pad - len(a))])
            th = self.theta_h[i]
            # cos(theta_i), cos(theta_o) of each pair in float64 (see drivers.cl)
            a = np.cos(th) * np.cos(self.theta_d[j])
            b = np.sin(th) * np.sin(self.theta_d[j]) * np.cos(self.phi_d_computed[m])
            self.kernel(self.q, (n_pad, n_k), None,
                        self._to_dev(pad((j | (m << 16)).astype(np.uint32)), np.uint32),
                        self._to_dev(pad(a - b)), self._to_dev(pad(a + b)),
                        self.dtype(np.sin(th)), self.dtype(np.cos(th)), *self.axes,
                        np.uint32(n_td), np.uint32(n_pd), self.pbuf, self.block_dev)
        cl.enqueue_copy(self.q, self.block_host, self.block_dev)  # blocking
        block = self.block_host
        if self.plan.phi_d_computed < n_pd:  # reciprocity: phi_d + pi holds the same values
            h = self.plan.phi_d_computed
            block[:n_k, :, h:] = block[:n_k, :, :h]
            if self.mirrored:
                # the mirror images were written at phi_d_mirror[m] of the computed m < h; every
                # other bin holds the value half a turn on
                rest = np.setdiff1d(np.arange(n_pd), self.plan.phi_d_mirror[:h])
                block[n_k:, :, rest] = block[n_k:, :, (rest + h) % n_pd]
        check_block(block, i, self.model)
        return block

    def _grid_block(self, i: int, j: np.ndarray, m: np.ndarray) -> None:
        """Slab i on the grid kernel: each pair's invariants once, then every computed phi_h bin."""
        import pyopencl as cl

        _, _, n_td, n_pd = self.shape
        geom = padded(grid_planes(np.full(len(j), self.theta_h[i]), self.theta_d[j],
                                  self.phi_d_computed[m]), GRID_PAD).astype(self.dtype)
        # destinations, then those of the mirror images (phi_d bin phi_d_mirror[m]: the
        # reflection phi_d -> -phi_d for the table's sampling, lower edges or centres)
        dest = np.concatenate([padded((j * n_pd + m).astype(np.uint32), GRID_PAD),
                               padded((j * n_pd + self.plan.phi_d_mirror[m]).astype(np.uint32), GRID_PAD)])
        cl.enqueue_copy(self.q, self.geom_dev, geom)
        cl.enqueue_copy(self.q, self.dest_dev, dest)
        self.kernel(self.q, (geom.shape[1] // GRID_VW,), (GRID_LOCAL,), self.geom_dev, np.uint32(geom.shape[1]),
                    self.dest_dev, *self.axes, np.uint32(len(self.plan.computed)), np.uint32(n_td * n_pd),
                    np.uint32(self.mirrored), self.pbuf, self.block_dev)

    def bins(self, block: np.ndarray) -> Iterator[np.ndarray]:
        """The slab's phi_h bins in order, each (n_td, n_pd, 3), from its computed block."""
        n_k = len(self.plan.computed)
        mirror = self.plan.phi_d_mirror
        for src, flip in zip(self.plan.source, self.plan.flip):
            # mirror: phi_d bin m holds what bin phi_d_mirror[m] of the source holds
            if flip:
                yield block[n_k + src] if self.mirrored else block[src][:, mirror]
            else:
                yield block[src]


def check_block(block: np.ndarray, i: int, model: Model) -> None:
    """Refuse non-finite or negative values: nothing such is ever written.

    min/max propagate NaN, so two reductions check everything without temporaries.
    """
    lo, hi = block.min(initial=0.0), block.max(initial=0.0)
    if not (lo >= 0.0 and hi < np.inf):
        bad = ~np.isfinite(block) | (block < 0)
        raise KesclError(f"model '{model.name}' produced {int(bad.any(-1).sum())} non-finite or "
                         f"negative values in theta_h slab {i}; nothing was written (please report "
                         "this model file).")


def iter_blocks(model: Model, shape=MOONRAY_SHAPE, reciprocal: bool = True,
                precision: str = "float32", show_progress: bool = True, sampling: str = LOWER_EDGE):
    """Yield (evaluator, i, block) for every theta_h index i (see :class:`SlabEvaluator`)."""
    from kescl.progress import progress

    shape = check_shape(shape, reciprocal)
    ev = SlabEvaluator(model, shape, reciprocal, precision, sampling)
    total = sum(ev.distinct_cells(i) for i in range(shape[0]))
    with progress(total=total, desc=f"aniso {model.name}", unit="cell", unit_scale=True,
                  enabled=show_progress) as bar:
        for i in range(shape[0]):
            block = ev.block(i)
            bar.update(ev.distinct_cells(i))
            yield ev, i, block


def iter_slabs(model: Model, shape=MOONRAY_SHAPE, reciprocal: bool = True,
               precision: str = "float32", show_progress: bool = True, sampling: str = LOWER_EDGE):
    """Per theta_h bin in file order, an iterator over its phi_h bins (n_td, n_pd, 3): the
    stream a slab writer (kescl.io.registry's ``write_slabs``) consumes."""
    for ev, _, block in iter_blocks(model, shape, reciprocal, precision, show_progress, sampling):
        yield ev.bins(block)


def symmetry_savings(model: Model, shape=MOONRAY_SHAPE, reciprocal: bool = True,
                     sampling: str = LOWER_EDGE) -> dict:
    """How many cells the writer evaluates, against the full table (for reports)."""
    shape = check_shape(shape, reciprocal)
    plan = symmetry_plan(model, shape, reciprocal, sampling)
    th, _, td, pd = aniso_sample_angles(shape, reciprocal, sampling)
    above = int(geo.above_horizon_mask(th, td, pd[: plan.phi_d_computed]).sum())
    total = int(np.prod(shape))
    computed = above * len(plan.computed)
    return {"cells": total, "computed": computed, "fraction": computed / total,
            "phi_h_bins_computed": int(len(plan.computed)), "phi_d_bins_computed": plan.phi_d_computed}


def tabulate_aniso(model: Model, shape=MOONRAY_SHAPE, reciprocal: bool = True,
                   precision: str = "float32", show_progress: bool = False,
                   sampling: str = LOWER_EDGE) -> AnisoTable:
    """The whole table in memory (small shapes; the file writer streams instead)."""
    shape = check_shape(shape, reciprocal)
    dtype = np.float64 if precision == "float64" else np.float32
    rgb = np.empty(shape + (3,), dtype=dtype)
    for ev, i, block in iter_blocks(model, shape, reciprocal, precision, show_progress, sampling):
        for k, values in enumerate(ev.bins(block)):
            rgb[i, k] = values
    meta = {"model": model.name, "precision": precision,
            "mirror_symmetric": bool(model.mirror_symmetric), **energy_provenance(model)}
    return AnisoTable(rgb=rgb, reciprocal=reciprocal, meta=meta, sampling=sampling)


def cell_directions(i, k, j, m, shape=MOONRAY_SHAPE, reciprocal: bool = True,
                    sampling: str = LOWER_EDGE):
    """(wi, wo) (N, 3) at the sample points of bins (theta_h i, phi_h k, theta_d j, phi_d m)."""
    th, ph, td, pd = aniso_sample_angles(shape, reciprocal, sampling)
    return geo.half_diff_to_dirs(th[np.asarray(i)], ph[np.asarray(k)], td[np.asarray(j)], pd[np.asarray(m)])


def tabulate_aniso_reference(model: Model, i, k, j, m, shape=MOONRAY_SHAPE,
                             reciprocal: bool = True, sampling: str = LOWER_EDGE) -> np.ndarray:
    """float64 NumPy reference of table cells (i, k, j, m): (N, 3) in 1/sr, 0 below the horizon."""
    wi, wo = cell_directions(i, k, j, m, shape, reciprocal, sampling)
    f = model.reference(wi.reshape(-1, 3), wo.reshape(-1, 3))
    up = (wi[..., 2] > 0) & (wo[..., 2] > 0)
    return np.where(up.reshape(-1, 1), f, 0.0)
