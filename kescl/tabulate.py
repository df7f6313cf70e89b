"""Dense evaluation of a model over the isotropic MERL grid (OpenCL), and its NumPy twin.

An anisotropic fabric is made isotropic by averaging over its rotation phi_h.
What is skipped, and why it is safe:

* cells with wi or wo below the horizon (their mask does not depend on phi_h);
* half the rotations: a woven fabric is unchanged by a 180-degree turn, so
  phi_h in [0, pi) covers the circle (midpoint rule, period pi);
* half the phi_d axis when the model's isotropic average is even in phi_d
  (Model.iso_mirror_symmetric: a fabric mirror-symmetric about the weft, or
  one whose anisotropy enters only through the half vector, like KES):
  then iso(phi_d) = iso(pi - phi_d), filled by copy.
"""

from __future__ import annotations

import contextlib
import functools
import json
import numpy as np

from kescl import geometry as geo
from kescl.energy import energy_provenance
from kescl.errors import KesclError
from kescl.models.base import Model
from kescl.tables import IsoTable  # noqa: F401  (re-exported: the table type's home is kescl.tables)

# Rotations averaged over [0, pi). The study in BENCHMARKS.md
# (examples/azimuth_convergence.py) shows the example models converged to the
# float32 floor (~1e-5 relative to a 1024-rotation table) from 32 on; 64 keeps
# that margin for lobes twice as narrow as the satin preset's.
DEFAULT_AZIMUTHS = 64
CELLS_PER_LAUNCH = 1 << 18


# Rotations from the lobe (rotations_for): the midpoint rule over the rotation
# converges like exp(-c N w) for a lobe of relative width w in phi_h, so N is
# proportional to 1 / w. The study in BENCHMARKS.md (kescl.bench.rotations)
# found every case within float32 rounding (~1e-6) of the converged average
# from N w = 8.5-10.2 on; ROTATIONS_PER_WIDTH keeps a margin over that.
ROTATIONS_PER_WIDTH = 12.0
AZIMUTH_STEP = 32  # counts are multiples of this
MIN_AZIMUTHS = 32
MAX_AZIMUTHS = 65536  # the KES pole floor needs 16k-32k (BENCHMARKS.md)


# Where the integrand has kinks in the rotation (Model.rotation_kinks: a table read
# bilinearly, the KES pole floor) the midpoint rule converges only as O(h^2), with a
# constant no lobe width gives, so the count is measured: from the lobe's count, doubled
# until the float64 table on PROBE_SHAPE at N and 2N differ by little enough that
# Richardson's estimate of the 2N table's error (kink_error_estimate) is at most
# KINK_TOLERANCE. Measured (BENCHMARKS.md): the full grid's error is within 1.9x of the
# probe's, and float32 rounding adds 1.5e-6 (256 rotations) to 3e-6 (32768), so 2.5e-6
# keeps every table within the 1e-5 bound (2.5e-6 x 1.9 + 3e-6 < 1e-5).
KINK_TOLERANCE = 2.5e-6
PROBE_SHAPE = (45, 45, 90)
FLOOR_FRACTION = 1e-6  # cells below this fraction of a table's largest value are not compared


def max_rel_err(got: np.ndarray, ref: np.ndarray, floor_fraction: float = FLOOR_FRACTION) -> float:
    """Largest relative difference of two tables' values over the cells where ref is above
    floor_fraction of its largest (the measure of the float32 bound)."""
    big = ref > floor_fraction * ref.max()
    return float((np.abs(got - ref)[big] / ref[big]).max()) if big.any() else 0.0


def kink_error_estimate(coarse_diff: float, fine_diff: float) -> float:
    """Richardson's estimate of the error of the finest of three rotation counts N, 2N, 4N
    (coarse_diff = |T_N - T_2N|, fine_diff = |T_2N - T_4N|): fine_diff / (r - 1) with r the
    observed ratio of the two, taken as 4 (O(h^2), a kink's rate) at best and 2 (O(h)) at
    worst, so a smooth integrand's faster convergence is never assumed."""
    ratio = coarse_diff / fine_diff if fine_diff > 0 else 4.0
    return fine_diff / (min(max(ratio, 2.0), 4.0) - 1.0)


def _lobe_count(model: Model) -> int:
    width = model.lobe_azimuth_width()
    if width is None:
        return DEFAULT_AZIMUTHS
    n = int(np.ceil(ROTATIONS_PER_WIDTH / max(width, 1e-12) / AZIMUTH_STEP)) * AZIMUTH_STEP
    return int(min(max(n, MIN_AZIMUTHS), MAX_AZIMUTHS))


def _model_key(model: Model) -> tuple:
    return model.name, json.dumps(model.to_dict(), sort_keys=True)


_KINKED_COUNTS: dict[tuple, tuple[int, float]] = {}  # by _model_key: info, tabulate and the writers ask alike


def _kinked_count(model: Model) -> tuple[int, float]:
    """(count, Richardson's estimate of its probe table's error) by doubling (see KINK_TOLERANCE)."""
    key = _model_key(model)
    if key not in _KINKED_COUNTS:
        if len(_KINKED_COUNTS) >= 64:
            _KINKED_COUNTS.pop(next(iter(_KINKED_COUNTS)))
        _KINKED_COUNTS[key] = _measure_kinked_count(model)
    return _KINKED_COUNTS[key]


def _measure_kinked_count(model: Model) -> tuple[int, float]:
    i, j, k = _computed(PROBE_SHAPE, model.iso_mirror_symmetric)[:3]
    probe = lambda n: tabulate_iso(model, n, "float64", shape=PROBE_SHAPE,  # noqa: E731
                                   show_progress=False).rgb[i, j, k]
    n = _lobe_count(model)
    tables, diffs = [probe(n)], []
    while True:
        if 2 * n > MAX_AZIMUTHS:
            return n, (kink_error_estimate(*diffs[-2:]) if len(diffs) > 1 else np.inf)
        tables.append(probe(2 * n))
        diffs.append(max_rel_err(tables[-2], tables[-1]))
        n *= 2
        estimate = kink_error_estimate(diffs[-2], diffs[-1]) if len(diffs) > 1 else diffs[-1]
        if estimate <= KINK_TOLERANCE:
            return n, estimate
        tables = tables[-1:]


def rotations_for(model: Model) -> int:
    """The rotation count of the model's isotropic table: ROTATIONS_PER_WIDTH over its
    lobe's width in phi_h (Model.lobe_azimuth_width), rounded up to a multiple of
    AZIMUTH_STEP within [MIN_AZIMUTHS, MAX_AZIMUTHS]; DEFAULT_AZIMUTHS for a model
    that does not state its width. Where the integrand has kinks in the rotation
    (Model.rotation_kinks) that count doubled until measured converged (KINK_TOLERANCE)."""
    if model.rotation_kinks() is None:
        return _lobe_count(model)
    return _kinked_count(model)[0]


def rotation_rule(model: Model) -> str:
    """How rotations_for chose (for the table's provenance)."""
    width = model.lobe_azimuth_width()
    lobe = "default" if width is None else f"lobe width {width:.3g}"
    kinks = model.rotation_kinks()
    if kinks is None:
        return lobe
    n, estimate = _kinked_count(model)
    verdict = "converged" if estimate <= KINK_TOLERANCE else "NOT converged at the cap"
    return (f"{lobe}; kinks in the rotation ({kinks}): doubled to {n}, {verdict}, "
            f"estimated error {estimate:.1e} on a {'x'.join(map(str, PROBE_SHAPE))} probe")


def azimuth_angles(n_azimuth: int) -> np.ndarray:
    """Midpoints of n equal steps over [0, pi): the fabric rotations averaged."""
    if n_azimuth < 1:
        raise KesclError(f"--azimuths must be at least 1, got {n_azimuth}.")
    return (np.arange(n_azimuth) + 0.5) * (np.pi / n_azimuth)


def grid_rotations(model: Model, n_azimuth: int) -> np.ndarray:
    """The rotations the grid kernel evaluates for an n-rotation average: all of
    azimuth_angles(n), or the first half when psi and pi - psi give every cell the same
    value (Model.half_vector_anisotropy with mirror symmetry; n even, so the midpoints
    pair up), whose mean is then the same average."""
    az = azimuth_angles(n_azimuth)
    if model.half_vector_anisotropy and model.mirror_symmetric and n_azimuth % 2 == 0:
        return az[: n_azimuth // 2]
    return az


def _cell_cosines(axes, i, j, k):
    """cos(theta_i), cos(theta_o) of cells in float64 (see tabulate_iso in drivers.cl)."""
    th, td, pd = axes
    a = np.cos(th)[i] * np.cos(td)[j]
    b = np.sin(th)[i] * np.sin(td)[j] * np.cos(pd)[k]
    return a - b, a + b


@functools.lru_cache(maxsize=8)
def _grid(shape: tuple[int, int, int], fold_phi_d: bool):
    """The kernel launches' cells, cached (the grid geometry is the same for every model,
    so batch bakes pay for it once): (valid mask, [(axes, i, j, k, packed, cos_i, cos_o)]).

    A cell counts when any part of it is above the horizon (geometry.merl_above_horizon);
    the first group is the cells whose centre is, at the centres; then one group per
    sample level (geometry.merl_edge_levels) of the cells only partly above, each with its
    own per-axis angles, so every cell goes through the same kernel."""
    valid = geo.merl_above_horizon(shape)
    todo = valid.copy()
    if fold_phi_d:
        todo[:, :, (shape[2] + 1) // 2:] = False  # an odd axis computes its middle bin
    i, j, k = np.nonzero(todo)
    level = geo.merl_edge_levels(i, j, k, shape)
    groups = []
    for m in np.unique(level):
        sel = level == m
        axes = geo.merl_level_angles(int(m), shape)
        gi, gj, gk = i[sel], j[sel], k[sel]
        cos_i, cos_o = _cell_cosines(axes, gi, gj, gk)
        group = (axes, gi, gj, gk, (gi | (gj << 8) | (gk << 16)).astype(np.uint32), cos_i, cos_o)
        for arr in (*axes, *group[1:]):
            arr.flags.writeable = False
        groups.append(group)
    valid.flags.writeable = False
    return valid, tuple(groups)


@functools.lru_cache(maxsize=8)
def _computed(shape: tuple[int, int, int], fold_phi_d: bool):
    """Every computed cell, the groups of :func:`_grid` end to end: (i, j, k) and their
    sample angles (theta_h, theta_d, phi_d) per cell, for the kernels that read per-cell
    geometry (the grid path) rather than per-axis tables."""
    _, groups = _grid(shape, fold_phi_d)
    ijk = [np.concatenate([g[n] for g in groups]) for n in (1, 2, 3)]
    angles = [np.concatenate([g[0][a][g[1 + a]] for g in groups]) for a in range(3)]
    for arr in (*ijk, *angles):
        arr.flags.writeable = False
    return (*ijk, *angles)


def computed_cells(model: Model, shape=geo.MERL_SHAPE):
    """(i, j, k) index arrays of the cells the kernel computes, and the full valid mask."""
    shape = tuple(shape)
    return (*_computed(shape, model.iso_mirror_symmetric)[:3], _grid(shape, model.iso_mirror_symmetric)[0])


def _fill_mirror(rgb: np.ndarray, model: Model) -> None:
    if model.iso_mirror_symmetric:
        n = rgb.shape[2]
        rgb[:, :, n - n // 2:] = rgb[:, :, : n // 2][:, :, ::-1]


def check_table_values(values: np.ndarray, model: Model) -> None:
    """Refuse to hand on a table with NaN, Inf or negative computed values (a model bug)."""
    # min/max propagate NaN: two reductions check everything without temporaries
    if values.min(initial=0.0) >= 0.0 and values.max(initial=0.0) < np.inf:
        return
    bad = ~np.isfinite(values) | (values < 0)
    if bad.any():
        raise KesclError(f"model '{model.name}' produced {int(bad.any(-1).sum())} non-finite or "
                         "negative table cells; nothing was written (please report this model file).")


GRID_PLANES = 13  # planes of grid_planes (grid_in_t in kernels/grid.h)


def grid_planes(theta_h, theta_d, phi_d) -> np.ndarray:
    """The rotation-invariant geometry of cells (float64), as the grid kernels read it.

    (GRID_PLANES, N) planes st, ct, sd, cd, ix, iy, ci, ox, oy, co, th, pi, po: the cell
    in its own frame, h = (st, 0, ct), wi = (ix, iy, ci), wo = (ox, oy, co), th = theta_h,
    pi, po the azimuths of wi and wo modulo pi (kernels/grid.h). Computed in float64 so
    that z components near grazing keep their digits and no kernel needs an arc tangent.
    """
    st, ct, sd, cd = np.sin(theta_h), np.cos(theta_h), np.sin(theta_d), np.cos(theta_d)
    sp, cp = np.sin(phi_d), np.cos(phi_d)
    dx, dy = sd * cp, sd * sp
    a, b = ct * cd, st * dx
    ix, ox = ct * dx + st * cd, -ct * dx + st * cd
    th = np.broadcast_to(theta_h, np.shape(st))
    return np.stack([st, ct, sd, cd, ix, dy, a - b, ox, -dy, a + b, th,
                     np.mod(np.arctan2(dy, ix), np.pi), np.mod(np.arctan2(-dy, ox), np.pi)])


def padded(a: np.ndarray, multiple: int) -> np.ndarray:
    """a (last axis) padded to a multiple of ``multiple`` by repeating its last entry."""
    n = a.shape[-1]
    n_pad = max(-(-n // multiple) * multiple, multiple)
    return np.concatenate([a, np.repeat(a[..., -1:], n_pad - n, axis=-1)], axis=-1)


def grid_kernels(prog) -> bool:
    """True when the model's program has the per-cell table kernels (kernels/grid.h)."""
    return "tabulate_iso_grid" in prog.kernel_names.split(";")


GRID_VW = 16  # cells per work-item in the grid kernels (kernels/grid.h)
# Work-items per work-group, fixed: PoCL compiles one work-group function per
# local size, and letting it choose from each launch's size recompiles per slab.
GRID_LOCAL = 8
GRID_PAD = GRID_VW * GRID_LOCAL  # cell lists are padded to a multiple of this


class _IsoGridPlan:
    """Device buffers of one grid shape, made once per process and reused by every model:
    the cells' geometry planes, their destinations in the table (and mirrors), and a
    device table, zeroed once, for timing the kernel alone (IsoGridJob.table writes each
    caller's table in place instead)."""

    def __init__(self, shape: tuple[int, int, int], fold: bool, dtype):
        import pyopencl as cl

        from kescl.cl.context import get_context

        ctx, mf = get_context(), cl.mem_flags
        valid = _grid(shape, fold)[0]
        i, j, k, th, td, pd = _computed(shape, fold)   # per-cell sample angles (centres, or partly-above points)
        n_td, n_pd = shape[1], shape[2]
        dest = ((i * n_td + j) * n_pd + k).astype(np.uint32)
        dest2 = ((i * n_td + j) * n_pd + (n_pd - 1 - k)).astype(np.uint32) if fold else dest
        geom = padded(grid_planes(th, td, pd), GRID_PAD)
        self.n_cells, self.n_pad = len(i), geom.shape[1]
        up = lambda a, t: cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,  # noqa: E731
                                    hostbuf=np.ascontiguousarray(a, dtype=t))
        self.geom = up(geom, dtype)
        self.dest, self.dest2 = up(padded(dest, GRID_PAD), np.uint32), up(padded(dest2, GRID_PAD), np.uint32)
        self.size = int(np.prod(shape)) * 3
        self.out = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.zeros(self.size, dtype))
        self.bad = cl.Buffer(ctx, mf.READ_WRITE, 4)  # set by the kernel on a NaN, Inf or negative
        self.valid = valid


@functools.lru_cache(maxsize=4)
def _iso_grid_plan(shape, fold: bool, dtype) -> _IsoGridPlan:
    return _IsoGridPlan(shape, fold, np.dtype(dtype).type)


def rotation_buffer(model: Model, az: np.ndarray, dtype):
    """The model's per-rotation values at rotations az on the device (grid_terms' u), and
    their stride: computed once per table in float64, so no kernel redoes them per cell."""
    import pyopencl as cl

    from kescl.cl.context import get_context

    values = np.ascontiguousarray(model.grid_rotation_values(np.asarray(az, dtype=np.float64)), dtype=dtype)
    buf = cl.Buffer(get_context(), cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=values)
    return buf, np.uint32(values.shape[1])


@functools.lru_cache(maxsize=32)
def _kernel(prog, name: str):
    import pyopencl as cl

    return cl.Kernel(prog, name)


class IsoGridJob:
    """One model's isotropic table on the grid kernel, its launches and its read-back
    apart (so benchmarks can time the kernel alone). Set-up is a parameter upload:
    the grid, the rotations and the program are cached per process."""

    def __init__(self, model: Model, prog, n_azimuth: int, dtype, shape):
        import pyopencl as cl

        from kescl.cl.context import get_context, get_queue

        self.q, self.dtype, self.shape, self.n_azimuth = get_queue(), dtype, tuple(shape), n_azimuth
        self.plan = _iso_grid_plan(self.shape, model.iso_mirror_symmetric, np.dtype(dtype).str)
        az = grid_rotations(model, n_azimuth)
        self.n_computed = len(az)
        self.rotations = rotation_buffer(model, az, dtype)
        self.pbuf = cl.Buffer(get_context(), cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                              hostbuf=np.ascontiguousarray(model.pack(), dtype=dtype))
        self.kernel = _kernel(prog, "tabulate_iso_grid")
        # Partial sums over blocks of ~sqrt(n) rotations: float32 rounding then grows as 2 sqrt(n).
        self.block = max(1, int(np.ceil(np.sqrt(self.n_computed))))

    def run_kernel(self, bar=None, out=None) -> None:
        """Every cell, all rotations, into the table buffer ``out`` (by default the plan's
        device table, which only timing the kernel alone uses): one launch, or a few to
        move a progress bar."""
        import pyopencl as cl

        plan = self.plan
        out = plan.out if out is None else out
        cl.enqueue_fill_buffer(self.q, plan.bad, np.uint32(0), 0, 4)
        step = plan.n_pad if bar is None else CELLS_PER_LAUNCH // 4 // GRID_PAD * GRID_PAD
        for start in range(0, plan.n_pad, step):
            count = min(step, plan.n_pad - start)
            self.kernel(self.q, (count // GRID_VW,), (GRID_LOCAL,), plan.geom, np.uint32(plan.n_pad), plan.dest,
                        plan.dest2, *self.rotations, np.uint32(self.n_computed), np.uint32(self.block),
                        self.pbuf, out, plan.bad, global_offset=(start // GRID_VW,))
            if bar is not None:
                self.q.finish()
                bar.update(min(count, max(plan.n_cells - start, 0)) * self.n_azimuth)
        self.q.finish()

    def table(self, bar=None) -> tuple[np.ndarray, bool]:
        """The table (n_th, n_td, n_pd, 3) in a new host array, and whether the kernel saw a
        non-finite or negative value. The kernel writes the array itself (a USE_HOST_PTR
        buffer: PoCL's CPU device computes in host memory), so nothing is copied; it starts
        as fresh zero pages (below-horizon cells are never written), whose first touch
        happens in the kernel's threads rather than in a single-threaded read-back."""
        import pyopencl as cl

        from kescl.cl.context import get_context

        ctx, itemsize = get_context(), np.dtype(self.dtype).itemsize
        align = max(ctx.devices[0].mem_base_addr_align // 8, itemsize)  # bits -> bytes
        raw = np.zeros(self.plan.size + align // itemsize, dtype=self.dtype)
        start = (-raw.ctypes.data % align) // itemsize
        rgb = raw[start:start + self.plan.size]
        buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY | cl.mem_flags.USE_HOST_PTR, hostbuf=rgb)
        self.run_kernel(bar, buf)
        bad = np.zeros(1, np.uint32)
        cl.enqueue_copy(self.q, bad, self.plan.bad)
        # a map makes the host memory current wherever the device keeps its own copy
        mapped, _ = cl.enqueue_map_buffer(self.q, buf, cl.map_flags.READ, 0, rgb.shape, rgb.dtype)
        mapped.base.release(self.q)
        self.q.finish()
        buf.release()
        return rgb.reshape(self.shape + (3,)), bool(bad[0])


def _tabulate_iso_grid(model: Model, prog, n_azimuth: int, dtype, shape, bar) -> np.ndarray:
    """The grid path: the table assembled and checked on the device, written in place."""
    rgb, bad = IsoGridJob(model, prog, n_azimuth, dtype, shape).table(bar)
    if bad:
        check_table_values(rgb, model)
    return rgb


class _IsoScalarPlan:
    """Device buffers of the one-launch-per-rotation path, made once per shape and reused:
    per sample level of :func:`_grid` its per-axis sines and cosines, and per chunk of its
    cells their packed indices, their cos(theta_i), cos(theta_o) (float64 on the host: see
    tabulate_iso in drivers.cl) and the accumulator. ``chunks`` holds (axes, offset, n,
    cells, cos_i, cos_o, acc), offset counting cells in :func:`_computed` order."""

    def __init__(self, shape, fold: bool, dtype):
        import pyopencl as cl

        from kescl.cl.context import get_context

        ctx, mf = get_context(), cl.mem_flags
        up = lambda a, t=dtype: cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,  # noqa: E731
                                          hostbuf=np.ascontiguousarray(a, dtype=t))
        self.chunks = []
        offset = 0
        for axes_angles, _, _, _, cells, cos_i, cos_o in _grid(shape, fold)[1]:
            axes = [up(f(a)) for a in axes_angles for f in (np.sin, np.cos)]
            for start in range(0, len(cells), CELLS_PER_LAUNCH):
                part = slice(start, start + CELLS_PER_LAUNCH)
                n = len(cells[part])
                acc = cl.Buffer(ctx, mf.READ_WRITE, n * 3 * np.dtype(dtype).itemsize)
                self.chunks.append((axes, offset + start, n, up(cells[part], np.uint32), up(cos_i[part]),
                                    up(cos_o[part]), acc))
            offset += len(cells)


@functools.lru_cache(maxsize=4)
def _iso_scalar_plan(shape, fold: bool, dtype) -> _IsoScalarPlan:
    return _IsoScalarPlan(shape, fold, np.dtype(dtype).type)


def _tabulate_iso_scalar(model: Model, prog, n_azimuth: int, dtype, shape, bar) -> np.ndarray:
    """The fallback for models without the grid interface: one launch per rotation over kescl_brdf."""
    import pyopencl as cl

    from kescl.cl.context import get_context, get_queue

    az = azimuth_angles(n_azimuth)
    i, j, k = _computed(tuple(shape), model.iso_mirror_symmetric)[:3]
    plan = _iso_scalar_plan(tuple(shape), model.iso_mirror_symmetric, np.dtype(dtype).str)
    q = get_queue()
    pbuf = cl.Buffer(get_context(), cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(model.pack(), dtype=dtype))
    weight = dtype(1.0 / n_azimuth)
    kern = _kernel(prog, "tabulate_iso")
    out = np.empty((len(i), 3), dtype=dtype)
    for axes, start, n, cbuf, cib, cob, acc in plan.chunks:
        cl.enqueue_fill_buffer(q, acc, dtype(0), 0, n * 3 * np.dtype(dtype).itemsize)
        for a in az:
            kern(q, (n,), None, cbuf, cib, cob, *axes, dtype(np.sin(a)), dtype(np.cos(a)),
                 weight, pbuf, acc)
            if bar is not None:
                q.finish()
                bar.update(n)
        cl.enqueue_copy(q, out[start:start + n], acc)
    # Below-horizon cells are never written and the horizon mask is even in phi_d,
    # so zeros, the scatter and the mirror fill leave them 0.
    rgb = np.zeros(tuple(shape) + (3,), dtype=dtype)
    rgb[i, j, k] = out
    _fill_mirror(rgb, model)
    return rgb


def tabulate_iso(model: Model, n_azimuth: int | None = None, precision: str = "float32",
                 shape=geo.MERL_SHAPE, show_progress: bool = True) -> IsoTable:
    """The model's isotropic MERL table (rgb in the kernel's precision), computed by OpenCL.

    ``n_azimuth`` None picks the rotation count from the model's lobe
    (:func:`rotations_for`); the count used is in ``meta["n_azimuth"]``.
    """
    from kescl.cl.context import program_for
    from kescl.progress import progress

    dtype = np.float64 if precision == "float64" else np.float32
    rule = "given" if n_azimuth is not None else rotation_rule(model)
    n_azimuth = rotations_for(model) if n_azimuth is None else n_azimuth
    azimuth_angles(n_azimuth)  # validates the count
    shape = tuple(int(n) for n in shape)
    prog = program_for(model, precision == "float64", specialise=True)
    n_cells = len(_computed(shape, model.iso_mirror_symmetric)[0])
    # no bar object at all when off (even a disabled tqdm costs milliseconds per table)
    bar_context = (progress(total=n_cells * n_azimuth, desc=f"tabulate {model.name}", unit="eval",
                            unit_scale=True) if show_progress else contextlib.nullcontext())
    with bar_context as bar:
        if grid_kernels(prog):
            rgb = _tabulate_iso_grid(model, prog, n_azimuth, dtype, shape, bar)  # checked on the device
        else:
            rgb = _tabulate_iso_scalar(model, prog, n_azimuth, dtype, shape, bar)
            check_table_values(rgb, model)
    meta = {"model": model.name, "n_azimuth": n_azimuth, "azimuth_rule": rule, "precision": precision,
            "phi_d_folded": model.iso_mirror_symmetric, **energy_provenance(model)}
    return IsoTable(rgb=rgb, valid=_grid(shape, model.iso_mirror_symmetric)[0].copy(), meta=meta)


def tabulate_iso_batch(models, n_azimuth: int | None = None, precision: str = "float32",
                       shape=geo.MERL_SHAPE) -> list[IsoTable]:
    """Tables of many models (a bake of many materials): the device buffers of the grid,
    the rotations and the compiled programs are made once and shared by every model."""
    return [tabulate_iso(m, n_azimuth, precision, shape, show_progress=False) for m in models]


def cell_directions(i, j, k, az, shape=geo.MERL_SHAPE):
    """(wi, wo) of shape (len(i), len(az), 3) at the bins' sample points and rotations az
    (the centre, or for a cell only partly above the horizon geometry.merl_sample_angles)."""
    th, td, pd = geo.merl_sample_angles(i, j, k, shape)
    return geo.half_diff_to_dirs(th[:, None], az[None, :], td[:, None], pd[:, None])


def tabulate_iso_reference(model: Model, i, j, k, n_azimuth: int = DEFAULT_AZIMUTHS,
                           shape=geo.MERL_SHAPE) -> np.ndarray:
    """float64 NumPy reference of the isotropic average at cells (i, j, k): (len(i), 3)."""
    az = azimuth_angles(n_azimuth)
    wi, wo = cell_directions(np.asarray(i), np.asarray(j), np.asarray(k), az, shape)
    f = model.reference(wi.reshape(-1, 3), wo.reshape(-1, 3))
    return f.reshape(len(i), len(az), 3).mean(axis=1)
