"""The fit, score and bench fit commands: seed fit on a virtual-device capture, scores, errors."""

from __future__ import annotations

import inspect
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.capture import capture_sim, read_capture
from kescl.capture.file import write_capture
from kescl.cli import main
from kescl.errors import KesclError
from kescl.fit.batch import fit_options
from kescl.models import load_model
from test_fit_common import FULL_REDUCED_POSES, SPECULAR_POSES, fabric_capture

pytest.importorskip("pyopencl")


KESCL = shutil.which("kescl", path=str(Path(sys.executable).parent)) or shutil.which("kescl")


def kescl(*args):
    """The installed entry point in a subprocess, as a user runs it."""
    return subprocess.run([KESCL, *map(str, args)], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    """A specular capture from the virtual OGM (the real device path) and a full-plan capture of the same
    fabric computed from its true BRDF (the device would take 15 s for the reduced plan)."""
    tmp = tmp_path_factory.mktemp("captures")
    spec = tmp / "spec.capture"
    capture_sim("specular", spec, seed=0)
    full = tmp / "full.capture"
    write_capture(full, fabric_capture(FULL_REDUCED_POSES, noise=0.01, seed=7))
    return spec, full


def test_the_cli_offers_the_fitting_stack_s_losses_and_its_default():
    """The CLI spells the loss names out (its --help loads no fitting stack); they must be the library's."""
    from kescl.cli.fit import DEFAULT_LOSS as CLI_DEFAULT, LOSS_CHOICES
    from kescl.fit.fitter import fit_model
    from kescl.fit.losses import DEFAULT_LOSS, LOSSES

    assert LOSS_CHOICES == tuple(LOSSES) and CLI_DEFAULT == DEFAULT_LOSS
    assert inspect.signature(fit_model).parameters["loss"].default == DEFAULT_LOSS


def test_seed_fit_then_score_from_the_cli(captures, tmp_path):
    spec, full = captures
    out = tmp_path / "kes.json"
    run = kescl("fit", spec, "--model", "kes", "-o", out)
    assert run.returncode == 0, run.stderr
    assert "seed mode" in run.stderr and "held correction_a, correction_b, correction_c" in run.stderr
    model = load_model(out)
    fit = model.provenance["fit"]
    assert fit["mode"] == "seed" and fit["samples"] == 116
    assert fit["captures"][0]["sha256"] == read_capture(spec).content_hash()
    assert fit["optimizer"]["name"] == "GN_CRS2_LM+LN_BOBYQA" and fit["evaluations"] > 0
    assert set(fit["error"]["per_orientation"]) == {"0", "45", "90", "135"}
    assert fit["error"]["per_incidence"] and fit["loss"]["name"] == "log"
    assert fit["seed_curves"]["nodes"] == 15

    run = kescl("score", out, full, "--json")
    assert run.returncode == 0, run.stderr
    score = json.loads(run.stdout)
    for key in ("rmse", "log_rmse", "rel_err", "median_rel_err", "p90_rel_err", "rms_decades", "floor"):
        assert np.isfinite(score[key]) and score[key] > 0
    assert score["median_rel_err"] <= score["p90_rel_err"]
    floored = json.loads(kescl("score", out, full, "--json", "--floor", "1").stdout)
    assert floored["floor"] == 1.0 and floored["pairs_above_floor"] < score["pairs_above_floor"]
    assert set(score["per_orientation"]) == {"0", "45", "90", "135"}
    assert score["samples"] == len(FULL_REDUCED_POSES)
    table = kescl("score", out, full)
    assert table.returncode == 0 and "psi 135 deg" in table.stdout and "log_rmse" in table.stdout
    assert "p90 rel" in table.stdout and "rms decades" in table.stdout


def test_score_json_matches_the_library(captures, tmp_path):
    from kescl.fit import fit_model, score_model

    spec, full = captures
    model, prov = fit_model([read_capture(spec)], "ggx-aniso", progress=False)
    path = tmp_path / "ggx.json"
    from kescl.models import save_model
    save_model(path, model, prov)
    result = CliRunner().invoke(main, ["score", str(path), str(full), "--json"])
    assert result.exit_code == 0, result.output
    got = json.loads(result.stdout)
    want = score_model(model, read_capture(full))
    assert got["log_rmse"] == pytest.approx(want["log_rmse"], rel=1e-12)
    assert got["per_orientation"]["45"]["rmse"] == pytest.approx(want["per_orientation"]["45"]["rmse"], rel=1e-12)


@pytest.mark.parametrize("case, message", [
    ("zeros", "every BRDF value is zero"),
    ("few", "holds 5 sample(s); fitting needs at least 8"),
    ("no135", "no specular-plane sample lies at the orientation 135 degrees"),
])
def test_bad_captures_are_refused_with_one_sentence(tmp_path, case, message):
    poses = SPECULAR_POSES[:5] if case == "few" else SPECULAR_POSES
    if case == "no135":
        poses = SPECULAR_POSES[SPECULAR_POSES[:, 1] != 135.0]
    cap = fabric_capture(poses)
    if case == "zeros":
        cap.value[:] = 0.0
    path = tmp_path / "bad.capture"
    write_capture(path, cap)
    result = CliRunner().invoke(main, ["fit", str(path), "--model", "kes", "-o", str(tmp_path / "m.json")])
    assert result.exit_code != 0
    assert message in result.stderr and "Traceback" not in result.output
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "m.json").exists()


def test_fix_option_parsing(captures, tmp_path):
    spec, _ = captures
    result = CliRunner().invoke(main, ["fit", str(spec), "--model", "ggx-aniso", "-o", str(tmp_path / "g.json"),
                                       "--fix", "diffuse=0.01,0.01,0.01", "--fix", "alpha_x=0.5",
                                       "--optimizer", "LN_BOBYQA", "--starts", "1"])
    assert result.exit_code == 0, result.output
    model = load_model(tmp_path / "g.json")
    assert model.params["alpha_x"] == 0.5 and list(model.params["diffuse"]) == [0.01] * 3
    bad = CliRunner().invoke(main, ["fit", str(spec), "--model", "ggx-aniso", "-o", str(tmp_path / "h.json"),
                                    "--fix", "eta"])
    assert bad.exit_code != 0 and "is not NAME=VALUE" in bad.stderr


def test_fix_holds_a_choice_by_name(tmp_path):
    """--fix masking=v-cavity holds kes-microfacet's masking (no choice tried, the file names it);
    a choice that does not exist, or a model without one, is refused in one sentence."""
    from kescl.cli.fit import _parse_fix, _choice_names

    assert _parse_fix(["masking=v-cavity", "eta=1.5"], _choice_names()) == {"masking": "v-cavity", "eta": 1.5}
    with pytest.raises(KesclError, match="not a number"):
        _parse_fix(["eta=v-cavity"], _choice_names())
    spec = tmp_path / "spec.capture"
    capture_sim("specular", spec, seed=0)
    out = tmp_path / "m.json"
    run = kescl("fit", spec, "--model", "kes-microfacet", "--fix", "masking=v-cavity", "-o", out)
    assert run.returncode == 0, run.stderr
    fit = json.loads(out.read_text())
    assert fit["params"]["masking"] == "v-cavity" and "masking" not in fit["provenance"]["fit"].get("held", {})
    for args, message in ((("--model", "kes-microfacet", "--fix", "masking=lambertian"), "must be one of"),
                          (("--model", "ggx-aniso", "--fix", "masking=smith"), "unknown parameter")):
        bad = kescl("fit", spec, *args, "-o", tmp_path / "bad.json")
        assert bad.returncode != 0 and message in bad.stderr and "Traceback" not in bad.stderr
        assert not (tmp_path / "bad.json").exists()


def test_cli_and_library_fit_options_agree():
    """The CLI's defaults are fit_model's (so a batch job's key does not depend on how it was asked)."""
    from kescl.cli.fit import _fit_kwargs

    cli = _fit_kwargs(mode="auto", optimizer=None, loss="log", rng_seed=0, starts=None, smooth=0, rgb="auto",
                      fix_items=(), free_names=(), free_curves=False, max_time=None)
    assert fit_options(cli) == fit_options({})


@pytest.mark.slow
def test_kes_from_116_samples_beats_the_analytic_models_on_a_device_full_capture(captures, tmp_path):
    """The seed's claim on the virtual device: the KES distribution from the 116 specular samples
    predicts a held-out full capture better than GGX and Ward fitted on the same 116 samples."""
    spec, _ = captures
    heldout = tmp_path / "heldout.capture"
    capture_sim("full", heldout, seed=2, reduced=True)
    scores = {}
    for model in ("kes-microfacet", "ggx-aniso", "ward-aniso"):
        out = tmp_path / f"{model}.json"
        assert kescl("fit", spec, "--model", model, "-o", out).returncode == 0
        run = kescl("score", out, heldout, "--json")
        assert run.returncode == 0, run.stderr
        scores[model] = json.loads(run.stdout)["log_rmse"]
    assert scores["kes-microfacet"] < min(scores["ggx-aniso"], scores["ward-aniso"]), scores


def test_a_budget_capped_specular_plane_fit_says_the_fresnel_index_was_raised(tmp_path):
    """The dyed fabric's specular plane through the virtual OGM: held at 1.57, eta leaves the
    energy budget capping the specular, so the fit raises it and `kescl fit` says so (not that it
    held eta at its starting value)."""
    cap = tmp_path / "spec.capture"
    run = kescl("capture", "--port", "sim", "--plan", "specular", "--sim-fabric", "dyed", "-o", cap)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "kesmf.json"
    run = kescl("fit", cap, "--model", "kes-microfacet", "--loss", "logrel", "-o", out)
    assert run.returncode == 0, run.stderr
    doc = json.loads(out.read_text())
    raised = doc["provenance"]["fit"]["raised"]["eta"]
    assert raised["start"] == 1.57 and raised["value"] == doc["params"]["eta"] > 1.57
    assert f"kescl fit: eta raised from 1.57 to {raised['value']:.6g}, the smallest value" in run.stderr
    assert "held eta" not in run.stderr


def test_specular_plus_capture_fits_curves_from_the_plane_and_the_rest_from_all(tmp_path):
    """A specular-plus capture of the dyed fabric through the virtual OGM on a pty, then `kescl fit`."""
    cap = tmp_path / "plus.capture"
    run = kescl("capture", "--port", "sim", "--plan", "specular-plus", "--sim-fabric", "dyed", "-o", cap)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "kesmf.json"
    run = kescl("fit", cap, "--model", "kes-microfacet", "--optimizer", "LN_BOBYQA", "--starts", "1", "-o", out)
    assert run.returncode == 0, run.stderr
    fit = json.loads(out.read_text())["provenance"]["fit"]
    assert fit["samples"] == 200 and fit["captures"][0]["plan"] == "specular-plus"
    assert fit["seed_curves"]["specular_plane_samples"] == {"0": 29, "45": 29, "90": 29, "135": 29}
    # eta and the correction come from all 200, but for the leaf's sharpness: few of the poses lie
    # between the leaf's zeros and peaks (formats/losses.md)
    assert set(fit["held"]) == {"correction_c"}
    assert "eta" in fit["free"] and "correction_a" in fit["free"] and "correction_b" in fit["free"]
