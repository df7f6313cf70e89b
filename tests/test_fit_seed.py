"""Seed mode: orientations from geometry, the four KES curves from specular-plane samples."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from kescl.capture.file import import_csv
from kescl.errors import KesclError
from kescl.fit import fit_model, fitter
from kescl.fit.seed import nearest_orientation, orientation_of, seed_curves, specular_curves
from kescl.models.kes import CURVE_NAMES, DEFAULT_MASKING
from kescl.presets import example_model
from test_fit_common import FULL_REDUCED_POSES, SPECULAR_POSES, fabric_capture, model_capture

pytest.importorskip("pyopencl")


def _common_node0(model, **changes):
    """The model with one value at theta_h = 0 for all four curves (isotropic there, as a fabric is)."""
    at0 = float(np.mean([model.params[n][0] for n in CURVE_NAMES]))
    curves = {n: [at0, *model.params[n][1:]] for n in CURVE_NAMES}
    return model.with_params(**curves, **changes)


def _kes_truth():
    """The example satin in the paper form with rho_d = 0, rho_s = 1: it returns its curves at the poses."""
    return _common_node0(example_model("kes"), diffuse=[0.0] * 3, specular=[1.0] * 3, correction_a=0.0)


def test_orientation_of_the_specular_plan():
    cap = fabric_capture(SPECULAR_POSES)
    psi = orientation_of(cap)
    labels = nearest_orientation(psi)
    for want in (0, 45, 90, 135):
        assert np.sum(labels == want) == 29
    np.testing.assert_allclose(psi, labels, atol=1e-9)   # the plan's poses are exact


def _assert_curves_match(curves, truth):
    for name in CURVE_NAMES:
        np.testing.assert_allclose(curves[name], truth.params[name], rtol=1e-9)


def test_curves_are_the_measured_values():
    truth = _kes_truth()
    curves = specular_curves(model_capture(truth, SPECULAR_POSES))
    assert curves["theta_h_step_deg"] == 3.0
    _assert_curves_match(curves, truth)


def test_two_sides_are_averaged():
    """Different noise on the two sides of the mirror direction: the curve value is their mean."""
    truth = _kes_truth()
    cap = model_capture(truth, SPECULAR_POSES)
    side = SPECULAR_POSES[:, 0] > 45.0            # theta_i > 45: one side of the mirror direction
    cap.value[side] *= 1.02
    cap.value[~side & (SPECULAR_POSES[:, 0] < 45.0)] *= 0.98
    curves = specular_curves(cap)
    np.testing.assert_allclose(curves["rho_90"][1:], truth.params["rho_90"][1:], rtol=1e-9)


def test_csv_import_without_metadata_gives_the_same_curves(tmp_path):
    """Orientation comes from geometry: shuffled rows, azimuths shifted by 360 and light and camera
    swapped (reciprocity) in a CSV with no plan."""
    truth = _kes_truth()
    cap = model_capture(truth, SPECULAR_POSES)
    rng = np.random.default_rng(1)
    rows = []
    for k in rng.permutation(cap.n):
        ti, pi, to, po = cap.theta_i[k], cap.phi_i[k], cap.theta_o[k], cap.phi_o[k]
        if k % 2:
            ti, pi, to, po = to, po - 360.0, ti, pi
        rows.append([ti, pi, to, po, *cap.value[k]])
    path = tmp_path / "spec.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["theta_i", "phi_i", "theta_o", "phi_o", "r", "g", "b"])
        w.writerows(rows)
    imported = import_csv(path, tmp_path / "spec.capture")
    assert "plan" not in imported.meta
    _assert_curves_match(specular_curves(imported), truth)


def test_missing_orientation_is_refused_by_name():
    keep = SPECULAR_POSES[:, 1] != 135.0
    cap = fabric_capture(SPECULAR_POSES[keep])
    with pytest.raises(KesclError, match=r"135 degrees.*needs all four"):
        specular_curves(cap)
    with pytest.raises(KesclError, match="135 degrees"):
        fit_model([cap], "kes", progress=False)


def test_full_plan_alone_lacks_the_135_orientation():
    with pytest.raises(KesclError, match="135 degrees"):
        specular_curves(fabric_capture(FULL_REDUCED_POSES))


def test_non_uniform_nodes_are_resampled_to_a_uniform_grid():
    truth = _kes_truth()
    drop = (SPECULAR_POSES[:, 1] == 45.0) & np.isin(np.abs(SPECULAR_POSES[:, 0] - 45.0), [9.0, 21.0])
    cap = model_capture(truth, SPECULAR_POSES[~drop])
    params, report = seed_curves(cap)
    assert report["resampled"] and report["nodes"] == 15 and params["theta_h_step_deg"] == 3.0
    got, want = np.asarray(params["rho_45"]), np.asarray(truth.params["rho_45"])
    kept = np.ones(15, bool)
    kept[[3, 7]] = False
    np.testing.assert_allclose(got[kept], want[kept], rtol=1e-9)     # measured nodes untouched
    inv = 1.0 / want                                                  # dropped: linear in 1/rho
    np.testing.assert_allclose(1.0 / got[3], 0.5 * (inv[2] + inv[4]), rtol=1e-9)
    model = example_model("kes").with_params(**params)               # the kes model accepts them
    assert len(model.params["rho_45"]) == 15


def test_smoothing_reduces_noise_on_smooth_lobes():
    """A broad GGX lobe: one pass cuts 3 % noise. (On the virtual satin's sharp 3-degree features the
    filter's blur costs more than the noise it removes: smoothing is off unless asked for.)"""
    lobe = example_model("ggx-aniso").with_params(alpha_x=0.35, alpha_y=0.5)
    clean = specular_curves(model_capture(lobe, SPECULAR_POSES))
    noisy = model_capture(lobe, SPECULAR_POSES, noise=0.03, seed=4)
    raw = specular_curves(noisy)
    smooth = specular_curves(noisy, smooth=1)
    err = lambda c: np.sqrt(np.mean([np.mean(np.log(np.asarray(c[n]) / clean[n]) ** 2)
                                     for n in CURVE_NAMES]))
    assert err(raw) > 0.005
    assert err(smooth) < 0.8 * err(raw)


@pytest.mark.parametrize("masking", ["v-cavity", "smith"])
def test_microfacet_seed_fit_reproduces_its_own_specular_plane(masking):
    """Data from a dark kes-microfacet model: seed curves + fitted scale give back the measurements.

    Smith's factor follows the curves (a fixed point): with the flat curves' factor alone the
    relative error was 0.136, now 5.7e-5. (A bright diffuse floor read as microfacets can exceed
    the energy bound; see kescl.fit.seed.)"""
    truth = _common_node0(example_model("kes-microfacet"), correction_a=0.0, diffuse=[0.02, 0.017, 0.015],
                          masking=masking)
    cap = model_capture(truth, SPECULAR_POSES)
    # One local start keeps it short.
    model, prov = fit_model([cap], "kes-microfacet", optimizer="LN_BOBYQA", starts=1, progress=False,
                            fix={"masking": masking})
    assert model.params["masking"] == masking
    assert set(prov["fit"]["held"]) == {"eta", "correction_a", "correction_b", "correction_c"}
    assert prov["fit"]["error"]["rel_err"] < 0.02
    total = np.asarray(model.params["diffuse"]) + np.asarray(model.params["specular"])
    assert np.all(total <= 1.0 + 1e-12)


# --- the diffuse comes out of the curves; dark readings; the four-leaf correction -------------

def _leaf_truth(diffuse):
    """The example satin, paper form, with the seed's fitted correction a = 4, b = 0.9, c = 50."""
    return _common_node0(example_model("kes"), diffuse=diffuse, specular=[1.0] * 3, correction_a=4.0,
                         correction_b=0.9, correction_c=50.0)


LEAF = ("correction_a", "correction_b", "correction_c")
COLOURED = [0.3, 0.04, 0.05]


def test_seed_curves_leave_the_diffuse_out_noise_free():
    """Without separation the curves kept the floor and a, b, c came out 4.14, 0.99, 52.6 (noise-free)."""
    truth = _leaf_truth(COLOURED)
    spec, full = model_capture(truth, SPECULAR_POSES), model_capture(truth, FULL_REDUCED_POSES)
    model, prov = fit_model([spec, full], "kes", progress=False)
    for key in LEAF:
        assert model.params[key] == pytest.approx(truth.params[key], rel=1e-3), key
    np.testing.assert_allclose(model.params["diffuse"], COLOURED, rtol=2e-3)
    for name in CURVE_NAMES:     # the curves are the specular part alone (to the diffuse's 1e-4 tolerance / pi)
        np.testing.assert_allclose(model.params[name], truth.params[name], rtol=2e-3, atol=1e-4)
    assert prov["fit"]["seed_curves"]["diffuse_removed"] == pytest.approx(np.mean(COLOURED), rel=2e-3)


def test_seed_mode_recovers_the_four_leaf_correction_within_1_percent_at_1_percent_noise():
    """1 % noise on both captures. The estimate is noise-limited, not biased: over noise seeds 10..17
    (fit seeds 0..7) a stayed within 0.6 %, c within 0.5 %, b came out -1.39, -0.29, +0.16, +0.08,
    +1.01, -0.93, -0.81, +0.72 % (two draws of eight outside 1 %), as without any diffuse on the same
    draws (b 0.889 and 0.911 at the extremes); this is draw 13/23 (fit seed 3). The spread is the
    specular plane's noise, which seed mode takes into the curves as measured (the next two tests:
    a noise-free plane gives a, b, c within 0.5 %, four repeats of it within 1 %). At draw 10/20 the
    loss at the fit, 5.394e-6, was below the loss at the true parameters, 5.518e-6: the optimum
    itself lies there."""
    truth = _leaf_truth(COLOURED)
    spec = model_capture(truth, SPECULAR_POSES, noise=0.01, seed=13)
    full = model_capture(truth, FULL_REDUCED_POSES, noise=0.01, seed=23)
    model, prov = fit_model([spec, full], "kes", seed=3, progress=False)
    for key in LEAF:
        assert model.params[key] == pytest.approx(truth.params[key], rel=0.01), key
    np.testing.assert_allclose(model.params["diffuse"], COLOURED, rtol=0.02)


def test_a_first_round_started_at_the_top_is_known_by_its_flag_not_by_two_reads_of_the_top():
    """Where the first round, started at the plane's top, fits more diffuse than that, the diffuse is
    held there (formats/losses.md). The top read again after the round comes, with Smith's factor,
    from another fixed point of curves and factor and differs in the last digits: comparing the two
    decided between holding and halving, and on a 33,540-sample satin capture the two branches
    ended 3.7x apart in loss, by rounding alone. The round says it started at the top."""
    from kescl.fit.fitter import _next_diffuse

    top = 0.015593126359980822
    first = {"curves_built_at_diffuse": top, "fitted_diffuse": 0.0326, "loss": 8.8e-4, "at_top": True}
    for reread in (top * (1.0 - 4e-16), top, top * (1.0 + 4e-16), top * (1.0 + 1e-6)):
        assert _next_diffuse([first], reread) is None
    # a first round that wanted less diffuse steps down, wherever the top is read
    assert 0.0 < _next_diffuse([{**first, "fitted_diffuse": 0.004}], top * (1.0 + 1e-6)) < top


@pytest.mark.parametrize("masking", ["smith", "v-cavity"])
def test_the_fit_chooses_the_masking_where_theta_d_spreads_and_recovers_the_four_leaf(masking):
    """A kes-microfacet truth with a = 4, b = 0.9, c = 50 and a dark diffuse, noise-free, specular
    plus reduced full plan: the fit tries both maskings (each with its own seed factor, Smith's
    from the curves) and keeps the lower loss. Measured: Smith truth, losses 1.07e-9 (smith) vs
    2.53e-5, a, b, c = 3.992, 0.8978, 49.76; V-cavity truth, 1.20e-8 (v-cavity) vs 1.54e-5, 4.016,
    0.9063, 50.54 (unchanged by this fixed point). With the flat curves' factor for Smith the two losses had differed by 0.3 %
    and a Smith truth came out V-cavity."""
    truth = _common_node0(example_model("kes-microfacet"), diffuse=[0.02, 0.017, 0.015], correction_a=4.0,
                          correction_b=0.9, correction_c=50.0, masking=masking)
    spec, full = model_capture(truth, SPECULAR_POSES), model_capture(truth, FULL_REDUCED_POSES)
    model, prov = fit_model([spec, full], "kes-microfacet", progress=False)
    assert model.params["masking"] == masking
    tried = {c["masking"]: c["loss"] for c in prov["fit"]["choices"]}
    assert set(tried) == {"smith", "v-cavity"} and prov["fit"]["loss"]["value"] == min(tried.values())
    assert "masking" not in prov["fit"]["held"]
    assert prov["fit"]["error"]["rel_err"] < 0.02
    if masking == "smith":   # V-cavity's c (50.54) is the seed's as it was before the fixed point
        for key in LEAF:
            assert model.params[key] == pytest.approx(truth.params[key], rel=0.01), key


def _plus_capture(masking):
    """A kes-microfacet truth with the four-leaf correction and a dark diffuse on the 200
    specular-plus poses, 1 % noise."""
    from kescl.capture.plans import load_plan

    truth = _common_node0(example_model("kes-microfacet"), diffuse=[0.02, 0.017, 0.015], correction_a=4.0,
                          correction_b=0.9, correction_c=50.0, masking=masking)
    return model_capture(truth, np.array(load_plan("specular-plus").poses), noise=0.01, seed=5)


# the diffuse, specular and correction held at the truth's (one build of the curves per masking,
# so the test takes seconds): eta is fitted, and each masking's fit is refitted per fold
PLUS_FIX = {"diffuse": [0.02, 0.017, 0.015], "specular": example_model("kes-microfacet").params["specular"],
            "correction_a": 4.0, "correction_b": 0.9, "correction_c": 50.0}


@pytest.mark.parametrize("masking", ["smith", "v-cavity"])
def test_on_a_small_capture_the_masking_goes_by_cross_validation_off_the_plane(masking):
    """200 samples: each masking's fit is refitted without each of 5 folds of the 84 samples off
    the specular plane and scored on it; the lower cross-validated loss is kept, and the
    provenance says so and lists both losses."""
    model, prov = fit_model([_plus_capture(masking)], "kes-microfacet", optimizer="LN_BOBYQA", starts=1,
                            fix=PLUS_FIX, progress=False)
    fit = prov["fit"]
    assert fit["choice_rule"] == (f"the lowest {fitter.CV_FOLDS}-fold cross-validated loss over the 84 "
                                  f"samples off the specular plane (the curves' samples stay in every fold)")
    cv = {c["masking"]: c["cv_loss"] for c in fit["choices"]}
    assert set(cv) == {"smith", "v-cavity"} and model.params["masking"] == masking == min(cv, key=cv.get)
    # a fold's loss is on samples its refit did not see: above the fit's own on all samples
    assert all(c["cv_loss"] > c["loss"] for c in fit["choices"])


def test_on_a_large_capture_the_masking_goes_by_the_training_loss(monkeypatch):
    """Above CV_MAX_SAMPLES the lowest training loss decides, no fold is refitted, and the
    provenance says why."""
    monkeypatch.setattr(fitter, "CV_MAX_SAMPLES", 199)
    model, prov = fit_model([_plus_capture("smith")], "kes-microfacet", optimizer="LN_BOBYQA", starts=1,
                            fix=PLUS_FIX, progress=False)
    fit = prov["fit"]
    assert fit["choice_rule"] == ("the lowest training loss (200 samples, more than the 199 "
                                  "cross-validation applies to)")
    loss = {c["masking"]: c["loss"] for c in fit["choices"]}
    assert not any("cv_loss" in c for c in fit["choices"])
    assert model.params["masking"] == min(loss, key=loss.get) and fit["loss"]["value"] == min(loss.values())


def test_on_the_specular_plane_alone_the_default_masking_holds_and_is_reported():
    """theta_d = 45 degrees for every sample cannot tell the maskings apart: neither is tried."""
    truth = _common_node0(example_model("kes-microfacet"), correction_a=0.0, diffuse=[0.02, 0.017, 0.015],
                          masking="smith")
    model, prov = fit_model([model_capture(truth, SPECULAR_POSES)], "kes-microfacet", optimizer="LN_BOBYQA",
                            starts=1, progress=False)
    assert model.params["masking"] == DEFAULT_MASKING
    assert "masking" in prov["fit"]["held"] and "choices" not in prov["fit"]


def test_on_the_specular_plane_a_budget_capped_specular_raises_the_held_fresnel_index():
    """A kes-microfacet truth at eta = 2.5 with diffuse + specular = 1: held at 1.57 the index would
    leave the specular capped by the budget and the peak low. The fit frees eta, then takes the
    smallest eta at which the specular fits the budget, says so under held, and reproduces the
    plane; with eta held at 1.57, or 3 % below the one chosen, the loss is higher. (The plane
    cannot split the diffuse from the curves' tails, so the diffuse, and with it that smallest
    eta, need not be the truth's: measured 0.048 mean and 2.41.)"""
    diffuse = np.array([0.02, 0.017, 0.015])
    truth = _common_node0(example_model("kes-microfacet"), correction_a=0.0, diffuse=diffuse.tolist(),
                          specular=(1.0 - diffuse).tolist(), eta=2.5, masking="smith")
    caps = [model_capture(truth, SPECULAR_POSES)]
    fit_it = lambda **fix: fit_model(caps, "kes-microfacet", optimizer="LN_BOBYQA", starts=1,  # noqa: E731
                                     progress=False, fix=fix or None)
    model, prov = fit_it()
    fit = prov["fit"]
    eta = model.params["eta"]
    assert fit["held"]["eta"].startswith(f"raised from 1.57 to {eta:.6g}, the smallest value at which the "
                                         f"specular fits the energy budget")
    assert fit["raised"]["eta"]["start"] == 1.57 and fit["raised"]["eta"]["value"] == eta
    assert fit["raised"]["eta"]["loss_freed"] < fit["raised"]["eta"]["loss_capped"]
    assert eta > 1.6
    used = np.asarray(model.params["diffuse"]) + np.asarray(model.params["specular"])
    assert np.all(used <= 1.0) and used.max() == pytest.approx(1.0, abs=1e-6)
    assert fit["error"]["rel_err"] < 0.01
    for lower in (1.57, 0.97 * eta):
        _, held = fit_it(eta=lower)
        assert held["fit"]["loss"]["value"] > 10.0 * fit["loss"]["value"], lower


def test_on_the_specular_plane_an_uncapped_specular_leaves_the_fresnel_index_held():
    """A truth at eta = 2 with a fifth of the budget in the specular: at 1.57 the specular needs
    about twice that, within the budget, so eta stays at its start."""
    truth = _common_node0(example_model("kes-microfacet"), correction_a=0.0, diffuse=[0.02, 0.017, 0.015],
                          specular=[0.2] * 3, eta=2.0, masking="smith")
    model, prov = fit_model([model_capture(truth, SPECULAR_POSES)], "kes-microfacet", optimizer="LN_BOBYQA",
                            starts=1, progress=False)
    assert model.params["eta"] == 1.57
    assert prov["fit"]["held"]["eta"].startswith("the samples' theta_d span less than 5 degrees")
    assert "raised" not in prov["fit"]
    assert prov["fit"]["error"]["rel_err"] < 0.01


def _tilted_leaf_share(cap):
    """The share of a capture's tilted samples (theta_h > 1 degree) with 0.1 <= |sin 4 psi| <= 0.9."""
    from kescl.fit.samples import pool
    from kescl.fit.seed import sample_angles

    s = pool([cap])
    ang = sample_angles(s.wi, s.wo)
    tilted = ang["theta_h"] > 1.0
    sin4 = np.abs(np.sin(np.radians(4.0 * ang["psi"][tilted])))
    return float(np.mean((sin4 >= 0.1) & (sin4 <= 0.9)))


def test_the_leaf_sharpness_is_held_where_few_samples_lie_between_the_leafs_zeros_and_peaks():
    """On the specular-plus plan most leaf-informing poses sit at |sin 4 psi| = 1, where |sin 4 psi|^c
    is 1 for every c: c is held at its start (a and b are fitted) and the provenance says why. The
    reduced full plan spreads over the leaf and fits c; --free correction_c overrides the hold."""
    plus = _plus_capture("smith")
    assert _tilted_leaf_share(plus) < fitter.LEAF_SHAPE_MIN_SHARE
    p = fitter.prepare_fit([plus], "kes-microfacet")
    assert set(p.held) == {"correction_c"} and {"correction_a", "correction_b"} <= set(p.free)
    assert p.held["correction_c"].startswith(f"{_tilted_leaf_share(plus):.0%} of the tilted samples have "
                                             f"|sin 4 psi| between 0.1 and 0.9")
    assert "correction_c" in fitter.prepare_fit([plus], "kes-microfacet", free=("correction_c",)).free
    truth = _leaf_truth(COLOURED)
    full = [model_capture(truth, SPECULAR_POSES), model_capture(truth, FULL_REDUCED_POSES)]
    assert _tilted_leaf_share(full[1]) > fitter.LEAF_SHAPE_MIN_SHARE
    p = fitter.prepare_fit(full, "kes")
    assert "correction_c" in p.free and "correction_c" not in p.held


def test_a_held_leaf_sharpness_stays_at_its_start_in_the_fitted_model():
    """The specular-plus capture fitted (the diffuse and specular fixed, so it takes seconds): c is the
    schema's default in the model file, a and b moved, and c is not among the fitted parameters."""
    fix = {"diffuse": PLUS_FIX["diffuse"], "specular": PLUS_FIX["specular"]}
    model, prov = fit_model([_plus_capture("smith")], "kes-microfacet", optimizer="LN_BOBYQA", starts=1,
                            fix=fix, progress=False)
    start = {q.name: q.default for q in model.schema}
    assert model.params["correction_c"] == start["correction_c"] and "correction_c" in prov["fit"]["held"]
    assert not any(f.startswith("correction_c") for f in prov["fit"]["free"])
    assert model.params["correction_a"] != start["correction_a"]
    assert model.params["correction_b"] != start["correction_b"]


@pytest.mark.parametrize("draw", [10, 14])
def test_the_four_leaf_spread_at_1_percent_noise_is_the_specular_planes(draw):
    """The same fit with the specular plane noise-free and 1 % noise on the full capture alone: a, b, c
    within 0.5 %. Draws 10 and 14 are the two of eight where b strays most with both captures noisy
    (-1.4 % and +1.0 %): seed mode takes the curves as measured, and b follows their noise (with the
    full capture noise-free instead, b came out -1.3 % and +1.0 %)."""
    truth = _leaf_truth(COLOURED)
    spec = model_capture(truth, SPECULAR_POSES)
    full = model_capture(truth, FULL_REDUCED_POSES, noise=0.01, seed=draw + 10)
    model, _ = fit_model([spec, full], "kes", seed=draw - 10, progress=False)
    for key in LEAF:
        assert model.params[key] == pytest.approx(truth.params[key], rel=0.005), key
    np.testing.assert_allclose(model.params["diffuse"], COLOURED, rtol=0.01)


@pytest.mark.parametrize("draw", [10, 14, 15, 16])
def test_four_leaf_within_1_percent_at_1_percent_noise_with_the_plane_measured_four_times(draw):
    """The four draws of eight where b strays most from one specular capture (-1.4 %, +1.0 %, -0.9 %,
    -0.8 %): with the plane measured four times (Step 1 averages repeats, halving the curves' noise)
    a, b, c come within 1 % (over all eight draws within 0.55 %)."""
    truth = _leaf_truth(COLOURED)
    specs = [model_capture(truth, SPECULAR_POSES, noise=0.01, seed=draw + 100 * r) for r in range(4)]
    full = model_capture(truth, FULL_REDUCED_POSES, noise=0.01, seed=draw + 10)
    model, _ = fit_model([*specs, full], "kes", seed=draw - 10, progress=False)
    for key in LEAF:
        assert model.params[key] == pytest.approx(truth.params[key], rel=0.01), key
    np.testing.assert_allclose(model.params["diffuse"], COLOURED, rtol=0.02)


def test_zero_readings_fit_and_are_reported(tmp_path):
    """The two dark rows of a CSV capture at psi = 90, theta_h = 30 (both sides of the mirror)."""
    cap = fabric_capture(SPECULAR_POSES, noise=0.005, seed=2)
    dark = np.isin([tuple(p) for p in SPECULAR_POSES.tolist()], [(75.0, 90.0, 15.0, 270.0),
                                                                  (15.0, 90.0, 75.0, 270.0)]).all(axis=1)
    assert dark.sum() == 2
    cap.value[dark] = 0.0
    for name in ("kes", "kes-microfacet"):
        model, prov = fit_model([cap], name, optimizer="LN_BOBYQA", starts=1, progress=False)
        report = prov["fit"]["seed_curves"]
        assert report["dark_readings"] == 2 and report["floored_nodes"] == {"rho_90": [30.0]}
        lo = {p.name: p for p in model.schema}["rho_90"].lo
        assert min(model.params["rho_90"]) >= lo                      # inside the schema
        if name == "kes":                                             # (kes-microfacet rescales its curves)
            assert min(model.params["rho_90"]) == lo


def test_isotropic_capture_fits_a_four_leaf_amplitude_within_noise_of_zero(dir_pairs):
    """An isotropic satin (the four curves equal, no correction) at 1 % noise: the fitted correction
    changes the model nowhere on the hemisphere by more than a few noise widths. (On an isotropic GGX
    lobe, which the paper form does not share, the fit took a = -0.48 with b = 0, u^0 = 1: the
    correction then absorbs form error, not noise.)"""
    base = example_model("kes")
    iso = base.with_params(**{n: base.params["rho_0"] for n in CURVE_NAMES}, diffuse=[0.05] * 3,
                           specular=[1.0] * 3, correction_a=0.0)
    spec = model_capture(iso, SPECULAR_POSES, noise=0.01, seed=5)
    full = model_capture(iso, FULL_REDUCED_POSES, noise=0.01, seed=6)
    model, prov = fit_model([spec, full], "kes", progress=False)
    assert "correction_a" not in prov["fit"]["held"]
    wi, wo = dir_pairs
    with_leaf = model.reference(wi, wo)[:, 0]
    without = model.with_params(correction_a=0.0).reference(wi, wo)[:, 0]
    amplitude = float(np.max(np.abs(with_leaf / without - 1.0)))
    assert amplitude < 0.03, (model.params["correction_a"], model.params["correction_b"], amplitude)

