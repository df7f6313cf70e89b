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

import functools
import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.models.base import Model
from kescl.tables import IsoTable  # noqa: F401  (re-exported: the table type's home is kescl.tables)

# Rotations averaged over [0, pi). The study in BENCHMARKS.md
# (examples/azimuth_convergence.py) shows the example models converged to the
# float32 floor (~1e-5 relative to a 1024-rotation table) from 32 on; 64 keeps
# that margin for lobes twice as narrow as the satin preset's.
DEFAULT_AZIMUTHS = 64
CELLS_PER_LAUNCH = 1 << 18


def azimuth_angles(n_azimuth: int) -> np.ndarray:
    """Midpoints of n equal steps over [0, pi): the fabric rotations averaged."""
    if n_azimuth < 1:
        raise KesclError(f"--azimuths must be at least 1, got {n_azimuth}.")
    return (np.arange(n_azimuth) + 0.5) * (np.pi / n_azimuth)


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
        todo[:, :, shape[2] // 2:] = False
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


def computed_cells(model: Model, shape=geo.MERL_SHAPE):
    """(i, j, k) index arrays of the cells the kernel computes, and the full valid mask."""
    valid, groups = _grid(tuple(shape), model.iso_mirror_symmetric)
    return (*(np.concatenate([g[n] for g in groups]) for n in (1, 2, 3)), valid)


def _fill_mirror(rgb: np.ndarray, model: Model) -> None:
    if model.iso_mirror_symmetric:
        n = rgb.shape[2]
        rgb[:, :, n - n // 2:] = rgb[:, :, : n // 2][:, :, ::-1]


def check_table_values(values: np.ndarray, model: Model) -> None:
    """Refuse to hand on a table with NaN, Inf or negative computed values (a model bug)."""
    bad = ~np.isfinite(values) | (values < 0)
    if bad.any():
        raise KesclError(f"model '{model.name}' produced {int(bad.any(-1).sum())} non-finite or "
                         "negative table cells; nothing was written (please report this model file).")


def tabulate_iso(model: Model, n_azimuth: int = DEFAULT_AZIMUTHS, precision: str = "float32",
                 shape=geo.MERL_SHAPE, show_progress: bool = True) -> IsoTable:
    """The model's isotropic MERL table, computed by the OpenCL kernel."""
    import pyopencl as cl

    from kescl.cl.context import get_context, get_queue, program_for
    from kescl.progress import progress

    dtype = np.float64 if precision == "float64" else np.float32
    az = azimuth_angles(n_azimuth)
    valid, groups = _grid(tuple(shape), model.iso_mirror_symmetric)

    ctx, q = get_context(), get_queue()
    prog = program_for(model, precision == "float64")
    mf = cl.mem_flags
    to_dev = lambda a, t=dtype: cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,
                                          hostbuf=np.ascontiguousarray(a, dtype=t))
    pbuf = to_dev(model.pack())
    weight = dtype(1.0 / n_azimuth)
    kern = cl.Kernel(prog, "tabulate_iso")

    rgb = np.zeros(shape + (3,), dtype=np.float64)
    total = sum(len(g[4]) for g in groups) * n_azimuth
    with progress(total=total, desc=f"tabulate {model.name}", unit="eval",
                  unit_scale=True, enabled=show_progress) as bar:
        for axes_angles, i, j, k, cells, cos_i, cos_o in groups:
            axes = [to_dev(f(a)) for a in axes_angles for f in (np.sin, np.cos)]
            out = np.zeros((len(cells), 3), dtype=dtype)
            for start in range(0, len(cells), CELLS_PER_LAUNCH):
                part = cells[start:start + CELLS_PER_LAUNCH]
                cbuf = to_dev(part, np.uint32)
                cib = to_dev(cos_i[start:start + CELLS_PER_LAUNCH])
                cob = to_dev(cos_o[start:start + CELLS_PER_LAUNCH])
                acc = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR,
                                hostbuf=np.zeros((len(part), 3), dtype=dtype))
                for a in az:
                    kern(q, (len(part),), None, cbuf, cib, cob, *axes, dtype(np.sin(a)),
                         dtype(np.cos(a)), weight, pbuf, acc)
                    q.finish()
                    bar.update(len(part))
                cl.enqueue_copy(q, out[start:start + len(part)], acc)
            check_table_values(out, model)  # the computed cells; the rest is copies and zeros
            rgb[i, j, k] = out
    _fill_mirror(rgb, model)
    rgb[~valid] = 0.0
    meta = {"model": model.name, "n_azimuth": n_azimuth, "precision": precision,
            "phi_d_folded": model.iso_mirror_symmetric}
    return IsoTable(rgb=rgb, valid=valid.copy(), meta=meta)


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
