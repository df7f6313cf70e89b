"""CLI behaviour of the table commands: outputs, and one-sentence errors on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.cl.evaluate import evaluate
from kescl.cli import main
from kescl.geometry import angles_to_dirs
from kescl.io.merl import read_merl
from kescl.presets import example_model, example_text


def run(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.fixture
def satin(tmp_path):
    path = tmp_path / "satin.json"
    path.write_text(example_text("kes-satin.json"))
    return path


def test_tabulate_writes_a_merl_table(tmp_path, satin):
    out = tmp_path / "t.binary"
    r = run("tabulate", str(satin), "-o", str(out), "--azimuths", "8")
    assert r.exit_code == 0, r.output
    assert out.stat().st_size == 34_992_012
    assert read_merl(out).valid.sum() == 1_114_044  # cells any part of which is above the horizon


def one_sentence_error(result, *fragments):
    assert result.exit_code != 0
    text = result.output.strip()
    assert text.startswith("kescl: error: ") and "Traceback" not in text
    assert len(text.splitlines()) == 1, text
    for f in fragments:
        assert f in text, text


@pytest.mark.parametrize("doc, fragments", [
    ({"model": "velvet"}, ["unknown model 'velvet'", "ggx-aniso"]),
    ({"model": "ggx-aniso", "params": {"alpha_x": float("nan")}}, ["'alpha_x'", "NaN"]),
    ({"model": "ggx-aniso", "params": {"alpha_x": 7}}, ["'alpha_x'", "within"]),
    ({"model": "ggx-aniso", "params": {"roughness": 0.1}}, ["unknown parameter(s) roughness"]),
    ({"model": "ggx-aniso", "version": 9}, ["version 9"]),
    ({"params": {}}, ["'model'"]),
])
def test_bad_model_files_are_refused_and_nothing_is_written(tmp_path, doc, fragments):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    out = tmp_path / "t.binary"
    one_sentence_error(run("tabulate", str(bad), "-o", str(out)), str(bad), *fragments)
    assert not out.exists()


def test_invalid_json_names_the_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{\n "model": "kes",\n oops\n}')
    one_sentence_error(run("info", str(bad)), "not valid JSON", "line 3")


def test_missing_file_and_unknown_suffix(tmp_path, satin):
    one_sentence_error(run("tabulate", str(tmp_path / "nope.json"), "-o", str(tmp_path / "t.binary")),
                       "nope.json")
    one_sentence_error(run("tabulate", str(satin), "-o", str(tmp_path / "t.xyz")), "t.xyz")
    one_sentence_error(run("info", str(tmp_path / "nope.binary")), "nope.binary")


def test_info_describes_models_and_tables(tmp_path, satin):
    r = run("info", str(satin))
    assert r.exit_code == 0 and "model: kes" in r.output and "KES poles" in r.output
    out = tmp_path / "t.binary"
    run("tabulate", str(satin), "-o", str(out), "--azimuths", "8")
    r = run("info", str(out))
    assert r.exit_code == 0 and "(90, 90, 180)" in r.output and "1,114,044" in r.output
    out.write_bytes(out.read_bytes()[:1000])
    one_sentence_error(run("info", str(out)), "truncated")


def test_eval_appends_rgb_equal_to_the_kernel(tmp_path, satin):
    rows = [(30, 0, 30, 180), (45, 10, 60, 200), (80, 45, 10, 270), (0, 0, 0, 0)]
    csv = tmp_path / "dirs.csv"
    csv.write_text("theta_i,phi_i,theta_o,phi_o,label\n" +
                   "\n".join(",".join(map(str, r)) + f",p{n}" for n, r in enumerate(rows)) + "\n")
    out = tmp_path / "out.csv"
    r = run("eval", str(satin), "--csv", str(csv), "-o", str(out))
    assert r.exit_code == 0, r.output
    lines = out.read_text().splitlines()
    assert lines[0] == "theta_i,phi_i,theta_o,phi_o,label,r,g,b"
    got = np.array([[float(x) for x in line.split(",")[-3:]] for line in lines[1:]])
    wi, wo = angles_to_dirs(*np.radians(np.array(rows, float)).T)
    np.testing.assert_allclose(got, evaluate(example_model("kes"), wi, wo), rtol=1e-15)
    assert lines[1].split(",")[4] == "p0"


@pytest.mark.parametrize("body, fragments", [
    ("theta_i,phi_i,theta_o\n1,2,3\n", ["line 1", "phi_o"]),
    ("theta_i,phi_i,theta_o,phi_o\n10,0,10,180\n10,zero,10,180\n", ["line 3", "phi_i", "'zero'"]),
    ("theta_i,phi_i,theta_o,phi_o\nnan,0,10,180\n", ["line 2", "finite"]),
    ("theta_i,phi_i,theta_o,phi_o\n10,0,95,180\n", ["line 2", "theta_o", "[0, 90]"]),
    ("theta_i,phi_i,theta_o,phi_o\n10,0,10\n", ["line 2", "fields"]),
    ("", ["empty"]),
])
def test_eval_refuses_bad_csv_with_the_line(tmp_path, satin, body, fragments):
    csv = tmp_path / "dirs.csv"
    csv.write_text(body)
    one_sentence_error(run("eval", str(satin), "--csv", str(csv)), *fragments)


def test_bench_prints_json_lines_with_the_required_keys():
    r = run("bench", "tabulate", "--models", "ggx-aniso", "--azimuths", "8", "--repeats", "1")
    assert r.exit_code == 0, r.output
    line = json.loads(r.output.strip().splitlines()[-1])
    for key in ("name", "cells", "evals_per_s", "reference_evals_per_s", "speedup", "max_rel_err"):
        assert key in line
    # 548,108 cells whose centre is above the horizon + 8,914 only partly above (phi_d folded)
    assert line["cells"] == 557_022 and line["max_rel_err"] < 1e-5 and line["speedup"] > 1


def test_models_lists_every_registered_model_on_one_line():
    from kescl.models import MODELS

    r = run("models")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert [line.split()[0] for line in lines] == list(MODELS)
    for line, cls in zip(lines, MODELS.values()):
        assert line.endswith(cls.summary) and f"{len(cls.schema)} parameters" in line
    assert len({line.index(" parameters") for line in lines}) == 1      # one column for every name


def test_bench_render_prints_one_line_per_model_and_shape():
    r = run("bench", "render", "--models", "ggx-aniso", "--width", "32", "--repeats", "1")
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in r.output.splitlines()]
    assert [x["shape"] for x in lines] == ["sphere", "swatch", "drape"]
    assert all(x["hit_mismatch"] == 0 and x["max_rel_err"] < 1e-3 for x in lines)


def test_errors_reach_the_terminal_without_a_traceback(tmp_path):
    """The installed entry point, as a user runs it."""
    bad = tmp_path / "bad.json"
    bad.write_text('{"model": "velvet"}')
    p = subprocess.run([sys.executable, "-m", "kescl", "tabulate", str(bad), "-o",
                        str(tmp_path / "t.binary")], capture_output=True, text=True)
    assert p.returncode == 1
    assert p.stderr.startswith("kescl: error: ") and "Traceback" not in p.stderr
