"""`kescl bench tabulate`: OpenCL tabulation against the float64 NumPy reference, in one run.

Both sides do the same job, the isotropic MERL table (every above-horizon cell
that symmetry leaves distinct, averaged over the fabric rotations). The kernel
runs the whole job (after one warm-up run that compiles and caches); the
reference runs a fixed random subset of cells and is timed per evaluation, as
the output says. Errors are compared on that subset, counting only values
above FLOOR_FRACTION of the subset's peak as non-zero.
"""

from __future__ import annotations

import time

import numpy as np

from kescl.models import Model
from kescl.tabulate import DEFAULT_AZIMUTHS, computed_cells, tabulate_iso, tabulate_iso_reference

FLOOR_FRACTION = 1e-6
REFERENCE_CELLS = 4096


def bench_tabulation(model: Model, name: str, precision: str = "float32",
                     n_azimuth: int = DEFAULT_AZIMUTHS, reference_cells: int = REFERENCE_CELLS,
                     repeats: int = 3, seed: int = 0) -> dict:
    i, j, k, _ = computed_cells(model)
    evals = len(i) * n_azimuth
    table = tabulate_iso(model, n_azimuth, precision, show_progress=False)  # warm-up: compile, cache
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        table = tabulate_iso(model, n_azimuth, precision, show_progress=False)
        times.append(time.perf_counter() - t0)
    t_cl = min(times)

    rng = np.random.default_rng(seed)
    sel = rng.choice(len(i), size=min(reference_cells, len(i)), replace=False)
    ref_times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ref = tabulate_iso_reference(model, i[sel], j[sel], k[sel], n_azimuth)
        ref_times.append(time.perf_counter() - t0)
    t_ref = min(ref_times)
    ref_evals = len(sel) * n_azimuth

    got = table.rgb[i[sel], j[sel], k[sel]]
    floor = FLOOR_FRACTION * float(ref.max())
    big = ref > floor
    rel = np.abs(got - ref)[big] / ref[big]
    below = np.abs(got - ref)[~big]
    return {
        "name": name,
        "model": model.name,
        "precision": precision,
        "cells": int(len(i)),
        "azimuths": n_azimuth,
        "evals": int(evals),
        "seconds": round(t_cl, 4),
        "evals_per_s": round(evals / t_cl),
        "reference_cells": int(len(sel)),
        "reference_seconds": round(t_ref, 4),
        "reference_evals_per_s": round(ref_evals / t_ref),
        "reference_note": f"NumPy float64 on {len(sel)} random cells, rate scaled per evaluation",
        "speedup": round((evals / t_cl) / (ref_evals / t_ref), 2),
        "max_rel_err": float(rel.max()) if rel.size else 0.0,
        "floor": floor,
        "max_abs_err_below_floor": float(below.max()) if below.size else 0.0,
    }
