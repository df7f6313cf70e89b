"""fit-batch on a real Dask LocalCluster: many fits, a broken capture among them, reruns that skip."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.capture.file import write_capture
from kescl.errors import KesclError
from kescl.cli import main
from kescl.fit.batch import SUMMARY, fit_batch, plan_jobs
from kescl.models import load_model
from test_fit_common import FULL_REDUCED_POSES, SPECULAR_POSES, fabric_capture

pytest.importorskip("pyopencl")
pytest.importorskip("distributed")

MODELS = ["ggx-aniso", "ward-aniso"]
FAST = {"starts": 1, "optimizer": "GN_CRS2_LM+LN_BOBYQA"}


def _captures(tmp_path) -> list[str]:
    paths = []
    for k in range(3):
        cap = fabric_capture(np.vstack([SPECULAR_POSES, FULL_REDUCED_POSES[k::24]]), noise=0.01, seed=k)
        path = tmp_path / f"fabric{k}.capture"
        write_capture(path, cap)
        paths.append(str(path))
    broken = tmp_path / "broken.capture"
    text = open(paths[0]).read()
    broken.write_text(text[: len(text) // 2])        # truncated mid-file, as a killed copy leaves it
    return paths + [str(broken)]


def test_batch_on_a_local_cluster_reports_failures_and_reruns_nothing(tmp_path):
    good = _captures(tmp_path)[:3]
    broken = str(tmp_path / "broken.capture")
    out = tmp_path / "fits"
    seen = []
    rows = fit_batch(good + [broken], MODELS, out, FAST, workers=2, echo=seen.append)
    assert len(rows) == 8
    fitted = [r for r in rows if r["status"] == "fitted"]
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(fitted) == 6 and len(failed) == 2
    assert all(r["capture"] == broken and "truncated" in r["message"] for r in failed)
    assert sum(line.startswith("[") for line in seen) == 8             # progress as fits complete
    for r in fitted:
        model = load_model(r["output"])
        assert model.provenance["fit"]["job_key"]
        assert model.name == r["model"]
    summary = (out / SUMMARY).read_text().splitlines()
    assert summary[0].split("\t")[:3] == ["capture", "model", "status"] and len(summary) == 9

    # Rerun without the broken capture: nothing to do, so not even a scheduler is needed.
    before = {r["output"]: open(r["output"], "rb").read() for r in fitted}
    result = CliRunner().invoke(main, ["fit-batch", *good, "--models", ",".join(MODELS), "-o", str(out),
                                       "--scheduler", "tcp://127.0.0.1:9", "--starts", "1",
                                       "--optimizer", FAST["optimizer"]])
    assert result.exit_code == 0, result.output
    statuses = [line.split()[2] for line in result.stdout.splitlines()[1:]]
    assert statuses == ["unchanged"] * 6
    assert "6 unchanged, 0 to run" in result.stderr
    assert {p: open(p, "rb").read() for p in before} == before


def test_job_keys_follow_inputs_and_options(tmp_path):
    paths = _captures(tmp_path)[:2]
    a = plan_jobs(paths, MODELS, tmp_path, FAST)
    b = plan_jobs(paths, MODELS, tmp_path, {**FAST, "loss": "l2"})
    assert len({j["key"] for j in a}) == 4
    assert all(x["key"] != y["key"] for x, y in zip(a, b))
    write_capture(paths[0], fabric_capture(SPECULAR_POSES, noise=0.01, seed=9))
    c = plan_jobs(paths, MODELS, tmp_path, FAST)
    assert [x["key"] == y["key"] for x, y in zip(a, c)] == [False, False, True, True]
    joined = plan_jobs([f"{paths[0]}+{paths[1]}"], ["kes"], tmp_path, {})
    assert joined[0]["paths"] == paths and joined[0]["output"].endswith("fabric0+fabric1.kes.json")
    assert joined[0]["options"]["loss"] == "log"                   # fit_model's defaults filled in
    assert plan_jobs(paths, MODELS, tmp_path, {**FAST, "loss": "log"})[0]["key"] == c[0]["key"]
    with pytest.raises(KesclError, match="unknown fit option"):
        plan_jobs(paths, MODELS, tmp_path, {"speed": 11})


def test_batch_on_an_existing_cluster_by_address(tmp_path):
    from dask.distributed import LocalCluster

    capture = _captures(tmp_path)[0]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rows = fit_batch([capture], ["ward-aniso"], tmp_path / "fits", FAST, scheduler=cluster.scheduler_address)
    assert [r["status"] for r in rows] == ["fitted"]
    assert load_model(rows[0]["output"]).name == "ward-aniso"


def test_printed_table_lines_up_for_long_names():
    from kescl.fit.batch import format_rows

    rows = [{"capture": "captures/" + "x" * 40 + ".capture", "model": "ashikhmin-shirley", "status": "ok",
             "loss": 0.0123, "evaluations": 1234, "wall_s": 12.3, "message": ""},
            {"capture": "s.capture", "model": "ggx-aniso", "status": "failed", "message": "no samples"}]
    head, *lines = format_rows(rows).splitlines()
    for name, value in (("model", "ashikhmin-shirley"), ("status", "ok")):
        assert lines[0].index(value) == head.index(name)
    assert lines[1].index("ggx-aniso") == head.index("model") and lines[1].index("failed") == head.index("status")
    assert lines[0].index("1234") + 4 == head.index("evals") + 5          # numbers right-aligned
    assert lines[1].endswith("no samples") and head.index("message") == lines[1].index("no samples")
