"""`kescl bench fit`: every optimizer choice and the scipy peer on one capture."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from kescl.capture.file import write_capture
from kescl.cli import main
from test_fit_common import SPECULAR_POSES, fabric_capture

pytest.importorskip("pyopencl")


def test_bench_fit_prints_one_json_line_per_optimizer_and_the_peer(tmp_path):
    spec = tmp_path / "spec.capture"
    write_capture(spec, fabric_capture(SPECULAR_POSES, noise=0.01, seed=3))
    result = CliRunner().invoke(main, ["bench", "fit", str(spec), "--models", "ward-aniso"])
    assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    fits = [x for x in lines if x["bench"] == "fit"]
    assert len(fits) == 10 and fits[-1]["optimizer"].startswith("scipy.least_squares")
    assert sum(x["default"] for x in fits) == 1
    best = min(x["final_loss"] for x in fits)
    for x in fits:
        assert x["best_loss_all_runs"] == pytest.approx(best)
        if x["final_loss"] <= best * 1.01:
            assert x["seconds_to_1pct"] is not None and x["evaluations_to_1pct"] <= x["evaluations"]
    summary = lines[-1]
    assert summary["bench"] == "fit-summary"
    assert summary["target_loss"] == pytest.approx(summary["least_squares_final_loss"] * 1.01)


@pytest.mark.slow
def test_default_fit_reaches_least_squares_loss_3x_sooner_on_a_full_capture(tmp_path):
    """The run-time criterion (3x sooner than least_squares), in one benchmark run on a full virtual-device capture:
    kescl's default ggx-aniso fit reaches (within 1 %) the loss least_squares ends with at least
    3x sooner than least_squares itself reaches it."""
    from kescl.capture import capture_sim
    from kescl.bench.fit import bench_fit
    from kescl.fit.free import DEFAULT

    cap = capture_sim("full", tmp_path / "full.capture", seed=2)
    lines = bench_fit([cap], "ggx-aniso", optimizers=[DEFAULT])
    summary = lines[-1]
    assert summary["kescl_seconds_to_target"] is not None
    assert summary["speedup_to_target"] >= 3.0, summary
