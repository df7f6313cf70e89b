"""Rotation counts chosen by the lobe: every table within the float32 bound (1e-5) of a
converged float64 rotation average, on every computed cell above 1e-6 of the peak.
Where the integrand has kinks in the rotation (Smith's bilinear table, the KES pole
floor) the count is measured by doubling, and the reference's convergence is judged by
Richardson's estimate of its error (O(h^2)), not by a difference only smooth integrands reach."""

import numpy as np
import pytest

from kescl import geometry as geo
from kescl.bench.rotations import (KINKED_CASES, STRONG_LOBES, converged_reference, kinked_case, max_rel_err,
                                   strong_lobe)
from kescl.models import MODELS
from kescl.presets import example_model
from kescl.tabulate import (DEFAULT_AZIMUTHS, KINK_TOLERANCE, computed_cells, kink_error_estimate,
                            rotation_rule, rotations_for, tabulate_iso)

REDUCED = (30, 30, 60)
BOUND = 1e-5
REFERENCE_FACTOR = 4  # the reference has this many times the table's rotations

STRONG = sorted(STRONG_LOBES)
strong = strong_lobe


def error_against_converged(model, shape):
    n = rotations_for(model)
    table = tabulate_iso(model, shape=shape, show_progress=False)
    assert table.meta["n_azimuth"] == n
    ref, ref_error = converged_reference(model, REFERENCE_FACTOR * n, shape)
    assert ref_error < BOUND / 10  # the reference itself has converged (Richardson's estimate)
    i, j, k, _ = computed_cells(model, shape)
    return max_rel_err(table.rgb[i, j, k], ref[i, j, k])


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_example_within_bound_of_converged_average(name):
    assert error_against_converged(example_model(name), REDUCED) <= BOUND


@pytest.mark.parametrize("label", STRONG)
def test_strongly_anisotropic_lobes_within_bound(label):
    assert error_against_converged(strong(label), REDUCED) <= BOUND


def test_the_default_count_is_far_from_converged_for_a_narrow_lobe():
    """What the rule is for: 64 rotations miss the narrow lobe by far more than the bound."""
    model = strong("ggx-0.02-0.6")
    table = tabulate_iso(model, DEFAULT_AZIMUTHS, shape=REDUCED, show_progress=False)
    ref, _ = converged_reference(model, REFERENCE_FACTOR * rotations_for(model), REDUCED)
    i, j, k, _ = computed_cells(model, REDUCED)
    assert max_rel_err(table.rgb[i, j, k], ref[i, j, k]) > 1e-2


def test_count_grows_with_anisotropy_and_is_recorded():
    ggx = MODELS["ggx-aniso"]
    counts = [rotations_for(ggx(dict(alpha_x=a, alpha_y=0.5))) for a in (0.5, 0.1, 0.02, 0.005)]
    assert counts == sorted(counts) and counts[0] < counts[-1]
    assert all(n % 32 == 0 for n in counts)
    assert rotation_rule(example_model("kes")) == f"lobe width {example_model('kes').lobe_azimuth_width():.3g}"
    table = tabulate_iso(ggx(dict(alpha_x=0.02, alpha_y=0.5)), shape=(6, 6, 12), show_progress=False)
    assert table.meta["n_azimuth"] == counts[2] and table.meta["azimuth_rule"] == "lobe width 0.04"
    given = tabulate_iso(ggx(), 40, shape=(6, 6, 12), show_progress=False)
    assert given.meta["n_azimuth"] == 40 and given.meta["azimuth_rule"] == "given"


@pytest.mark.parametrize("label", KINKED_CASES)
def test_integrands_with_kinks_within_bound(label):
    assert error_against_converged(kinked_case(label), REDUCED) <= BOUND


def test_kinked_integrands_double_the_lobes_count_and_say_so():
    smooth = example_model("kes-microfacet").with_params(masking="v-cavity")
    smith = kinked_case("kes-microfacet-smith")
    assert smooth.rotation_kinks() is None and smith.rotation_kinks() == "Smith table"
    assert kinked_case("kes-pole-floor").rotation_kinks() == "pole floor"
    assert kinked_case("kes-microfacet-pole-floor").with_params(masking="smith").rotation_kinks() == \
        "Smith table and pole floor"
    n = rotations_for(smith)
    assert n > rotations_for(smooth) and n % rotations_for(smooth) == 0  # doubled from the lobe's count
    rule = rotation_rule(smith)
    assert rule.startswith(rotation_rule(smooth) + "; kinks in the rotation (Smith table): "
                           f"doubled to {n}, converged, estimated error ")
    table = tabulate_iso(smith, shape=(6, 6, 12), show_progress=False)
    assert table.meta["n_azimuth"] == n and table.meta["azimuth_rule"] == rule


def test_the_lobes_count_is_not_enough_where_the_integrand_has_kinks():
    """What measuring the count is for: the lobe's count misses the pole-floor satin's average
    by far more than the bound (a kink converges as O(h^2), not exponentially)."""
    model = kinked_case("kes-pole-floor")
    lobe = tabulate_iso(model, 32, shape=REDUCED, show_progress=False)  # the lobe rule alone: 32
    ref, _ = converged_reference(model, REFERENCE_FACTOR * rotations_for(model), REDUCED)
    i, j, k, _ = computed_cells(model, REDUCED)
    assert rotations_for(model) >= 32 * 2 ** 8
    assert max_rel_err(lobe.rgb[i, j, k], ref[i, j, k]) > 1e-2


def test_richardson_estimate_of_a_kinked_integral():
    """kink_error_estimate against the exact error of the midpoint rule on |cos psi| (one kink
    per period): within a factor of two, and never the optimism a smooth rate would give."""
    exact = 2.0 / np.pi
    rule = {n: np.abs(np.cos((np.arange(n) + 0.5) * np.pi / n + 0.3)).mean() for n in (64, 128, 256)}
    estimate = kink_error_estimate(abs(rule[64] - rule[128]), abs(rule[128] - rule[256]))
    error = abs(rule[256] - exact)
    assert 0.5 * error <= estimate <= 2.0 * error
    assert kink_error_estimate(1e-3, 1e-6) == 1e-6 / 3.0  # a faster ratio is capped at O(h^2)
    assert kink_error_estimate(1e-3, 1e-3) == 1e-3       # no convergence seen: the difference itself
    assert KINK_TOLERANCE < BOUND / 2


@pytest.mark.slow
@pytest.mark.parametrize("label", KINKED_CASES)
def test_integrands_with_kinks_within_bound_full_grid(label):
    assert error_against_converged(kinked_case(label), geo.MERL_SHAPE) <= BOUND


@pytest.mark.slow
@pytest.mark.parametrize("label", STRONG)
def test_strongly_anisotropic_lobes_within_bound_full_grid(label):
    assert error_against_converged(strong(label), geo.MERL_SHAPE) <= BOUND


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_example_within_bound_full_grid(name):
    assert error_against_converged(example_model(name), geo.MERL_SHAPE) <= BOUND


def test_rotation_count_is_in_kescl_info_and_the_exr_header(tmp_path):
    from kescl.info import describe
    from kescl.io.exr import read_exr_header, write_exr_table
    from kescl.presets import example_text

    path = tmp_path / "ward.json"
    path.write_text(example_text(MODELS["ward-aniso"].example_file))
    n = rotations_for(example_model("ward-aniso"))
    assert f"isotropic table: {n} fabric rotations averaged (lobe width" in describe(path)
    table = tabulate_iso(example_model("ward-aniso"), shape=(6, 6, 12), show_progress=False)
    write_exr_table(tmp_path / "t.exr", table)
    assert read_exr_header(tmp_path / "t.exr")["kescl:azimuths"] == n
    assert f"fabric rotations averaged: {n}" in describe(tmp_path / "t.exr")
