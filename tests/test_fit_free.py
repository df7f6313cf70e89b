"""Free mode: parameter recovery, optimiser choices, stops, bounds, refusals, losses."""

from __future__ import annotations

import math

import nlopt
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kescl.errors import KesclError
from kescl.fit import fit_model
from kescl.fit import free as free_mode
from kescl.fit.fitter import prepare_fit
from kescl.fit.losses import LOSSES, get_loss
from kescl.fit.objective import Objective
from kescl.fit.space import ParameterSpace
from kescl.models import MODELS
from kescl.presets import example_model
from test_fit_common import FULL_REDUCED_POSES, SPECULAR_POSES, fabric_capture, model_capture

pytest.importorskip("pyopencl")

TRUTH = {
    "ggx-aniso": dict(alpha_x=0.15, alpha_y=0.35, eta=1.6, diffuse=[0.1, 0.05, 0.03], specular=[0.8, 0.7, 0.75]),
    "ward-aniso": dict(alpha_x=0.12, alpha_y=0.3, diffuse=[0.1, 0.05, 0.03], specular=[0.3, 0.25, 0.2]),
}
# Starting points far from the truth, on either side of it.
STARTS = {
    "ggx-aniso": [None, dict(alpha_x=0.6, alpha_y=0.02, eta=2.5, diffuse=[0.5] * 3, specular=[5.0] * 3)],
    "ward-aniso": [None, dict(alpha_x=0.8, alpha_y=0.01, diffuse=[0.6] * 3, specular=[2.0] * 3)],
}
HALF_PLAN = FULL_REDUCED_POSES[::2]   # 2,696 poses of the reduced full plan


@pytest.mark.parametrize("name", sorted(TRUTH))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_parameters_within_2_percent_from_1_percent_noise(name, seed):
    truth = MODELS[name](TRUTH[name])
    cap = model_capture(truth, HALF_PLAN, noise=0.01, seed=seed)
    start = STARTS[name][seed % 2]
    init = None if start is None else MODELS[name](start)
    model, prov = fit_model([cap], name, seed=seed, init=init, progress=False)
    for key, want in TRUTH[name].items():
        got = np.asarray(model.params[key])
        assert np.all(np.abs(got - want) <= 0.02 * np.abs(want)), (key, got, want)
    assert prov["fit"]["free"]                 # nothing was silently held


@pytest.mark.parametrize("spec", free_mode.optimizer_choices() + ["LN_BOBYQA"])
def test_every_optimizer_choice_fits_and_stays_in_bounds(spec):
    truth = MODELS["ggx-aniso"](TRUTH["ggx-aniso"])
    cap = model_capture(truth, HALF_PLAN[::4], noise=0.01, seed=5)
    model, prov = fit_model([cap], "ggx-aniso", optimizer=spec, starts=1, progress=False)
    assert prov["fit"]["optimizer"]["name"] == spec
    assert prov["fit"]["error"]["rel_err"] < 0.05
    for p in model.schema:
        v = np.asarray(model.params[p.name])
        assert np.all(np.isfinite(v)) and np.all(v >= p.lo) and np.all(v <= p.hi)


def test_unknown_optimizer_is_refused():
    with pytest.raises(KesclError, match="not GLOBAL\\+LOCAL"):
        free_mode.parse_optimizer("GN_ISRES+LN_BOBYQA", "ggx-aniso")


def test_forced_stop_and_roundoff_keep_the_best_point():
    """A real nlopt run stopped by force_stop, and one raising RoundoffLimited, both leave the best point."""
    space = ParameterSpace(MODELS["ward-aniso"], MODELS["ward-aniso"]().to_dict()["params"],
                           ["alpha_x", "alpha_y"], True)
    cap = model_capture(MODELS["ward-aniso"](TRUTH["ward-aniso"]), SPECULAR_POSES)
    prep = prepare_fit([cap], "ward-aniso")
    for stopper in ("force", "roundoff"):
        calls = {"n": 0}
        running: list = []

        def on_eval(obj):
            calls["n"] += 1
            if calls["n"] == 15:
                if stopper == "force":
                    running[-1].force_stop()
                else:
                    raise nlopt.RoundoffLimited("simulated")
            return calls["n"]

        obj = Objective(space, prep.samples, prep.loss, on_eval=on_eval)
        opt = free_mode._local_opt("LN_BOBYQA", space.k, obj)
        stage = {}
        free_mode._run(opt, obj, np.full(space.k, 0.5), stage, None, running)
        assert stage["result"] == ("FORCED_STOP" if stopper == "force" else "ROUNDOFF_LIMITED")
        assert obj.best_x is not None and math.isfinite(obj.best_loss)
        assert stage["evaluations"] >= 14


def test_time_budget_returns_a_valid_model():
    cap = fabric_capture(HALF_PLAN, noise=0.01)
    # (the whole fit takes ~0.34 s here now: a budget of 0.3 s could end between two stages)
    model, prov = fit_model([cap], "ggx-aniso", max_time=0.05, progress=False)
    assert prov["fit"]["wall_s"] < 3.0
    assert any(s["result"] in ("FORCED_STOP", "MAXTIME_REACHED") for s in prov["fit"]["stages"])
    assert math.isfinite(prov["fit"]["loss"]["value"])


def test_kes_microfacet_fit_respects_the_energy_bound_and_fits_eta():
    spec = fabric_capture(SPECULAR_POSES, noise=0.005, seed=1)
    full = fabric_capture(FULL_REDUCED_POSES[::16], noise=0.01, seed=2)
    # One local start keeps it short.
    model, prov = fit_model([spec, full], "kes-microfacet", optimizer="LN_BOBYQA", starts=1, progress=False)
    total = np.asarray(model.params["diffuse"]) + np.asarray(model.params["specular"])
    assert np.all(total <= 1.0 + 1e-12)
    assert "eta" in prov["fit"]["free"] and "eta" not in prov["fit"]["held"]
    assert any(label.startswith("correction_a") for label in prov["fit"]["free"])


def test_single_theta_d_holds_eta():
    cap = fabric_capture(SPECULAR_POSES)
    model, prov = fit_model([cap], "ggx-aniso", progress=False)
    assert "eta" in prov["fit"]["held"] and model.params["eta"] == MODELS["ggx-aniso"]().params["eta"]


def test_free_curves_improve_on_the_seed_curves():
    every_6 = np.abs(SPECULAR_POSES[:, 0] - 45.0) % 6.0 == 0.0      # 8 theta_h nodes: 32 curve values
    spec = fabric_capture(SPECULAR_POSES[every_6], noise=0.005, seed=1)
    full = fabric_capture(FULL_REDUCED_POSES[::16], noise=0.01, seed=2)
    _, seeded = fit_model([spec, full], "kes", progress=False)
    model, freed = fit_model([spec, full], "kes", mode="free", free_curves=True, optimizer="LN_BOBYQA",
                             starts=1, progress=False)
    assert any(label.startswith("rho_90[") for label in freed["fit"]["free"])
    assert freed["fit"]["loss"]["value"] < 0.9 * seeded["fit"]["loss"]["value"]


def test_fix_and_free_options():
    cap = model_capture(MODELS["ggx-aniso"](TRUTH["ggx-aniso"]), HALF_PLAN[::4])
    model, prov = fit_model([cap], "ggx-aniso", fix={"eta": 1.6, "diffuse": [0.1, 0.05, 0.03]},
                            progress=False)
    assert model.params["eta"] == 1.6 and prov["fit"]["fixed"] == ["diffuse", "eta"]
    assert not any(label.startswith(("eta", "diffuse")) for label in prov["fit"]["free"])
    with pytest.raises(KesclError, match="unknown parameter"):
        fit_model([cap], "ggx-aniso", fix={"alpha": 0.1}, progress=False)
    with pytest.raises(KesclError, match="seed mode"):
        fit_model([cap], "ggx-aniso", mode="seed", progress=False)


# --- refusals -------------------------------------------------------------------------

def test_nan_capture_is_refused():
    cap = fabric_capture(SPECULAR_POSES)
    cap.value[17, 1] = np.nan
    with pytest.raises(KesclError, match="sample 18.*NaN"):
        fit_model([cap], "ggx-aniso", names=["bad.capture"], progress=False)


def test_all_zero_capture_is_refused():
    cap = fabric_capture(SPECULAR_POSES)
    cap.value[:] = 0.0
    with pytest.raises(KesclError, match="bad.capture: every BRDF value is zero"):
        fit_model([cap], "ggx-aniso", names=["bad.capture"], progress=False)


def test_too_few_samples_are_refused():
    with pytest.raises(KesclError, match="fitting needs at least 8"):
        fit_model([fabric_capture(SPECULAR_POSES[:5])], "ggx-aniso", progress=False)
    # Enough samples to read, too few for the 66 free coordinates of free KES curves (60 curve nodes).
    with pytest.raises(KesclError, match="9 sample.*cannot determine 66 free coordinates"):
        fit_model([fabric_capture(SPECULAR_POSES[:9])], "kes", mode="free", free_curves=True,
                  init=example_model("kes"), progress=False)


# --- losses and the objective ----------------------------------------------------------

def test_losses_follow_their_formulas():
    rng = np.random.default_rng(0)
    m = rng.random((50, 3)) + 0.01
    f = m * (1 + 0.1 * rng.standard_normal((50, 3)))
    ci = rng.random(50)
    r = np.log1p(f * ci[:, None]) - np.log1p(m * ci[:, None])
    x = m * ci[:, None]
    x = np.maximum(x, 1e-3 * x.mean())
    s = 0.2 * x / (1 + x)
    e = 1e-3 * np.mean(m * ci[:, None])
    want = {
        "log": np.mean(r ** 2),
        "logrel": np.mean((np.log(e + f * ci[:, None]) - np.log(e + m * ci[:, None])) ** 2),
        "l2": np.mean((f - m) ** 2),
        "rel": np.mean(((f - m) / np.maximum(m, 1e-3 * m.mean())) ** 2),
        "cauchy": np.mean(s * s * np.log(1 + (r / s) ** 2)),
        "huber": np.mean(np.where(np.abs(r) <= s, r * r, 2 * s * np.abs(r) - s * s)),
    }
    assert (np.abs(r) > s).any() and (np.abs(r) < s).any()   # both branches of Huber are exercised
    for name in LOSSES:
        prepared = get_loss(name).prepare(m, ci)
        assert prepared(f) == pytest.approx(want[name], rel=1e-12)
        # the fit's path: the kernel's (3, N) planes, in float64 and float32, twice (kept buffers)
        for planes in (f.T.copy(), f.T.astype(np.float32), f.T.copy()):
            assert prepared.of_planes(planes) == pytest.approx(prepared(planes.T.astype(np.float64)), rel=1e-13)


def test_score_metrics_follow_their_formulas():
    from kescl.fit import score_model
    from kescl.fit.samples import pool

    truth = MODELS["ggx-aniso"](TRUTH["ggx-aniso"])
    cap = model_capture(truth, HALF_PLAN[::8], noise=0.05, seed=3)
    cap.value[:5] = 0.0                                   # dark readings: below any floor
    model = truth.with_params(alpha_x=0.2)
    samples = pool([cap])
    f, m = model.reference(samples.wi, samples.wo), samples.value
    floor = 1e-3 * m.mean()
    keep = m > floor
    rel = np.abs(np.maximum(f[keep], floor) - m[keep]) / m[keep]
    score = score_model(model, cap)
    assert score["floor"] == pytest.approx(floor, rel=1e-12)
    assert score["pairs_above_floor"] == keep.sum() <= m.size - 15
    assert score["median_rel_err"] == pytest.approx(np.median(rel), rel=1e-9)
    assert score["p90_rel_err"] == pytest.approx(np.quantile(rel, 0.9), rel=1e-9)
    want = math.sqrt(np.mean(np.log10(np.maximum(f[keep], floor) / m[keep]) ** 2))
    assert score["rms_decades"] == pytest.approx(want, rel=1e-9)


@pytest.mark.parametrize("robust", ["cauchy", "huber"])
def test_robust_loss_reduces_the_held_out_error_with_10_percent_outliers(robust):
    """10 % of the readings off by a factor 3 to 10 either way (glints, dust, saturated pixels)."""
    from kescl.fit import score_model

    truth = MODELS["ggx-aniso"](TRUTH["ggx-aniso"])
    cap = model_capture(truth, HALF_PLAN[::2], noise=0.01, seed=4)
    rng = np.random.default_rng(4)
    bad = rng.random(cap.n) < 0.10
    factor = np.exp(rng.uniform(np.log(3.0), np.log(10.0), bad.sum()) * rng.choice([-1.0, 1.0], bad.sum()))
    cap.value[bad] *= factor[:, None]
    held_out = model_capture(truth, FULL_REDUCED_POSES[1::2], noise=0.01, seed=5)
    scores = {}
    for loss in ("log", robust):
        model, prov = fit_model([cap], "ggx-aniso", loss=loss, progress=False)
        assert prov["fit"]["loss"]["name"] == loss
        scores[loss] = score_model(model, held_out)
    plain, rob, ideal = scores["log"], scores[robust], score_model(truth, held_out)
    # measured: log 0.169 median / 0.069 decades; cauchy 0.012 / 0.007; huber 0.050 / 0.023
    assert rob["rms_decades"] < 0.4 * plain["rms_decades"], (plain["rms_decades"], rob["rms_decades"])
    assert rob["median_rel_err"] < 0.35 * plain["median_rel_err"]
    if robust == "cauchy":   # redescending: the outliers lose their pull, the fit comes near the truth's
        assert rob["median_rel_err"] < 2.0 * ideal["median_rel_err"]


def test_objective_runs_the_opencl_kernel_in_float64():
    """The objective's values are the kernel's, agreeing with the NumPy reference to rounding."""
    from kescl.cl.evaluate import DirectionEvaluator

    cap = fabric_capture(HALF_PLAN[::4])
    prep = prepare_fit([cap], "ggx-aniso")
    space = ParameterSpace(prep.cls, prep.params, prep.free, True)
    obj = Objective(space, prep.samples, prep.loss)
    assert isinstance(obj.evaluator, DirectionEvaluator) and obj.evaluator.dtype == np.float64
    x = np.random.default_rng(2).random(space.k)
    model = space.model(x)
    want = prep.loss.prepare(prep.samples.value, prep.samples.wi[:, 2])(
        model.reference(prep.samples.wi, prep.samples.wo))
    assert obj.value(x) == pytest.approx(want, rel=1e-10)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-0.5, 1.5, allow_nan=False), min_size=11, max_size=11), st.booleans())
def test_decoded_points_are_always_inside_the_bounds(xs, per_channel):
    cls = MODELS["kes-microfacet"]
    start = {p.name: p.default for p in cls.schema}
    start.update({n: [1.0, 0.5, 0.2] for n in ("rho_0", "rho_45", "rho_90", "rho_135")})
    free = ["diffuse", "specular", "eta", "correction_a", "correction_b", "correction_c"]
    space = ParameterSpace(cls, start, free, per_channel)
    x = np.asarray(xs[: space.k])
    model = space.model(x)                         # the model's own validation must pass
    for p in cls.schema:
        v = np.asarray(model.params[p.name])
        assert np.all(v >= p.lo) and np.all(v <= p.hi) and np.all(np.isfinite(v))
    # (the file's parameters: a choice at its default, such as masking, is not among them)
    np.testing.assert_allclose(space.decode(space.encode(model.to_dict()["params"]))["diffuse"],
                               model.params["diffuse"],
                               atol=1e-12)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_box_builds_each_model_as_its_validation_does(name):
    """After the first point, ParameterSpace.model skips the per-parameter checks
    (Model.from_checked): at every point its parameters equal full validation's bit for bit, of
    the same types and in the same order."""
    cls = MODELS[name]
    start = example_model(name).params
    free = [p.name for p in cls.schema if p.fit]
    for per_channel in (True, False):
        space = ParameterSpace(cls, start, free, per_channel)
        rng = np.random.default_rng(3)
        for x in [rng.random(space.k) for _ in range(20)] + [np.zeros(space.k), np.ones(space.k)]:
            fast = space.model(x)
            full = cls(space.decode(x), source="fit")
            assert list(fast.params) == list(full.params)
            for k, v in full.params.items():
                assert type(fast.params[k]) is type(v), k
                assert np.array_equal(fast.params[k], v), k
            np.testing.assert_array_equal(fast.pack(), full.pack())


def test_the_box_still_refuses_joint_constraints_and_nan():
    """The skipped checks are the per-parameter ones only: a point breaking a joint constraint
    (kes-microfacet's diffuse + specular <= 1, with the specular held) or a NaN coordinate is
    refused after the first accepted point as before."""
    cls = MODELS["kes-microfacet"]
    start = {**example_model("kes-microfacet").params, "specular": np.full(3, 0.9)}
    space = ParameterSpace(cls, start, ["diffuse"], rgb_per_channel=False)
    assert space.model(np.array([0.05])).params["diffuse"][0] == pytest.approx(0.05)
    assert space._checked is not None                  # the fast path is taken from here on
    with pytest.raises(KesclError, match="diffuse \\+ specular <= 1"):
        space.model(np.array([0.5]))
    with pytest.raises(KesclError, match="NaN"):
        space.model(np.array([np.nan]))


def test_a_models_choice_survives_the_parameter_box():
    """A choice parameter (kes-microfacet's masking) is carried through the box untouched:
    encoding a smith-masked start used to fail converting 'smith' to a float."""
    from kescl.fit.space import ParameterSpace
    from kescl.presets import example_model

    satin = example_model("kes-microfacet")
    start = satin.with_params(masking="smith").params
    space = ParameterSpace(type(satin), start, ["eta", "diffuse"], rgb_per_channel=False)
    model = space.model(space.encode(start))
    assert model.params["masking"] == "smith"
    assert model.params["eta"] == pytest.approx(start["eta"])


@pytest.mark.parametrize("name, masking", [("ggx-aniso", None), ("kes-microfacet", "smith"),
                                           ("kes-microfacet", "v-cavity")])
def test_the_float32_objective_is_the_float64_reference_within_float32_rounding(name, masking):
    """The polishes' float32 objective: its values within eval_dirs' float32 bound of the float64
    NumPy reference (4e-5 relative with the four-leaf term, away from grazing theta_d:
    tests/test_models_kes.py), its loss within 1e-5 relative of the float64 objective's."""
    from kescl import geometry as geo

    caps = [fabric_capture(SPECULAR_POSES), fabric_capture(HALF_PLAN[::4], noise=0.01, seed=4)]
    prep = prepare_fit(caps, name, fix={"masking": masking} if masking else None)
    space = ParameterSpace(prep.cls, prep.params, prep.free, True)
    f64, f32 = (Objective(space, prep.samples, prep.loss, double=d) for d in (True, False))
    assert (f32.precision, f32.evaluator.dtype, f64.precision) == ("float32", np.float32, "float64")
    wi, wo = prep.samples.wi, prep.samples.wo
    th, _, td, _ = geo.dirs_to_half_diff(wi, wo)
    ok = td < np.radians(75)
    checked = 0
    for x in np.random.default_rng(3).random((40, space.k)):
        try:
            model = space.model(x)
        except KesclError:      # a joint constraint the box does not encode (diffuse + specular <= 1)
            continue
        ref = model.reference(wi, wo)[ok]
        got = f32.evaluator(model.pack())[ok]
        assert np.max(np.abs(got - ref) / np.maximum(ref, 1e-6 * ref.max())) < 4e-5
        assert f32.value(x) == pytest.approx(f64.value(x), rel=1e-5)
        checked += 1
        if checked == 5:
            break
    assert checked == 5


@pytest.mark.parametrize("name", ["ggx-aniso", "kes-microfacet"])
def test_float32_polishes_then_a_float64_one_end_at_the_float64_polish_loss(name, monkeypatch):
    """On a capture larger than the local stage's stride, the polishes in float32 and the last in
    float64 end within 1e-5 (relative) of the loss of polishing in float64 throughout, and the
    loss reported is the float64 objective's at the parameters returned."""
    monkeypatch.setattr(free_mode, "GLOBAL_SAMPLES", 256)
    monkeypatch.setattr(free_mode, "LOCAL_SAMPLES", 512)   # so the polishes run, on 2,814 samples
    caps = [fabric_capture(SPECULAR_POSES), fabric_capture(HALF_PLAN, noise=0.01, seed=6)]
    prep = prepare_fit(caps, name, fix={"masking": "v-cavity"} if name == "kes-microfacet" else None)
    runs = {}
    for polish32 in (False, True):
        monkeypatch.setattr(free_mode, "POLISH_FLOAT32", polish32)
        runs[polish32] = free_mode.optimise(prep.cls, prep.params, prep.free, prep.samples, prep.loss,
                                            prep.optimizer, rgb_per_channel=prep.per_channel)
    r32, r64 = runs[True], runs[False]
    polishes = [s for s in r32["stages"] if s["stage"].startswith("polish")]
    assert polishes and all(s["precision"] == "float32" for s in polishes)
    assert r32["stages"][-1]["stage"] == "final polish" and r32["stages"][-1]["precision"] == "float64"
    assert all(s["precision"] == "float64" for s in r64["stages"] if s["samples"] == prep.samples.n)
    assert r32["loss"] == pytest.approx(r64["loss"], rel=1e-5)
    space = ParameterSpace(prep.cls, r32["params"], [], True)
    assert Objective(space, prep.samples, prep.loss).value(np.zeros(0)) == pytest.approx(r32["loss"], rel=1e-13)


def test_a_default_kes_microfacet_fit_polishes_in_float64_only_the_fit_it_keeps(monkeypatch):
    """Where theta_d spreads, both maskings are fitted, each through its seed rounds; they are
    compared by the float64 loss of their float32-polished best, and one float64 polish follows,
    of the masking kept (there was one per round and per masking: a third to half of the default
    fit's time on a 33,540-sample capture). The loss written is the float64 objective's at the
    parameters written, and the lowest of the choices'."""
    monkeypatch.setattr(free_mode, "GLOBAL_SAMPLES", 256)
    monkeypatch.setattr(free_mode, "LOCAL_SAMPLES", 512)   # so the polishes run, on 2,814 samples
    caps = [fabric_capture(SPECULAR_POSES), fabric_capture(HALF_PLAN, noise=0.01, seed=6)]
    model, prov = fit_model(caps, "kes-microfacet", progress=False)
    fit = prov["fit"]
    assert {c["masking"] for c in fit["choices"]} == {"smith", "v-cavity"}
    assert any(s["stage"].startswith("polish") and s["masking"] != model.params["masking"]
               for s in fit["stages"])                 # the other masking was polished in float32
    finals = [s for s in fit["stages"] if s["stage"] == "final polish"]
    assert len(finals) == 1
    assert finals[0]["masking"] == model.params["masking"] and finals[0]["precision"] == "float64"
    assert fit["loss"]["value"] == min(c["loss"] for c in fit["choices"])
    prep = prepare_fit(caps, "kes-microfacet")
    space = ParameterSpace(type(model), model.params, [], True)
    assert Objective(space, prep.samples, prep.loss).value(np.zeros(0)) == pytest.approx(fit["loss"]["value"],
                                                                                         rel=1e-13)


def test_a_fit_from_a_shared_global_stage_is_the_fit_that_runs_its_own(monkeypatch):
    """free_mode.global_search is stage 1 alone: a fit given its points (global_ranked) from the
    same start takes the same local starts and ends at the same parameters and loss as the fit
    that runs its own global stage, without its evaluations."""
    monkeypatch.setattr(free_mode, "GLOBAL_SAMPLES", 256)
    monkeypatch.setattr(free_mode, "LOCAL_SAMPLES", 512)
    caps = [fabric_capture(SPECULAR_POSES), fabric_capture(HALF_PLAN[::2], noise=0.01, seed=6)]
    prep = prepare_fit(caps, "kes-microfacet", fix={"masking": "v-cavity"})
    args = (prep.cls, prep.params, prep.free, prep.samples, prep.loss, prep.optimizer)
    own = free_mode.optimise(*args, rgb_per_channel=prep.per_channel)
    found = free_mode.global_search(*args)
    shared = free_mode.optimise(*args, rgb_per_channel=prep.per_channel, global_ranked=found["ranked"])
    assert [s["stage"] for s in found["stages"]] == ["global"] and found["stages"][0] == own["stages"][0]
    assert shared["stages"] == own["stages"][1:]
    assert shared["loss"] == own["loss"]
    for k, v in own["params"].items():
        assert np.array_equal(shared["params"][k], v), k
    assert shared["evaluations"] + found["evaluations"] == own["evaluations"]


def test_the_maskings_share_one_global_stage_and_each_descends_on_its_own(monkeypatch):
    """A default kes-microfacet fit runs one global stage, in v-cavity (no Smith table per
    distribution: Model.shared_search_choices), and both maskings take their local starts from it;
    each masking then has its own local stages and polishes."""
    monkeypatch.setattr(free_mode, "GLOBAL_SAMPLES", 256)
    monkeypatch.setattr(free_mode, "LOCAL_SAMPLES", 512)
    caps = [fabric_capture(SPECULAR_POSES), fabric_capture(HALF_PLAN[::2], noise=0.01, seed=6)]
    model, prov = fit_model(caps, "kes-microfacet", progress=False)
    stages = prov["fit"]["stages"]
    globals_ = [s for s in stages if s["stage"] == "global"]
    assert len(globals_) == 1 and globals_[0]["shared"] and globals_[0]["masking"] == "v-cavity"
    assert stages[0]["stage"] == "global"
    for masking in ("smith", "v-cavity"):
        own = [s["stage"] for s in stages if s["masking"] == masking and not s.get("shared")]
        assert "local 1" in own and any(st.startswith("polish") for st in own), masking
