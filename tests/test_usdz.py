"""`kescl export-usd -o NAME.usdz`: one package holding the layer and its EXR tables."""

from __future__ import annotations

import zipfile

import numpy as np
from click.testing import CliRunner
from pxr import Usd, UsdShade

from kescl.cli import main
from kescl.io.exr import read_exr_table
from kescl.models import load_model
from kescl.presets import example_text
from kescl.tabulate import tabulate_iso
from test_usd import validate


def export(tmp_path, *args):
    model = tmp_path / "satin.json"
    model.write_text(example_text("ggx-aniso.json"))
    return CliRunner().invoke(main, ["export-usd", str(model), *map(str, args)]), model


def test_usdz_holds_the_layer_and_tables_and_nothing_is_left_beside(tmp_path):
    result, model = export(tmp_path, "-o", tmp_path / "fabric.usdz", "--tables", "exr")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fabric.usdz", "satin.json"]
    with zipfile.ZipFile(tmp_path / "fabric.usdz") as z:
        assert z.namelist() == ["fabric.usdc", "fabric.exr"]   # the root layer first
        z.extract("fabric.exr", tmp_path / "out")
    # the table inside is the model's table
    table = read_exr_table(tmp_path / "out" / "fabric.exr")
    np.testing.assert_allclose(table.rgb, tabulate_iso(load_model(model), show_progress=False).rgb,
                               rtol=1e-6, atol=1e-12)
    # the table resolves inside the package; the model is there as its parameters
    stage = Usd.Stage.Open(str(tmp_path / "fabric.usdz"))
    shader = next(UsdShade.Shader(p) for p in stage.Traverse() if p.GetName() == "KesclFabric")
    assert "fabric.usdz[" in shader.GetInput("exrTable").Get().resolvedPath
    assert not shader.GetInput("modelFile")
    params = load_model(model).params
    assert shader.GetInput("param:alpha_x").Get() == params["alpha_x"]


def test_usdz_passes_the_checker_of_the_installed_usd_core(tmp_path):
    result, _ = export(tmp_path, "-o", tmp_path / "fabric.usdz", "--tables", "exr")
    assert result.exit_code == 0, result.output
    report = validate(tmp_path / "fabric.usdz")
    assert report["kescl_fabric_found"] and report["errors"] == []


def test_usdz_refuses_tables_a_package_cannot_hold_and_failures_leave_nothing(tmp_path):
    result, _ = export(tmp_path, "-o", tmp_path / "fabric.usdz", "--tables", "merl,exr")
    assert result.exit_code == 1 and "fabric.usdz: a .usdz package holds only" in result.output
    assert "not merl" in result.output and "Traceback" not in result.output
    result, _ = export(tmp_path, "-o", tmp_path / "fabric.usdz", "--tables", "exr", "--tint", "2", "0", "0")
    assert result.exit_code == 1 and "--tint" in result.output and "Traceback" not in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["satin.json"]
