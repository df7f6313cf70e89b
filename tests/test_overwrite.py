"""The overwrite policy, command by command: an existing file is replaced only with --force, and no
output may be one of the command's inputs (or an input's journal), even with --force.

Every refusal happens before any work, so these run in-process and fast.
"""

from __future__ import annotations

import os

import pytest
from click.testing import CliRunner

from kescl.cli import main
from kescl.presets import example_text

CSV = "theta_i,phi_i,theta_o,phi_o,r,g,b\n45,0,45,180,0.5,0.4,0.3\n30,90,60,270,0.2,0.2,0.1\n"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def refused(result, *fragments):
    assert result.exit_code == 1, result.output
    text = result.output.strip()
    assert text.startswith("kescl: error: ") and "Traceback" not in text, text
    assert len(text.splitlines()) == 1, text
    for f in fragments:
        assert f in text, text


@pytest.fixture
def files(tmp_path):
    (tmp_path / "in.csv").write_text(CSV)
    assert run("import-csv", tmp_path / "in.csv", "-o", tmp_path / "c.capture").exit_code == 0
    (tmp_path / "m.json").write_text(example_text("ggx-aniso.json"))
    (tmp_path / "d.csv").write_text("theta_i,phi_i,theta_o,phi_o\n45,0,45,180\n")
    (tmp_path / "p.plan").write_text("45 0 45 180\n")
    return tmp_path


def snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


# The dangerous cases: each wrote over its input and exited 0.
INPUT_AS_OUTPUT = [
    ["export-csv", "{c.capture}", "-o", "{c.capture}"],
    ["fit", "{c.capture}", "--model", "ggx-aniso", "-o", "{c.capture}"],
    ["import-csv", "{in.csv}", "-o", "{in.csv}"],
    ["eval", "{m.json}", "--csv", "{d.csv}", "-o", "{m.json}"],
    ["eval", "{m.json}", "--csv", "{d.csv}", "-o", "{d.csv}"],
    ["render", "{m.json}", "-o", "{m.json}", "--width", "8"],
    ["render", "{m.json}", "-o", "{o.png}", "--exr", "{m.json}", "--width", "8"],
    ["export-usd", "{m.json}", "-o", "{m.json}", "--tables", "none"],
    ["capture", "--port", "sim", "--plan", "{p.plan}", "-o", "{p.plan}"],
    ["tabulate", "{m.json}", "-o", "{m.json}"],
    ["convert", "{m.json}", "{m.json}"],
    ["report", "{c.capture}", "{m.json}", "-o", "{c.capture}"],
    ["fit", "{c.capture}", "--model", "ggx-aniso", "-o", "{c.capture.journal}"],
]


def fill(args, folder):
    out = []
    for a in args:
        if a.startswith("{"):
            a = str(folder / a[1:-1])
        out.append(a)
    return out


@pytest.mark.parametrize("args", INPUT_AS_OUTPUT, ids=lambda a: " ".join(a[:1] + a[-2:]))
def test_an_input_is_never_overwritten_even_with_force(files, args):
    before = snapshot(files)
    refused(run(*fill(args, files), "--force"), "refusing to write", "choose another output name")
    assert snapshot(files) == before


def test_links_to_an_input_are_the_input(files):
    os.symlink(files / "c.capture", files / "alias.capture")
    os.link(files / "c.capture", files / "hard.csv")
    before = snapshot(files)
    refused(run("export-csv", files / "c.capture", "-o", files / "alias.capture", "--force"), "refusing")
    refused(run("export-csv", files / "c.capture", "-o", files / "hard.csv", "--force"), "refusing")
    assert snapshot(files) == before


# Every writing command, on an output that already exists: refused, file unchanged.
EXISTING = [
    ["import-csv", "{in.csv}", "-o", "{x}"],
    ["export-csv", "{c.capture}", "-o", "{x}"],
    ["fit", "{c.capture}", "--model", "ggx-aniso", "-o", "{x}"],
    ["eval", "{m.json}", "--csv", "{d.csv}", "-o", "{x}"],
    ["tabulate", "{m.json}", "-o", "{x}"],
    ["convert", "{c.capture}", "{x}"],
    ["export-usd", "{m.json}", "-o", "{x}", "--tables", "none"],
    ["render", "{m.json}", "-o", "{x}", "--width", "8"],
    ["render", "{m.json}", "-o", "{fresh.png}", "--exr", "{x}", "--width", "8"],
    ["render", "{m.json}", "-o", "{fresh.png}", "--turntable", "2", "--frames", "--width", "8"],
    ["report", "{c.capture}", "{m.json}", "-o", "{x}"],
    ["capture", "--port", "sim", "--plan", "{p.plan}", "-o", "{x}"],
]


@pytest.mark.parametrize("args", EXISTING, ids=lambda a: " ".join(a[:1] + a[-2:]))
def test_an_existing_output_needs_force(files, args):
    name = {"convert": "x.binary", "tabulate": "x.binary", "export-usd": "x.usda"}.get(args[0], "x.out")
    if "--exr" in args:
        name = "x.exr"
    if "--frames" in args:
        name = "fresh-001.png"
    (files / name).write_bytes(b"precious")
    args = [a.replace("{x}", "{" + name + "}") for a in args]
    before = snapshot(files)
    refused(run(*fill(args, files)), "already exists", "--force")
    assert snapshot(files) == before


def test_import_csv_replaces_a_capture_only_with_force(files):
    refused(run("import-csv", files / "in.csv", "-o", files / "c.capture"), "c.capture already exists")
    r = run("import-csv", files / "in.csv", "-o", files / "c.capture", "--force")
    assert r.exit_code == 0, r.output


def test_export_usd_refuses_to_replace_a_table_beside_the_layer(files):
    (files / "golden.binary").write_bytes(b"golden table")
    refused(run("export-usd", files / "m.json", "-o", files / "golden.usda", "--tables", "merl"),
            "golden.binary already exists")
    assert (files / "golden.binary").read_bytes() == b"golden table"
    assert not (files / "golden.usda").exists()


def test_plot_and_demo_and_fit_batch_refuse_existing_files(files):
    figures = files / "figs"
    figures.mkdir()
    (figures / "specular.png").write_bytes(b"mine")
    refused(run("plot", files / "c.capture", "-o", figures), "specular.png already exists")
    demo = files / "demo"
    demo.mkdir()
    (demo / "notes.txt").write_text("keep")
    refused(run("demo", demo), "not empty", "--force")
    batch = files / "batch"
    batch.mkdir()
    (batch / "c.ggx-aniso.json").write_text("{}")
    refused(run("fit-batch", files / "c.capture", "--models", "ggx-aniso", "-o", batch),
            "c.ggx-aniso.json already exists")
    assert (batch / "c.ggx-aniso.json").read_text() == "{}"


def test_force_replaces_an_output_that_is_not_an_input(files):
    out = files / "e.csv"
    out.write_text("old")
    r = run("eval", files / "m.json", "--csv", files / "d.csv", "-o", out, "--force")
    assert r.exit_code == 0, r.output
    assert out.read_text().startswith("theta_i,phi_i,theta_o,phi_o,r,g,b\n")
    r = run("export-csv", files / "c.capture", "-o", out, "--force")
    assert r.exit_code == 0, r.output
    assert out.read_text().splitlines()[0] == "theta_i,phi_i,theta_o,phi_o,r,g,b"
    assert len(out.read_text().splitlines()) == 3
