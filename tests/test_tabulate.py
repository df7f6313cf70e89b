"""Isotropic tabulation: no NaN/Inf/negative for every example model and for
adversarial ones; the symmetry skipping is exact; kernel against reference."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kescl import geometry as geo
from kescl.models import MODELS, model_from_dict
from kescl.presets import example_model
from kescl.tabulate import computed_cells, tabulate_iso, tabulate_iso_reference

from models_common import KES_GRID_VARIANTS, rel_err, scalar_tables, table_rel_err, variant_model

SMALL = (30, 30, 60)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_full_merl_table_of_every_example_is_finite_and_positive(name):
    model = example_model(name)
    table = tabulate_iso(model, 16, show_progress=False)
    v = table.rgb[table.valid]
    assert np.all(np.isfinite(v)) and np.all(v >= 0) and v.max() > 0
    assert np.all(table.rgb[~table.valid] == 0)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_kernel_table_matches_reference(name, rng):
    assert table_rel_err(example_model(name), rng, SMALL, n_cells=1500) < 1e-5


def without_phi_d_fold(model):
    """The same model with the phi_d fold of the isotropic table turned off."""
    cls = type(model)
    unfolded = type("Unfolded" + cls.__name__, (cls,), {"iso_mirror_symmetric": False})
    return unfolded(model.to_dict()["params"])


@pytest.mark.parametrize("asymmetric", [False, True])
def test_phi_d_fold_equals_full_computation(asymmetric):
    params = dict(example_model("kes").to_dict()["params"])
    if asymmetric:  # a bias-asymmetric (twill-like) fabric: not mirror-symmetric...
        params["rho_135"] = [0.5 * v for v in params["rho_135"]]
    model = model_from_dict({"model": "kes", "params": params})
    assert model.mirror_symmetric != asymmetric
    # ...yet its isotropic table is even in phi_d, since KES anisotropy is in h alone
    folded = tabulate_iso(model, 16, shape=SMALL, show_progress=False)
    full = tabulate_iso(without_phi_d_fold(model), 16, shape=SMALL, show_progress=False)
    np.testing.assert_allclose(folded.rgb, full.rgb, rtol=2e-6, atol=1e-12)
    i, *_ = computed_cells(model, SMALL)
    j, *_ = computed_cells(without_phi_d_fold(model), SMALL)
    assert len(i) * 2 == len(j)  # half the phi_d axis computed


positive = st.floats(1e-4, 1e3)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(positive, positive, positive, positive), min_size=3, max_size=10),
       st.floats(-0.9, 20), st.floats(0.5, 4), st.floats(1, 64), st.floats(1, 100))  # the schema's b, c
def test_adversarial_kes_tables_stay_finite(nodes, a, b, c, cap):
    r0, r45, r90, r135 = map(list, zip(*nodes))
    for name in ("kes", "kes-microfacet"):
        params = {"theta_h_step_deg": 40.0 / len(nodes), "rho_0": r0, "rho_45": r45, "rho_90": r90,
                  "rho_135": r135, "correction_a": a, "correction_b": b, "correction_c": c,
                  "pole_cap": cap, "diffuse": 0.1, "specular": 0.9}
        model = model_from_dict({"model": name, "params": params})
        table = tabulate_iso(model, 8, shape=(20, 20, 40), show_progress=False)
        v = table.rgb[table.valid]
        assert np.all(np.isfinite(v)) and np.all(v >= 0)


@pytest.mark.parametrize("alphas", [(1e-3, 1e-3), (1e-3, 1.0), (1.0, 1.0)])
def test_extreme_ggx_tables_stay_finite(alphas):
    model = example_model("ggx-aniso").with_params(alpha_x=alphas[0], alpha_y=alphas[1])
    table = tabulate_iso(model, 8, shape=SMALL, show_progress=False)
    v = table.rgb[table.valid]
    assert np.all(np.isfinite(v)) and np.all(v >= 0)


@pytest.mark.parametrize("name", ["kes", "ggx-aniso"])
@pytest.mark.parametrize("precision, bound", [("float32", 1e-5), ("float64", 1e-10)])
def test_whole_merl_grid_matches_reference(name, precision, bound):
    """Every computed cell of the full 90 x 90 x 180 grid, not a sample of them.

    float64 to 1e-10, not 1e-12: at theta_h ~ 0.003 deg and theta_d = 89.5 deg the
    reference's own half vector, normalize(wi + wo), has its azimuth off by ~2e-10 rad
    (wi + wo nearly cancels), which the KES azimuth dependence turns into 6e-11; the
    kernel gets the exact half vector. Elsewhere the two agree to ~1e-14.
    """
    model = example_model(name)
    table = tabulate_iso(model, 8, precision, show_progress=False)
    i, j, k, _ = computed_cells(model)
    ref = np.concatenate([tabulate_iso_reference(model, i[s], j[s], k[s], 8)
                          for s in np.array_split(np.arange(len(i)), 8)])
    floor = 0.0 if precision == "float64" else 1e-6
    assert rel_err(table.rgb[i, j, k], ref, floor) < bound


def every_cell_error(model, precision, shape):
    table = tabulate_iso(model, 8, precision, shape=shape, show_progress=False)
    i, j, k, _ = computed_cells(model, shape)
    ref = np.concatenate([tabulate_iso_reference(model, i[s], j[s], k[s], 8, shape)
                          for s in np.array_split(np.arange(len(i)), 8)])
    return rel_err(table.rgb[i, j, k], ref, 0.0 if precision == "float64" else 1e-6)


@pytest.mark.parametrize("name, params", KES_GRID_VARIANTS)
@pytest.mark.parametrize("precision, bound", [("float32", 1e-5), ("float64", 1e-10)])
def test_kes_grid_programs_match_reference_on_every_cell(name, params, precision, bound):
    """Every switch of the KES grid kernels (leaf term, grazing cap, masking), every cell of a
    reduced grid; the full grid in the slow suite (float64 bound: see the test above)."""
    assert every_cell_error(variant_model(name, params), precision, SMALL) < bound


@pytest.mark.slow
@pytest.mark.parametrize("name, params", KES_GRID_VARIANTS)
@pytest.mark.parametrize("precision, bound", [("float32", 1e-5), ("float64", 1e-10)])
def test_kes_grid_programs_match_reference_on_the_full_grid(name, params, precision, bound):
    assert every_cell_error(variant_model(name, params), precision, geo.MERL_SHAPE) < bound


@pytest.mark.parametrize("name, params", [("ggx-aniso", {}), *KES_GRID_VARIANTS[1::2]])
def test_scalar_fallback_makes_the_grid_paths_table(name, params):
    """The kescl_brdf kernels (models without the grid interface) still tabulate, and agree."""
    from kescl.cl.context import program_for
    from kescl.tabulate import grid_kernels

    model = variant_model(name, params)
    scalar = scalar_tables(model)
    assert grid_kernels(program_for(model, False, specialise=True))
    assert not grid_kernels(program_for(scalar, False, specialise=True))
    grid = tabulate_iso(model, 8, shape=SMALL, show_progress=False).rgb
    fallback = tabulate_iso(scalar, 8, shape=SMALL, show_progress=False).rgb
    assert rel_err(fallback, grid) < 1e-5 and np.array_equal(fallback == 0, grid == 0)


@pytest.mark.parametrize("name", ["ggx-aniso", "ward-aniso", "ashikhmin-shirley", "kes", "kes-microfacet"])
@pytest.mark.parametrize("bad", [-0.5, np.nan, np.inf])
def test_grid_kernel_refuses_non_finite_or_negative_values(name, bad):
    """The grid path checks its values on the device: a broken parameter vector (bypassing
    validation, as a model bug would) must still stop the table."""
    from kescl.errors import KesclError

    model = example_model(name)
    model.params["diffuse"] = np.array([0.1, bad, 0.1])
    with pytest.raises(KesclError, match="non-finite or negative"):
        tabulate_iso(model, 8, shape=SMALL, show_progress=False)
    table = tabulate_iso(example_model(name), 8, shape=SMALL, show_progress=False)
    assert np.all(np.isfinite(table.rgb)) and table.rgb.min() >= 0  # the flag was reset


def test_batch_shares_the_device_set_up_and_matches_single_tables():
    """A bake of many materials: one grid plan per shape serves every model, and each
    table is the one tabulate_iso makes alone (the shared output buffer is read per model)."""
    from kescl.tabulate import _iso_grid_plan, tabulate_iso_batch

    models = [example_model("ggx-aniso"), example_model("ward-aniso"),
              example_model("ggx-aniso").with_params(alpha_x=0.05)]
    before = _iso_grid_plan.cache_info()
    tables = tabulate_iso_batch(models, 8, shape=SMALL)
    after = _iso_grid_plan.cache_info()
    assert after.misses - before.misses <= 1 and after.hits - before.hits >= 2
    for model, table in zip(models, tables):
        alone = tabulate_iso(model, 8, shape=SMALL, show_progress=False)
        np.testing.assert_array_equal(table.rgb, alone.rgb)
    assert not np.array_equal(tables[0].rgb, tables[2].rgb)


def test_half_the_rotations_where_psi_and_pi_minus_psi_agree():
    """psi and pi - psi give the same cell values only for a mirror-symmetric fabric whose
    orientation enters through phi_h alone; the table is then the full average's."""
    from kescl.tabulate import grid_rotations

    params = dict(example_model("kes").to_dict()["params"])
    params["rho_135"] = [0.5 * v for v in params["rho_135"]]
    twill = model_from_dict({"model": "kes", "params": params})
    assert len(grid_rotations(example_model("kes"), 64)) == 32
    assert len(grid_rotations(example_model("ward-aniso"), 64)) == 32
    assert len(grid_rotations(example_model("kes"), 63)) == 63  # odd: the midpoints do not pair
    assert len(grid_rotations(twill, 64)) == 64
    assert len(grid_rotations(example_model("ggx-aniso"), 64)) == 64  # Smith reads wi, wo azimuths
    assert len(grid_rotations(variant_model("kes-microfacet", {"masking": "smith"}), 64)) == 64
    for model in (example_model("kes"), example_model("ward-aniso"), variant_model("kes", {"correction_a": 4.0})):
        half = tabulate_iso(model, 16, shape=SMALL, show_progress=False).rgb
        full = tabulate_iso(scalar_tables(model), 16, shape=SMALL, show_progress=False).rgb  # every rotation
        assert rel_err(half, full) < 1e-5
