"""Rotation counts chosen by the lobe: every table within the float32 bound (1e-5) of a
converged float64 rotation average, on every computed cell above 1e-6 of the peak."""

import pytest

from kescl import geometry as geo
from kescl.bench.rotations import STRONG_LOBES, converged_reference, max_rel_err, strong_lobe
from kescl.models import MODELS
from kescl.presets import example_model
from kescl.tabulate import DEFAULT_AZIMUTHS, computed_cells, rotation_rule, rotations_for, tabulate_iso

REDUCED = (30, 30, 60)
BOUND = 1e-5

STRONG = sorted(STRONG_LOBES)
strong = strong_lobe


def error_against_converged(model, shape):
    n = rotations_for(model)
    table = tabulate_iso(model, shape=shape, show_progress=False)
    assert table.meta["n_azimuth"] == n
    ref, self_diff = converged_reference(model, 4 * n, shape)
    assert self_diff < 1e-9  # the reference itself has converged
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
    ref, _ = converged_reference(model, 4 * rotations_for(model), REDUCED)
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
