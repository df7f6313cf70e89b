"""`kescl bake`: tables only for kescl materials bound to active, visible geometry; a rerun
makes nothing; a changed model file or option remakes only that material."""

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from kescl.bake import bake
from kescl.cli import main

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdShade  # noqa: E402

EXAMPLES = Path(__file__).parent.parent / "examples"
SMALL = {"bakeTables": "aniso", "bakeAnisoShape": "4,8,4,8"}  # fast tables for the tests


@pytest.fixture
def scene(tmp_path):
    """The example scene, with its kescl materials set to small anisotropic tables."""
    for f in ("scene.usda", "kes-satin.json", "kes-microfacet-satin.json", "kes-twill.json",
              "ggx-aniso.json", "ward-aniso.json"):
        shutil.copy(EXAMPLES / f, tmp_path / f)
    stage = Usd.Stage.Open(str(tmp_path / "scene.usda"))
    for prim in stage.Traverse():
        shader = UsdShade.Shader(prim)
        if shader and shader.GetShaderId() == "kescl_fabric":
            for name, value in SMALL.items():
                shader.GetPrim().CreateAttribute(f"inputs:{name}", pxr.Sdf.ValueTypeNames.String).Set(value)
    stage.Save()
    return tmp_path / "scene.usda"


def tables_in(folder: Path):
    return sorted(p.name for p in folder.rglob("*") if p.suffix in (".bsdf", ".exr", ".binary"))


def test_bakes_only_bound_visible_materials_and_reruns_make_nothing(scene):
    report = bake(scene)
    made = dict(report.made)
    assert set(made) == {"/World/Looks/RedSatin", "/World/Looks/BlackSatin"}
    reasons = dict(report.skipped)
    assert "invisible" in reasons["/World/Looks/Twill"]
    assert "inactive" in reasons["/World/Looks/GgxCloth"]
    assert "not bound" in reasons["/World/Looks/Spare"]
    assert "not a kescl material" in reasons["/World/Looks/Plastic"]
    out = scene.parent / "scene.kescl"
    assert tables_in(out) == ["kes-microfacet-satin.bsdf", "kes-satin.bsdf"]
    stamp = {p: p.stat().st_mtime_ns for p in out.rglob("*")}

    again = bake(scene)
    assert again.made == [] and set(again.up_to_date) == set(made)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == stamp  # nothing rewritten
    assert_baked_layer_fills_the_materials_in(report, scene)


def assert_baked_layer_fills_the_materials_in(report, scene):
    stage = Usd.Stage.Open(str(report.layer))
    material = UsdShade.Material(stage.GetPrimAtPath("/World/Looks/RedSatin"))
    std = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/RedSatin/StandardSurface"))
    assert std.GetShaderId() == "ND_standard_surface_surfaceshader"
    assert tuple(std.GetInput("base_color").Get()) == pytest.approx((0.55, 0.03, 0.04))  # the tint
    assert material.GetSurfaceOutput("mtlx").GetConnectedSources()[0]
    kes = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/RedSatin/KesclFabric"))
    table = kes.GetInput("anisoTable").Get()
    assert table.path.startswith("./scene.kescl/") and Path(table.resolvedPath).exists()
    assert not stage.GetPrimAtPath("/World/Looks/Twill/StandardSurface")  # skipped stays bare
    # the scene itself is untouched
    plain = Usd.Stage.Open(str(scene))
    assert not plain.GetPrimAtPath("/World/Looks/RedSatin/StandardSurface")


def test_changed_model_or_option_remakes_only_that_material(scene):
    bake(scene)
    model = scene.parent / "kes-microfacet-satin.json"
    doc = json.loads(model.read_text())
    doc["params"]["eta"] = 1.4
    model.write_text(json.dumps(doc))
    report = bake(scene)
    assert [m for m, _ in report.made] == ["/World/Looks/BlackSatin"]
    assert report.up_to_date == ["/World/Looks/RedSatin"]

    stage = Usd.Stage.Open(str(scene))
    shader = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/RedSatin/KesclFabric"))
    shader.GetInput("diffuseTint").Set((0.1, 0.2, 0.3))
    stage.Save()
    report = bake(scene)
    assert [m for m, _ in report.made] == ["/World/Looks/RedSatin"]


def test_making_geometry_visible_bakes_its_material(scene):
    bake(scene)
    stage = Usd.Stage.Open(str(scene))
    pxr.UsdGeom.Imageable(stage.GetPrimAtPath("/World/Geometry/Curtain")).MakeVisible()
    stage.Save()
    report = bake(scene)
    assert [m for m, _ in report.made] == ["/World/Looks/Twill"]


def test_cli_bake_reports_and_refuses(scene, tmp_path):
    result = CliRunner().invoke(main, ["bake", str(scene)])
    assert result.exit_code == 0, result.output
    assert "made /World/Looks/RedSatin" in result.output
    assert "skipped /World/Looks/Twill: bound only to invisible" in result.output
    result = CliRunner().invoke(main, ["bake", str(scene)])
    assert "0 made, 2 up to date" in result.output
    missing = CliRunner().invoke(main, ["bake", str(tmp_path / "none.usda")])
    assert missing.exit_code == 1 and "no such scene file" in missing.output
    (scene.parent / "kes-satin.json").unlink()
    gone = CliRunner().invoke(main, ["bake", str(scene)])
    assert gone.exit_code == 1 and "kes-satin.json@: no such model file" in gone.output
    assert "Traceback" not in gone.output
