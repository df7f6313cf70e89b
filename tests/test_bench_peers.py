"""The benchmark modules' own logic: the peer contenders compute the same table as
kescl, the ceiling micro-kernels measure something, the rotation study reports
the rule's choice. Speed itself is measured by `kescl bench`, not asserted here."""

import json

import numpy as np
import pytest

from kescl.bench.ceiling import GRID_COUNTS, fraction_of_ceiling, measure_ceiling
from kescl.bench.rotations import rotation_study
from kescl.models import MODELS
from kescl.presets import example_model
from kescl.tabulate import rotations_for

SMALL = (12, 12, 24)


def test_ceiling_micro_kernels_measure_positive_rates():
    c = measure_ceiling(work_items=256, iterations=256, repeats=1)
    assert set(c) == {"fma_per_s", "sqrt_per_s", "div_per_s"}
    assert all(np.isfinite(v) and v > 0 for v in c.values())
    assert c["fma_per_s"] > c["sqrt_per_s"]  # a CPU's divider is never faster than its FMA units


def test_fraction_of_ceiling_arithmetic():
    c = {"fma_per_s": 50e9, "sqrt_per_s": 2e9, "div_per_s": 2e9}
    f = fraction_of_ceiling("ggx-aniso", 1e9, c)
    assert f["fma_fraction"] == round(GRID_COUNTS["ggx-aniso"]["ops"] * 1e9 / 50e9, 3)
    assert f["exact_sqrt_div_cap_evals_per_s"] == round(2e9 / 3)
    assert "exact_sqrt_div_cap_evals_per_s" not in fraction_of_ceiling("ward-aniso", 1e9, c)


def test_rotation_study_reports_the_rules_choice_and_converges():
    model = MODELS["ggx-aniso"](dict(alpha_x=0.05, alpha_y=0.5, diffuse=0.0))
    lines = list(rotation_study(model, "narrow", counts=(16, 64), shape=SMALL))
    json.dumps(lines)
    chosen = [x for x in lines if x["chosen"]]
    n = rotations_for(model)
    assert n > 64 and len(chosen) == 1 and chosen[0]["azimuths"] == n
    errs = {x["azimuths"]: x["max_rel_err"] for x in lines}
    assert errs[16] > errs[64] > errs[n] and errs[n] < 1e-5
    assert lines[0]["reference_error_estimate"] < 1e-9  # a smooth integrand: converged to rounding


def test_peer_contenders_compute_the_same_table():
    pytest.importorskip("drjit")  # the optional `peers` extra
    pytest.importorskip("mitsuba")
    from kescl.bench.peers import bench_peers

    lines = list(bench_peers(example_model("ggx-aniso"), "ggx-aniso", 16, repeats=1, shape=SMALL))
    json.dumps(lines)
    by = {x.get("contender"): x for x in lines}
    assert by["kescl"]["max_rel_diff_vs_reference"] < 1e-5
    assert by["drjit"]["max_rel_diff_vs_kescl"] < 1e-5  # the same formula
    # Mitsuba's separable Smith masking differs from the height-correlated one, most at grazing
    assert 1e-3 < by["mitsuba3-roughconductor"]["max_rel_diff_vs_kescl"] < 1.0
    summary = lines[-1]
    assert summary["summary"] == "ggx-aniso" and summary["kescl_vs_drjit_kernel"] > 0


def test_peer_kes_versions_compute_the_same_table():
    pytest.importorskip("drjit")
    pytest.importorskip("mitsuba")
    from kescl.bench.peers import bench_peers

    for model in (example_model("kes"), example_model("kes").with_params(correction_a=4.0)):
        lines = list(bench_peers(model, "kes", 16, repeats=1, shape=SMALL))
        json.dumps(lines)
        by = {x.get("contender"): x for x in lines}
        assert by["kescl"]["max_rel_diff_vs_reference"] < 1e-5
        assert by["drjit"]["max_rel_diff_vs_reference"] < 1e-5
        assert by["drjit"]["max_rel_diff_vs_kescl"] < 1e-5  # the same formula
        assert by["mitsuba3-roughconductor"]["max_rel_diff_vs_kescl"] is None  # GGX: no KES in Mitsuba
        assert lines[-1]["mitsuba_formula"].startswith("GGX")
