"""Rotation count against error for the isotropic table (BENCHMARKS.md).

For each model and rotation count n: the float32 table's wall time and its
largest relative error, over every computed cell above 1e-6 of the peak,
against a converged float64 rotation average (the float64 table with
REFERENCE_FACTOR times the largest count timed; its own convergence is
checked against half as many rotations and reported). The rule's own choice
(kescl.tabulate.rotations_for) is always among the counts.
"""

from __future__ import annotations

import time

import numpy as np

from kescl import geometry as geo
from kescl.models import Model
from kescl.tabulate import computed_cells, rotations_for, tabulate_iso

FLOOR_FRACTION = 1e-6
REFERENCE_FACTOR = 4


def max_rel_err(got: np.ndarray, ref: np.ndarray, floor_fraction: float = FLOOR_FRACTION) -> float:
    big = ref > floor_fraction * ref.max()
    return float((np.abs(got - ref)[big] / ref[big]).max()) if big.any() else 0.0


def converged_reference(model: Model, n_azimuth: int, shape=geo.MERL_SHAPE):
    """The float64 table with n_azimuth rotations, and its difference to n_azimuth / 2."""
    ref = tabulate_iso(model, n_azimuth, "float64", shape=shape, show_progress=False).rgb
    half = tabulate_iso(model, n_azimuth // 2, "float64", shape=shape, show_progress=False).rgb
    return ref, max_rel_err(half, ref)


def rotation_study(model: Model, label: str, counts=(32, 64, 128, 256, 512, 1024),
                   shape=geo.MERL_SHAPE, repeats: int = 1):
    """Yield one dict per rotation count: time, evaluations per second and error."""
    auto = rotations_for(model)
    counts = sorted(set(counts) | {auto})
    ref, ref_self = converged_reference(model, REFERENCE_FACTOR * max(counts), shape)
    i, j, k, _ = computed_cells(model, shape)
    tabulate_iso(model, counts[0], shape=shape, show_progress=False)  # compile, make buffers
    for n in counts:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            table = tabulate_iso(model, n, shape=shape, show_progress=False)
            times.append(time.perf_counter() - t0)
        yield {"case": label, "model": model.name, "azimuths": n, "chosen": n == auto,
               "lobe_width": model.lobe_azimuth_width(), "seconds": round(min(times), 4),
               "evals_per_s": round(len(i) * n / min(times)),
               "max_rel_err": max_rel_err(table.rgb[i, j, k], ref[i, j, k]),
               "reference_azimuths": REFERENCE_FACTOR * max(counts),
               "reference_self_diff": ref_self}


# Lobes far narrower in phi_h than the examples' (64 rotations leave errors of 0.14-0.87).
STRONG_LOBES = {
    "ggx-0.02-0.6": ("ggx-aniso", dict(alpha_x=0.02, alpha_y=0.6, diffuse=0.0)),
    "ggx-0.005-0.5": ("ggx-aniso", dict(alpha_x=0.005, alpha_y=0.5, diffuse=0.0)),
    "ward-0.02-0.6": ("ward-aniso", dict(alpha_x=0.02, alpha_y=0.6, diffuse=0.0)),
    "as-10-1e4": ("ashikhmin-shirley", dict(nu=10, nv=1e4, diffuse=0.0)),
}


def strong_lobe(label: str) -> Model:
    from kescl.models import MODELS

    name, params = STRONG_LOBES[label]
    return MODELS[name](params)


def main(argv=None) -> None:
    """python -m kescl.bench.rotations [CASE ...]: example names or STRONG_LOBES labels."""
    import json
    import sys

    from kescl.presets import example_model

    cases = (argv if argv is not None else sys.argv[1:]) or [
        "ggx-aniso", "ward-aniso", "ashikhmin-shirley", *STRONG_LOBES]
    for case in cases:
        model = strong_lobe(case) if case in STRONG_LOBES else example_model(case)
        for line in rotation_study(model, case):
            print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
