"""Rotation count against error for the isotropic table (BENCHMARKS.md).

For each model and rotation count n: the float32 table's wall time and its
largest relative error, over every computed cell above 1e-6 of the peak,
against a converged float64 rotation average (the float64 table with
REFERENCE_FACTOR times the largest count timed; Richardson's estimate of its
own error, from it, half and a quarter as many rotations, is reported). The
rule's own choice (kescl.tabulate.rotations_for) is always among the counts.
"""

from __future__ import annotations

import time

from kescl import geometry as geo
from kescl.models import Model
from kescl.tabulate import (FLOOR_FRACTION, computed_cells, kink_error_estimate, max_rel_err,  # noqa: F401
                            rotation_rule, rotations_for, tabulate_iso)

REFERENCE_FACTOR = 4


def converged_reference(model: Model, n_azimuth: int, shape=geo.MERL_SHAPE):
    """The float64 table with n_azimuth rotations (n_azimuth divisible by 4), and Richardson's
    estimate of its error from the tables at n_azimuth / 2 and n_azimuth / 4
    (kescl.tabulate.kink_error_estimate: honest for integrands with kinks in the rotation,
    which converge as O(h^2), and for smooth ones, whose differences are at rounding)."""
    ref, half, quarter = (tabulate_iso(model, n_azimuth // d, "float64", shape=shape, show_progress=False).rgb
                          for d in (1, 2, 4))
    return ref, kink_error_estimate(max_rel_err(quarter, half), max_rel_err(half, ref))


def rotation_study(model: Model, label: str, counts=(32, 64, 128, 256, 512, 1024),
                   shape=geo.MERL_SHAPE, repeats: int = 1):
    """Yield one dict per rotation count: time, evaluations per second and error, and the
    time the rule took to choose (rule_seconds: for an integrand with kinks, the probe
    tables it measures, with their program builds, unless this process has asked before)."""
    t0 = time.perf_counter()
    auto = rotations_for(model)
    rule_seconds = round(time.perf_counter() - t0, 3)
    counts = sorted(set(counts) | {auto})
    ref, ref_error = converged_reference(model, REFERENCE_FACTOR * max(counts), shape)
    i, j, k, _ = computed_cells(model, shape)
    tabulate_iso(model, counts[0], shape=shape, show_progress=False)  # compile, make buffers
    for n in counts:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            table = tabulate_iso(model, n, shape=shape, show_progress=False)
            times.append(time.perf_counter() - t0)
        yield {"case": label, "model": model.name, "azimuths": n, "chosen": n == auto,
               "lobe_width": model.lobe_azimuth_width(), "rule": rotation_rule(model),
               "rule_seconds": rule_seconds, "seconds": round(min(times), 4),
               "evals_per_s": round(len(i) * n / min(times)),
               "max_rel_err": max_rel_err(table.rgb[i, j, k], ref[i, j, k]),
               "reference_azimuths": REFERENCE_FACTOR * max(counts),
               "reference_error_estimate": ref_error}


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


# Integrands with kinks in the rotation (Model.rotation_kinks), where the midpoint rule
# converges only as O(h^2): the example satin with Smith masking (a bilinear table in phi),
# and the satin with rho_90 scaled by 1/100 and both bias curves by 1/10 (the pole floor
# active at every node from 6 to 42 degrees), as kes and as kes-microfacet with V-cavity
# masking (with Smith as well the rule chooses as many rotations, each dearer: BENCHMARKS.md).
KINKED_CASES = ("kes-microfacet-smith", "kes-pole-floor", "kes-microfacet-pole-floor")


def kinked_case(label: str) -> Model:
    from kescl.presets import example_model

    if label == "kes-microfacet-smith":
        return example_model("kes-microfacet").with_params(masking="smith")
    if label == "kes-pole-floor":
        base = example_model("kes")
    else:
        base = example_model("kes-microfacet").with_params(masking="v-cavity")
    p = base.params
    return base.with_params(rho_90=p["rho_90"] / 100, rho_45=p["rho_45"] / 10, rho_135=p["rho_135"] / 10)


def case_model(label: str) -> Model:
    """An example model by name, a STRONG_LOBES label or a KINKED_CASES label."""
    from kescl.presets import example_model

    if label in STRONG_LOBES:
        return strong_lobe(label)
    return kinked_case(label) if label in KINKED_CASES else example_model(label)


def main(argv=None) -> None:
    """python -m kescl.bench.rotations [CASE ...]: example names, STRONG_LOBES or KINKED_CASES labels."""
    import json
    import sys

    cases = (argv if argv is not None else sys.argv[1:]) or [
        "ggx-aniso", "ward-aniso", "ashikhmin-shirley", *STRONG_LOBES, *KINKED_CASES]
    for case in cases:
        for line in rotation_study(case_model(case), case):
            print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
