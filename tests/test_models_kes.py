"""The extended-KES model in both forms: exactness at the measured orientations,
the pole rule, kernel against reference, reciprocity, energy."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kescl import geometry as geo
from kescl.cl.evaluate import evaluate
from kescl.errors import KesclError
from kescl.models import model_from_dict
from kescl.models.kes import CURVE_NAMES, MASKING, bilinear_backfacing
from kescl.presets import example_model

from models_common import (adversarial_pairs, directional_albedo, kernel_and_reference, rel_err,
                           table_rel_err)
from conftest import random_hemisphere


def asymmetric_curves():
    """A twill-like fabric: rho_45 != rho_135 (bias asymmetry), 15 nodes at 3 degrees."""
    th = np.arange(15) * 3.0
    lobe = lambda a, s: 0.02 + a * np.exp(-(th / s) ** 2)
    return {"theta_h_step_deg": 3.0, "rho_0": lobe(1.5, 22), "rho_45": lobe(3.0, 12),
            "rho_90": lobe(5.0, 9), "rho_135": lobe(2.0, 15)}


FORMS = ["kes", "kes-microfacet", "kes-microfacet/smith"]


def form(label):
    """The example model of a form; 'kes-microfacet/smith' with Smith masking."""
    name, _, masking = label.partition("/")
    model = example_model(name)
    return model.with_params(masking=masking) if masking else model


def specular_plane_pairs(psi_deg, theta_h_deg):
    """The seed's Step 1 geometry: theta_d = 45 deg, wi, wo, n in the plane at orientation psi."""
    th = np.radians(np.asarray(theta_h_deg, dtype=float))
    return geo.half_diff_to_dirs(th, np.radians(psi_deg), np.full_like(th, np.pi / 4), np.zeros_like(th))


@pytest.mark.parametrize("curves", ["satin", "asymmetric"])
def test_kes_is_exact_at_the_four_measured_orientations(curves):
    params = example_model("kes").to_dict()["params"] if curves == "satin" else asymmetric_curves()
    model = model_from_dict({"model": "kes", "params": {**params, "diffuse": 0, "specular": 1}})
    nodes = np.arange(1, len(params["rho_0"])) * params["theta_h_step_deg"]  # theta_h > 0
    for name, psi in zip(CURVE_NAMES, (0, 45, 90, 135)):
        for sign_psi in (psi, psi + 180):  # the other side of the mirror direction
            wi, wo = specular_plane_pairs(sign_psi, nodes)
            want = np.asarray(params[name])[1:]
            np.testing.assert_allclose(model.reference(wi, wo)[:, 0], want, rtol=1e-12)
            np.testing.assert_allclose(evaluate(model, wi, wo, "float64")[:, 0], want, rtol=1e-12)
            np.testing.assert_allclose(evaluate(model, wi, wo, "float32")[:, 0], want, rtol=5e-6)


def test_kes_at_theta_h_zero_uses_the_orientation_average():
    params = asymmetric_curves()
    model = model_from_dict({"model": "kes", "params": {**params, "specular": 1}})
    wi, wo = specular_plane_pairs(0, [0.0])
    inv = np.array([1.0 / params[n][0] for n in CURVE_NAMES])
    np.testing.assert_allclose(model.reference(wi, wo)[0, 0], 1.0 / inv.mean(), rtol=1e-12)
    np.testing.assert_allclose(evaluate(model, wi, wo)[0, 0], 1.0 / inv.mean(), rtol=1e-12)


@pytest.mark.parametrize("name", FORMS)
@pytest.mark.parametrize("correction", [None, (4.0, 0.9, 50.0), (-0.5, 2.0, 1.0)])
def test_kernel_matches_reference(name, correction, dir_pairs):
    model = form(name)
    if correction:
        a, b, c = correction
        model = model.with_params(correction_a=a, correction_b=b, correction_c=c)
    wi, wo = dir_pairs
    k64, k32, ref = kernel_and_reference(model, wi, wo)
    assert rel_err(k64, ref, 0.0) < 1e-12
    # The correction factor 1 + a u^b |sin 4 psi|^c amplifies float32 rounding (by c in
    # the leaf power, by cancellation when a < 0), so corrected models get a looser bound.
    bound = 1e-5 if not correction else 4e-5
    # float32 through eval_dirs: h = normalize(wi + wo) carries ~1e-7 / cos(theta_d) of
    # rounding, so compare away from grazing theta_d and (paper form) the cos(2 theta_h) zero.
    th, _, td, _ = geo.dirs_to_half_diff(wi, wo)
    ok = (td < np.radians(75)) & (np.cos(2 * th) > 0.1)
    assert rel_err(k32[ok], ref[ok]) < bound


@pytest.mark.parametrize("masking, choices", [("smith", {}), ("v-cavity", {"masking": "v-cavity"}),
                                              ("smith", {"masking": "smith"})])
def test_a_fits_program_leaves_out_the_masking_not_chosen(masking, choices, dir_pairs):
    """A fit builds its program from its parameters' choices (a choice absent from them is the
    model's default, as in the models it packs), and leaves out the other masking."""
    from kescl.cl.evaluate import DirectionEvaluator

    model = example_model("kes-microfacet").with_params(masking=masking, correction_a=1.0)
    wi, wo = dir_pairs
    got = DirectionEvaluator(type(model), wi, wo, choices=choices)(model.pack())
    assert rel_err(got, model.reference(wi, wo), 0.0) < 1e-12


@pytest.mark.parametrize("name", FORMS)
def test_float32_tabulation_matches_reference(name, rng):
    """The table path gets the exact half vector, so the 1e-5 bound holds on every cell."""
    assert table_rel_err(form(name), rng) < 1e-5


@pytest.mark.parametrize("name", FORMS)
def test_adversarial_directions_are_finite_and_zero_below_horizon(name):
    model = form(name).with_params(correction_a=4.0, correction_b=0.9, correction_c=50.0)
    wi, wo = adversarial_pairs()
    k64, k32, ref = kernel_and_reference(model, wi, wo)
    for f in (k64, k32, ref):
        assert np.all(np.isfinite(f)) and np.all(f >= 0)
    below = (wi[:, 2] <= 0) | (wo[:, 2] <= 0)
    assert below.any() and np.all(k32[below] == 0) and np.all(ref[below] == 0)
    # near-horizon pairs (cos theta ~ 1e-5) lose a few digits in either implementation
    np.testing.assert_allclose(k64, ref, rtol=1e-9, atol=1e-300)


@pytest.mark.parametrize("name", FORMS)
def test_reciprocity(name, dir_pairs):
    model = form(name).with_params(correction_a=1.0)
    wi, wo = dir_pairs
    np.testing.assert_allclose(model.reference(wi, wo), model.reference(wo, wi), rtol=1e-12)
    np.testing.assert_allclose(evaluate(model, wi, wo), evaluate(model, wo, wi), rtol=1e-12)


def test_microfacet_ndf_is_normalised():
    model = example_model("kes-microfacet")
    cv = model.curves
    # an independent, finer quadrature than the one that made Z
    th = (np.arange(4096) + 0.5) * (0.5 * np.pi / 4096)
    ps = (np.arange(256) + 0.5) * (2 * np.pi / 256)
    T, P = np.meshgrid(th, ps, indexing="ij")
    rho = cv.rho_at(T, np.sin(T) * np.cos(P), np.sin(T) * np.sin(P))
    integral = np.sum(rho / model.z * np.cos(T) * np.sin(T)) * (0.5 * np.pi / 4096) * (2 * np.pi / 256)
    assert integral == pytest.approx(1.0, rel=1e-4)


def masking_furnace(model, theta_i, phi_i, n_theta=512, n_phi=1024):
    """Integral of D(h) G(wi, wo) / (4 cos i cos o) cos o over wo: the microfacet part of the
    albedo without Fresnel, which a normalised NDF with valid masking keeps <= 1 (the model's
    masking: V-cavity, or Smith from the model's table)."""
    to = (np.arange(n_theta) + 0.5) * (0.5 * np.pi / n_theta)
    po = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    T, P = np.meshgrid(to, po, indexing="ij")
    wo = geo.sph_to_vec(T, P).reshape(-1, 3)
    wi = np.broadcast_to(geo.sph_to_vec(theta_i, phi_i), wo.shape)
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    D = model._rho(h) / model.z
    cd = np.sum(wi * h, axis=1)
    if model.params["masking"] == "smith":
        bi, bo = bilinear_backfacing(model.backfacing, wi), bilinear_backfacing(model.backfacing, wo)
        G = 1.0 / (1.0 + bi / wi[:, 2] + bo / wo[:, 2])
    else:
        G = np.minimum(1.0, 2 * h[:, 2] * np.minimum(wi[:, 2], wo[:, 2]) / cd)
    w = (np.cos(T) * np.sin(T)).ravel() * (0.5 * np.pi / n_theta) * (2 * np.pi / n_phi)
    return float(np.sum(D * G / (4 * wi[:, 2] * wo[:, 2]) * w))  # w holds cos(theta_o)


@pytest.mark.parametrize("masking", MASKING)
@pytest.mark.parametrize("theta_i_deg", [0, 30, 60, 80, 89])
@pytest.mark.parametrize("phi_i_deg", [0, 45, 90])
def test_microfacet_albedo_at_most_one(theta_i_deg, phi_i_deg, masking):
    model = example_model("kes-microfacet").with_params(diffuse=0.0, specular=1.0, masking=masking)
    ti, pi_ = np.radians(theta_i_deg), np.radians(phi_i_deg)
    # the wo-space midpoint rule converges slowly at grazing incidence (89 deg: 1.005 at
    # 512 x 1024, 0.993 at 1024 x 2048, 0.991 by the half-vector rule of kescl.energy)
    fine = theta_i_deg >= 80
    furnace = masking_furnace(model, ti, pi_, *((1024, 2048) if fine else (512, 1024)))
    assert furnace <= 1.0 + 3e-3  # quadrature error at grazing incidence
    # little is lost: only what reflects below the horizon or is masked (Smith masks more
    # at grazing: 0.885 at 80 degrees on the satin)
    assert furnace > (0.9 if masking == "v-cavity" or theta_i_deg < 80 else 0.8)
    albedo = directional_albedo(model, ti, pi_)
    assert np.all(albedo <= furnace) and np.all(albedo > 0.02)
    # with the diffuse term: rho_d + rho_s <= 1 keeps the total <= 1
    full = directional_albedo(model.with_params(diffuse=0.4, specular=0.6), ti, pi_)
    assert np.all(full <= 1.0)


def test_smith_masks_more_than_v_cavity_at_grazing_and_the_same_near_the_normal():
    """At grazing it hides facets that V-cavity leaves lit (the satin's
    maximum albedo 0.48 against 0.61), near normal incidence the two nearly agree."""
    smith = example_model("kes-microfacet")
    assert smith.params["masking"] == "smith"  # the default (formats/model.md says why)
    vcav = smith.with_params(masking="v-cavity")
    assert vcav.to_dict()["params"]["masking"] == "v-cavity" and "masking" not in smith.to_dict()["params"]
    grazing = geo.sph_to_vec(np.radians(85.0), 0.3)[None, :]
    out = geo.sph_to_vec(np.radians(80.0), 0.3 + np.pi)[None, :]
    assert smith.reference(grazing, out)[0, 0] < 0.9 * vcav.reference(grazing, out)[0, 0]
    normal, near = geo.sph_to_vec(0.1, 0.0)[None, :], geo.sph_to_vec(0.12, np.pi)[None, :]
    assert smith.reference(normal, near)[0, 0] == pytest.approx(vcav.reference(normal, near)[0, 0],
                                                                 rel=1e-3)
    # a V-cavity model has no table to compute, and its packed table is all zeros
    assert not vcav.pack()[-len(vcav.backfacing.ravel()):].any()


def test_a_version_1_file_that_names_no_masking_still_means_v_cavity(tmp_path):
    """Version 1 files were written when V-cavity was the default and left it out: they read
    as they were written; a version 2 file that leaves it out is Smith, and saving names a
    masking other than the default, so nothing written changes meaning."""
    from kescl.models import load_model, save_model
    params = example_model("kes-microfacet").to_dict()["params"]
    assert "masking" not in params
    for version, masking in ((1, "v-cavity"), (2, "smith")):
        path = tmp_path / f"v{version}.json"
        path.write_text(json.dumps({"format": "kescl-model", "version": version,
                                    "model": "kes-microfacet", "params": params}))
        model = load_model(path)
        assert model.params["masking"] == masking
        save_model(tmp_path / f"v{version}-saved.json", model)
        saved = json.loads((tmp_path / f"v{version}-saved.json").read_text())
        assert saved["version"] == 2 and load_model(tmp_path / f"v{version}-saved.json").params["masking"] == masking
        assert ("masking" in saved["params"]) == (masking == "v-cavity")
    explicit = {**params, "masking": "smith"}
    path.write_text(json.dumps({"version": 1, "model": "kes-microfacet", "params": explicit}))
    assert load_model(path).params["masking"] == "smith"  # a choice written out is kept
    path.write_text(json.dumps({"version": 3, "model": "kes-microfacet", "params": params}))
    with pytest.raises(KesclError, match="version 3 is not supported .*reads versions 1, 2"):
        load_model(path)


def test_masking_is_a_choice_refused_in_one_sentence():
    params = example_model("kes-microfacet").to_dict()["params"]
    for bad in ("ggx", 1.0, None):
        # a model file: the JSON schema's enum
        with pytest.raises(KesclError, match='masking\': must be one of "smith", "v-cavity"'):
            model_from_dict({"model": "kes-microfacet", "params": {**params, "masking": bad}})
        # a model built in Python: the schema's own check
        with pytest.raises(KesclError, match="'masking' of model 'kes-microfacet' must be one of "
                                             "'smith', 'v-cavity', got"):
            type(example_model("kes-microfacet"))({**params, "masking": bad})
    model = model_from_dict({"model": "kes-microfacet", "params": {**params, "masking": "v-cavity"}})
    assert model.to_dict()["params"]["masking"] == "v-cavity"
    from kescl.info import parameter_rows
    assert ("masking", "v-cavity") == parameter_rows(model)[-1][:2]


def test_microfacet_refuses_energy_gain():
    params = {**example_model("kes-microfacet").to_dict()["params"], "diffuse": 0.6, "specular": 0.6}
    with pytest.raises(KesclError, match="diffuse \\+ specular <= 1"):
        model_from_dict({"model": "kes-microfacet", "params": params})


curve = st.lists(st.floats(1e-4, 1e3), min_size=8, max_size=8)


@settings(max_examples=40, deadline=None)
@given(curve, curve, curve, curve, st.floats(1.0, 10.0))
def test_pole_rule_keeps_every_value_finite_positive_and_capped(r0, r45, r90, r135, cap):
    """Strongly anisotropic random curves: (1) reaches zero between orientations often."""
    params = {"theta_h_step_deg": 5.0, "rho_0": r0, "rho_45": r45, "rho_90": r90, "rho_135": r135,
              "specular": 1.0, "pole_cap": cap}
    model = model_from_dict({"model": "kes", "params": params})
    rng = np.random.default_rng(0)
    wi, wo = random_hemisphere(rng, 4000), random_hemisphere(rng, 4000)
    th, ph, _, _ = geo.dirs_to_half_diff(wi, wo)
    rho = model.curves.rho_at(th, np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph))
    assert np.all(np.isfinite(rho)) and np.all(rho > 0)
    # the floor is 1 / (cap x the largest of the four interpolated curves) at that theta_h
    e = model.curves.reciprocals(th)
    assert np.all(rho <= cap / e.min(axis=0) * (1 + 1e-12))
    for f in kernel_and_reference(model, wi, wo):
        assert np.all(np.isfinite(f)) and np.all(f >= 0)


def test_poles_are_reported():
    # (1) has a pole when G < -2 sqrt(c0 c90): a dim weft (rho_0 = 0.01) beside bright
    # bias and warp gives G = 4 - 101 = -97 < -20 at the first node only.
    params = {"theta_h_step_deg": 5.0, "rho_0": [0.01, 1.0], "rho_45": [1.0, 1.0],
              "rho_90": [1.0, 1.0], "rho_135": [1.0, 1.0]}
    model = model_from_dict({"model": "kes", "params": params})
    assert list(model.poles()) == [0.0]
    assert len(example_model("kes").poles()) == 0


def test_bad_curves_are_refused():
    base = example_model("kes").to_dict()["params"]
    with pytest.raises(KesclError, match="one value per theta_h node"):
        model_from_dict({"model": "kes", "params": {**base, "rho_45": base["rho_45"][:-1]}})
    with pytest.raises(KesclError, match="NaN or Inf"):
        model_from_dict({"model": "kes", "params": {**base, "rho_0": [float("nan")] * 15}})
    with pytest.raises(KesclError, match="within"):
        model_from_dict({"model": "kes", "params": {**base, "rho_0": [0.0] * 15}})
    with pytest.raises(KesclError, match="beyond theta_h = 90"):
        model_from_dict({"model": "kes", "params": {**base, "theta_h_step_deg": 7.0}})


def test_tail_decays_past_the_last_node():
    model = example_model("kes")
    cv = model.curves
    th = np.radians(np.array([42.0, 50.0, 60.0, 80.0]))
    rho = cv.rho_at(th, np.sin(th), np.zeros_like(th))
    assert np.all(np.diff(rho) < 0)
    assert rho[-1] < rho[0] * np.exp(-cv.k_tail * np.radians(37.0)) * 1.01
