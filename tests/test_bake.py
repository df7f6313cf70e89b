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
    return small_scene(tmp_path)


def small_scene(folder):
    """The example scene copied into ``folder``, its kescl materials set to small anisotropic tables."""
    for f in ("scene.usda", "kes-satin.json", "kes-microfacet-satin.json", "kes-twill.json",
              "ggx-aniso.json", "ward-aniso.json"):
        shutil.copy(EXAMPLES / f, folder / f)
    stage = Usd.Stage.Open(str(folder / "scene.usda"))
    for prim in stage.Traverse():
        shader = UsdShade.Shader(prim)
        if shader and shader.GetShaderId() == "kescl_fabric":
            for name, value in SMALL.items():
                shader.GetPrim().CreateAttribute(f"inputs:{name}", pxr.Sdf.ValueTypeNames.String).Set(value)
    stage.Save()
    return folder / "scene.usda"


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


def test_grazing_cap_is_applied_recorded_and_part_of_the_hash(scene):
    from kescl.energy import energy, renderable
    from kescl.models import load_model

    res = CliRunner().invoke(main, ["bake", str(scene), "--grazing-cap", "auto"])
    assert res.exit_code == 0, res.output
    capped, note = renderable(load_model(scene.parent / "kes-satin.json"), "auto")
    assert energy(capped).max_albedo <= 1.0
    # the kes material is capped (no albedo warning for it), the kes-microfacet one is as it was
    assert f"[grazing cap cos_floor = {note['grazing_cap']:.4g}]" in res.output
    red = next(line for line in res.output.splitlines() if line.startswith("made /World/Looks/RedSatin"))
    black = next(line for line in res.output.splitlines() if line.startswith("made /World/Looks/BlackSatin"))
    assert "grazing cap" in red and "grazing cap" not in black
    assert not any("RedSatin" in line and "albedo reaches" in line for line in res.output.splitlines())
    stage = Usd.Stage.Open(str(scene.parent / "scene.baked.usda"))
    mat = stage.GetPrimAtPath("/World/Looks/RedSatin")
    assert mat.GetCustomDataByKey("kescl:grazingCap") == pytest.approx(note["grazing_cap"])
    assert tuple(mat.GetCustomDataByKey("kescl:specularFactor")) == pytest.approx(note["specular_factor"])
    kes = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/RedSatin/KesclFabric"))
    assert kes.GetInput("param:cos_floor").Get() == pytest.approx(note["grazing_cap"])
    assert stage.GetPrimAtPath("/World/Looks/BlackSatin").GetCustomDataByKey("kescl:grazingCap") is None
    manifest = json.loads((scene.parent / "scene.kescl" / "World.Looks.RedSatin" / "bake.json").read_text())
    assert manifest["grazing_cap"]["grazing_cap"] == pytest.approx(note["grazing_cap"])

    # the same cap again: nothing made; no cap: only the kes material is remade, uncapped
    assert bake(scene, grazing_cap="auto").made == []
    del stage, mat, kes       # USD keeps an open layer in memory: read the rewritten one afresh
    report = bake(scene)
    assert [m for m, _ in report.made] == ["/World/Looks/RedSatin"]
    stage = Usd.Stage.Open(str(scene.parent / "scene.baked.usda"))
    assert stage.GetPrimAtPath("/World/Looks/RedSatin").GetCustomDataByKey("kescl:grazingCap") is None
    bad = CliRunner().invoke(main, ["bake", str(scene), "--grazing-cap", "2"])
    assert bad.exit_code == 1 and "--grazing-cap takes 'auto' or a number in [1e-4, 1]" in bad.output
    assert "Traceback" not in bad.output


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


# --- scenes built here, one per rule ---------------------------------------------------

from pxr import Sdf, UsdGeom  # noqa: E402

FAST = {"bakeTables": "aniso", "bakeAnisoShape": "4,8,4,8"}


def kescl_material(stage, path, model="./ggx-aniso.json", **inputs):
    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/KesclFabric")
    shader.SetShaderId("kescl_fabric")
    shader.CreateInput("modelFile", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(model))
    for name, value in {**FAST, **inputs}.items():
        shader.CreateInput(name, Sdf.ValueTypeNames.String).Set(value)
    material.CreateSurfaceOutput("kescl").ConnectToSource(shader.CreateOutput("surface", Sdf.ValueTypeNames.Token))
    return material


def preview_material(stage, path):
    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/Preview")
    shader.SetShaderId("UsdPreviewSurface")
    material.CreateSurfaceOutput().ConnectToSource(shader.CreateOutput("surface", Sdf.ValueTypeNames.Token))
    return material


def mesh(stage, path, material=None, purpose="", render_purpose=None):
    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 1, 0)])
    m.CreateFaceVertexCountsAttr([3])
    m.CreateFaceVertexIndicesAttr([0, 1, 2])
    if render_purpose:
        m.CreatePurposeAttr(render_purpose)
    if material is not None:
        UsdShade.MaterialBindingAPI.Apply(m.GetPrim()).Bind(material, materialPurpose=purpose)
    return m


def new_scene(folder: Path, name="scene.usda"):
    shutil.copy(EXAMPLES / "ggx-aniso.json", folder / "ggx-aniso.json")
    stage = Usd.Stage.CreateNew(str(folder / name))
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    return stage


def test_material_purpose_follows_compute_bound_material(tmp_path):
    stage = new_scene(tmp_path)
    full, preview, anyp = (kescl_material(stage, f"/World/Looks/{n}") for n in ("Full", "Preview", "Any"))
    mesh(stage, "/World/A", full, UsdShade.Tokens.full)
    mesh(stage, "/World/B", preview, UsdShade.Tokens.preview)
    mesh(stage, "/World/C", anyp)
    stage.Save()
    report = bake(tmp_path / "scene.usda")
    assert {m for m, _ in report.made} == {"/World/Looks/Full", "/World/Looks/Any"}
    assert "not bound to any geometry for material purpose full" in dict(report.skipped)["/World/Looks/Preview"]
    again = bake(tmp_path / "scene.usda", purpose="preview")
    assert [m for m, _ in again.made] == ["/World/Looks/Preview"] and again.up_to_date == ["/World/Looks/Any"]
    assert "/World/Looks/Full" in dict(again.skipped)


def test_guide_and_proxy_geometry_do_not_count_unless_asked(tmp_path):
    stage = new_scene(tmp_path)
    mesh(stage, "/World/Render", kescl_material(stage, "/World/Looks/Render"), render_purpose="render")
    mesh(stage, "/World/Guide", kescl_material(stage, "/World/Looks/Guide"), render_purpose="guide")
    proxy = kescl_material(stage, "/World/Looks/Proxy")
    UsdGeom.Xform.Define(stage, "/World/ProxyGroup").CreatePurposeAttr("proxy")   # inherited purpose
    mesh(stage, "/World/ProxyGroup/Mesh", proxy)
    stage.Save()
    report = bake(tmp_path / "scene.usda")
    assert [m for m, _ in report.made] == ["/World/Looks/Render"]
    skipped = dict(report.skipped)
    assert "bound only to purpose guide (/World/Guide)" in skipped["/World/Looks/Guide"]
    assert "purpose proxy (/World/ProxyGroup/Mesh)" in skipped["/World/Looks/Proxy"]
    asked = bake(tmp_path / "scene.usda", include_purposes=("guide",))
    assert [m for m, _ in asked.made] == ["/World/Looks/Guide"]


def write_chair_asset(folder: Path):
    """An asset whose kescl material lives inside it (relative model path, as assets ship)."""
    (folder / "assets").mkdir()
    shutil.copy(EXAMPLES / "ggx-aniso.json", folder / "assets" / "chair-fabric.json")
    asset = Usd.Stage.CreateNew(str(folder / "assets" / "chair.usda"))
    root = UsdGeom.Xform.Define(asset, "/Chair")
    asset.SetDefaultPrim(root.GetPrim())
    mesh(asset, "/Chair/Geom/Seat", kescl_material(asset, "/Chair/Looks/Upholstery", "./chair-fabric.json"))
    asset.Save()


def test_instanced_material_is_baked_once_and_reaches_every_instance(tmp_path):
    write_chair_asset(tmp_path)
    stage = new_scene(tmp_path)
    for k in (1, 2, 3):
        chair = stage.DefinePrim(f"/World/Chair_{k}")
        chair.GetReferences().AddReference("./assets/chair.usda")
        chair.SetInstanceable(True)
    stage.Save()
    report = bake(tmp_path / "scene.usda")
    assert [m for m, _ in report.made] == ["/World/Chair_1/Looks/Upholstery"]
    assert report.instanced["/World/Chair_1/Looks/Upholstery"] == [f"/World/Chair_{k}" for k in (1, 2, 3)]
    assert "instanced: baked once for 3 instances" in "\n".join(report.lines())
    baked = Usd.Stage.Open(str(report.layer))
    assert len(baked.GetPrototypes()) == 1                      # still one shared prototype
    for k in (1, 2, 3):
        std = baked.GetPrimAtPath(f"/World/Chair_{k}/Looks/Upholstery/StandardSurface")
        assert std and UsdShade.Shader(std).GetShaderId() == "ND_standard_surface_surfaceshader"
        kes = UsdShade.Shader(baked.GetPrimAtPath(f"/World/Chair_{k}/Looks/Upholstery/KesclFabric"))
        assert Path(kes.GetInput("anisoTable").Get().resolvedPath).exists()
    out = tmp_path / "scene.kescl"
    stamp = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    again = bake(tmp_path / "scene.usda")
    assert again.made == [] and again.up_to_date == ["/World/Chair_1/Looks/Upholstery"]
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == stamp


def test_collection_bindings_count(tmp_path):
    stage = new_scene(tmp_path)
    material = kescl_material(stage, "/World/Looks/Sofa")
    mesh(stage, "/World/Set/Sofa")
    mesh(stage, "/World/Set/Lamp")
    group = stage.GetPrimAtPath("/World/Set")
    coll = Usd.CollectionAPI.Apply(group, "fabrics")
    coll.CreateIncludesRel().AddTarget("/World/Set/Sofa")
    UsdShade.MaterialBindingAPI.Apply(group).Bind(coll, material, bindingName="fabrics")
    stage.Save()
    report = bake(tmp_path / "scene.usda")
    assert [m for m, _ in report.made] == ["/World/Looks/Sofa"]


def test_variants_bake_the_current_selection(tmp_path):
    stage = new_scene(tmp_path)
    red, blue = kescl_material(stage, "/World/Looks/Red"), kescl_material(stage, "/World/Looks/Blue")
    cushion = UsdGeom.Mesh.Define(stage, "/World/Cushion").GetPrim()
    vset = cushion.GetVariantSets().AddVariantSet("look")
    for name, material in (("red", red), ("blue", blue)):
        vset.AddVariant(name)
        vset.SetVariantSelection(name)
        with vset.GetVariantEditContext():
            UsdShade.MaterialBindingAPI.Apply(cushion).Bind(material)
    vset.SetVariantSelection("blue")
    stage.Save()
    report = bake(tmp_path / "scene.usda")
    assert [m for m, _ in report.made] == ["/World/Looks/Blue"]
    assert "not bound" in dict(report.skipped)["/World/Looks/Red"]
    vset.SetVariantSelection("red")
    stage.Save()
    assert [m for m, _ in bake(tmp_path / "scene.usda").made] == ["/World/Looks/Red"]


def test_folder_names_never_collide(tmp_path):
    stage = new_scene(tmp_path)
    mesh(stage, "/World/A", kescl_material(stage, "/World/Looks/x_Satin"))
    mesh(stage, "/World/B", kescl_material(stage, "/World/Looks_x/Satin"))
    stage.Save()
    report = bake(tmp_path / "scene.usda")
    folders = report.folders
    assert folders["/World/Looks/x_Satin"] != folders["/World/Looks_x/Satin"]
    assert "[folder World.Looks.x_Satin]" in "\n".join(report.lines())
    again = bake(tmp_path / "scene.usda")
    assert again.made == [] and len(again.up_to_date) == 2
    from kescl.bake_manifest import FOLDER_NAME_MAX, folder_name
    deep = "/" + "/".join(["Scope"] * 40) + "/Mat"
    assert len(folder_name(deep)) <= FOLDER_NAME_MAX and folder_name(deep) != folder_name(deep + "2")


# --- bad scenes: one sentence, a non-zero exit, nothing half-made -------------------------

def run_bake(*args):
    result = CliRunner().invoke(main, ["bake", *map(str, args)])
    assert "Traceback" not in result.output, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    return result


@pytest.mark.parametrize("content", [b"", b"#usda 1.0\n(\n  garbage", b"\x00\x01\x02 not a layer"])
def test_unreadable_scene_is_one_sentence(tmp_path, content):
    scene = tmp_path / "scene.usda"
    scene.write_bytes(content)
    result = run_bake(scene)
    assert result.exit_code == 1
    assert "scene.usda: USD cannot read this file as a scene" in result.output
    assert not (tmp_path / "scene.baked.usda").exists() and not (tmp_path / "scene.kescl").exists()


def one_material_scene(tmp_path, **inputs):
    stage = new_scene(tmp_path)
    material = kescl_material(stage, "/World/Looks/Fabric", **inputs)
    mesh(stage, "/World/Drape", material)
    return stage


def test_mistyped_model_file_is_one_sentence(tmp_path):
    stage = one_material_scene(tmp_path)
    shader = stage.GetPrimAtPath("/World/Looks/Fabric/KesclFabric")
    shader.RemoveProperty("inputs:modelFile")
    shader.CreateAttribute("inputs:modelFile", Sdf.ValueTypeNames.String).Set("./ggx-aniso.json")
    stage.Save()
    result = run_bake(tmp_path / "scene.usda")
    assert result.exit_code == 1
    assert "inputs:modelFile is a string, not an asset" in result.output


def test_out_folder_that_is_a_file_is_one_sentence(tmp_path):
    one_material_scene(tmp_path).Save()
    (tmp_path / "scene.kescl").write_text("not a folder")
    result = run_bake(tmp_path / "scene.usda")
    assert result.exit_code == 1 and "scene.kescl: exists and is not a folder" in result.output
    assert (tmp_path / "scene.kescl").read_text() == "not a folder"


def test_device_files_are_never_read(tmp_path):
    one_material_scene(tmp_path).Save()
    stage = Usd.Stage.Open(str(tmp_path / "scene.usda"))
    stage.GetPrimAtPath("/World/Looks/Fabric/KesclFabric").GetAttribute("inputs:modelFile").Set(
        Sdf.AssetPath("/dev/zero"))
    stage.Save()
    for extra in ((), ("--allow-outside",)):
        result = run_bake(tmp_path / "scene.usda", *extra)
        assert result.exit_code == 1 and "is not a regular file" in result.output, result.output


def test_model_paths_stay_in_the_scene_tree_unless_allowed(tmp_path):
    inside = tmp_path / "project"
    inside.mkdir()
    shutil.copy(EXAMPLES / "ggx-aniso.json", tmp_path / "outside.json")
    stage = one_material_scene(inside, model="../outside.json")
    stage.Save()
    refused = run_bake(inside / "scene.usda")
    assert refused.exit_code == 1 and "outside the scene's folder" in refused.output
    assert "--allow-outside" in refused.output
    allowed = run_bake(inside / "scene.usda", "--allow-outside")
    assert allowed.exit_code == 0 and "made /World/Looks/Fabric" in allowed.output


@pytest.mark.parametrize("shape, message", [
    ("90,1000000,90,180", "asks for 1,458,000,000,000 cells, more than a bake makes"),
    ("4,8,0,8", "needs at least 2 cells per axis"),
    ("4,8,8", "takes 4 integers"),
])
def test_table_shapes_from_the_scene_are_bounded(tmp_path, shape, message):
    one_material_scene(tmp_path, bakeAnisoShape=shape).Save()
    result = run_bake(tmp_path / "scene.usda")
    assert result.exit_code == 1 and message in result.output, result.output
    assert not any((tmp_path / "scene.kescl").rglob("*.bsdf"))


def test_one_failing_material_does_not_stop_the_others(tmp_path):
    stage = new_scene(tmp_path)
    mesh(stage, "/World/A", kescl_material(stage, "/World/Looks/Good"))
    mesh(stage, "/World/B", kescl_material(stage, "/World/Looks/Bad", bakeTables="merl,bogus"))
    stage.Save()
    result = run_bake(tmp_path / "scene.usda")
    assert result.exit_code == 1
    assert "made /World/Looks/Good" in result.output
    assert "failed /World/Looks/Bad: /World/Looks/Bad/KesclFabric: inputs:bakeTables names unknown" in result.output
    baked = Usd.Stage.Open(str(tmp_path / "scene.baked.usda"))
    assert baked.GetPrimAtPath("/World/Looks/Good/StandardSurface")
    assert not baked.GetPrimAtPath("/World/Looks/Bad/StandardSurface")


# --- a scene shaped like a real asset scene ---------------------------------------------

BLOCKS = ("dirt", "grass", "gold", "iron", "diamond", "quartz", "prismarine", "piston", "rail", "lava",
          "glass", "fern", "sunflower", "pillar", "powered_rail", "rail_corner")


@pytest.fixture
def asset_scene(tmp_path):
    """Dozens of meshes and materials in nested scopes, a referenced sub-asset used as three
    instances, a plain reference, subsets, purposes (render/proxy pair, guide) and the other
    reasons a material is not baked. Returns (scene path, the materials bake must make)."""
    write_chair_asset(tmp_path)
    curtain = Usd.Stage.CreateNew(str(tmp_path / "assets" / "curtain.usda"))
    curtain.SetDefaultPrim(UsdGeom.Xform.Define(curtain, "/Curtain").GetPrim())
    shutil.copy(EXAMPLES / "ggx-aniso.json", tmp_path / "assets" / "velvet.json")
    mesh(curtain, "/Curtain/Geom/Panel", kescl_material(curtain, "/Curtain/Looks/Velvet", "./velvet.json"))
    curtain.Save()

    stage = new_scene(tmp_path, "McScene.usda")
    root = UsdGeom.Xform.Define(stage, "/McScene").GetPrim()
    Usd.ModelAPI(root).SetKind("assembly")
    stage.SetDefaultPrim(root)
    looks = {b: preview_material(stage, f"/McScene/Looks/Blocks/{b}") for b in BLOCKS}
    for k, b in enumerate(BLOCKS):                                # 16 block meshes in 4 nested groups
        mesh(stage, f"/McScene/Geom/Terrain/Group_{k % 4}/Block_{k}", looks[b])
    fabrics = {n: kescl_material(stage, f"/McScene/Looks/Fabrics/{n}")
               for n in ("Banner", "Carpet", "Flag", "Tent", "Spare", "Hidden", "Sketch")}
    mesh(stage, "/McScene/Geom/Props/Banner", fabrics["Banner"])
    carpet = mesh(stage, "/McScene/Geom/Props/Carpet")
    for half, material in (("edge", looks["gold"]), ("field", fabrics["Carpet"])):   # subset bindings
        subset = UsdGeom.Subset.Define(stage, f"/McScene/Geom/Props/Carpet/{half}")
        subset.CreateElementTypeAttr("face")
        subset.CreateIndicesAttr([0])
        subset.CreateFamilyNameAttr("materialBind")
        UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(material)
    mesh(stage, "/McScene/Geom/Props/Flag", fabrics["Flag"], UsdShade.Tokens.full)
    tent = UsdGeom.Xform.Define(stage, "/McScene/Geom/Props/Tent")
    mesh(stage, "/McScene/Geom/Props/Tent/render", fabrics["Tent"], render_purpose="render")
    mesh(stage, "/McScene/Geom/Props/Tent/proxy", looks["dirt"], render_purpose="proxy")
    mesh(stage, "/McScene/Geom/Props/Hidden", fabrics["Hidden"]).MakeInvisible()
    mesh(stage, "/McScene/Geom/Guides/Sketch", fabrics["Sketch"], render_purpose="guide")
    assert tent
    for k in (1, 2, 3):
        chair = stage.DefinePrim(f"/McScene/Geom/Furniture/Chair_{k}")
        chair.GetReferences().AddReference("./assets/chair.usda")
        chair.SetInstanceable(True)
    stage.DefinePrim("/McScene/Geom/Furniture/Curtain").GetReferences().AddReference("./assets/curtain.usda")
    stage.Save()
    expected = {"/McScene/Looks/Fabrics/Banner", "/McScene/Looks/Fabrics/Carpet", "/McScene/Looks/Fabrics/Flag",
                "/McScene/Looks/Fabrics/Tent", "/McScene/Geom/Furniture/Chair_1/Looks/Upholstery",
                "/McScene/Geom/Furniture/Curtain/Looks/Velvet"}
    return tmp_path / "McScene.usda", expected


def test_asset_scene_every_material_baked_or_listed(asset_scene):
    scene, expected = asset_scene
    stage = Usd.Stage.Open(str(scene))
    meshes = [p for p in Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies())
              if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) >= 24
    report = bake(scene, scheduler=None, workers=2)
    assert report.failed == []
    assert {m for m, _ in report.made} == expected
    listed = [m for m, _ in report.made] + report.up_to_date + [p for p, _ in report.skipped]
    assert len(listed) == len(set(listed)) == len(BLOCKS) + 7 + 2   # every material exactly once
    skipped = dict(report.skipped)
    assert "invisible" in skipped["/McScene/Looks/Fabrics/Hidden"]
    assert "purpose guide" in skipped["/McScene/Looks/Fabrics/Sketch"]
    assert "not bound" in skipped["/McScene/Looks/Fabrics/Spare"]
    assert "not a kescl material" in skipped["/McScene/Looks/Blocks/gold"]
    assert len(report.instanced["/McScene/Geom/Furniture/Chair_1/Looks/Upholstery"]) == 3
    again = bake(scene)
    assert again.made == [] and set(again.up_to_date) == expected


def test_bake_on_a_dask_scheduler_reports_the_broken_material_and_completes_the_rest(tmp_path):
    import logging

    from dask.distributed import LocalCluster

    stage = new_scene(tmp_path)
    (tmp_path / "broken.json").write_text('{"model": "no-such-model", "params": {}}')
    names = [f"Fabric_{k}" for k in range(6)]
    for k, name in enumerate(names):
        mesh(stage, f"/World/Geom/M{k}", kescl_material(stage, f"/World/Looks/{name}"))
    mesh(stage, "/World/Geom/Broken", kescl_material(stage, "/World/Looks/Broken", "./broken.json"))
    stage.Save()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        result = run_bake(tmp_path / "scene.usda", "--scheduler", cluster.scheduler_address)
        assert result.exit_code == 1
        for name in names:
            assert f"made /World/Looks/{name}" in result.output
        assert "failed /World/Looks/Broken:" in result.output and "no-such-model" in result.output
        assert "1 material(s) failed to bake" in result.output
        again = run_bake(tmp_path / "scene.usda", "--scheduler", cluster.scheduler_address)
    assert "0 made, 6 up to date, 1 failed" in again.output
    baked = Usd.Stage.Open(str(tmp_path / "scene.baked.usda"))
    assert all(baked.GetPrimAtPath(f"/World/Looks/{n}/StandardSurface") for n in names)


def test_unreachable_scheduler_is_one_sentence(tmp_path):
    one_material_scene(tmp_path).Save()
    result = run_bake(tmp_path / "scene.usda", "--scheduler", "tcp://127.0.0.1:9")
    assert result.exit_code == 1 and "cannot reach the Dask scheduler tcp://127.0.0.1:9" in result.output


@pytest.mark.parametrize("reference", ["absolute", "climbing"])
def test_absolute_and_climbing_model_paths_are_outside_the_tree(tmp_path, reference):
    """The issue's @../../../../etc/passwd@ and absolute asset paths: refused as outside the
    scene's folder before anything is read, whatever the file; read with --allow-outside."""
    inside = tmp_path / "project" / "shots"
    inside.mkdir(parents=True)
    outside = tmp_path / "outside.json"
    shutil.copy(EXAMPLES / "ggx-aniso.json", outside)
    model = str(outside) if reference == "absolute" else "../" * len(inside.parts) + str(outside).lstrip("/")
    one_material_scene(inside, model=model).Save()
    refused = run_bake(inside / "scene.usda")
    assert refused.exit_code == 1 and "outside the scene's folder" in refused.output, refused.output
    assert not (inside / "scene.kescl").exists() and not (inside / "scene.baked.usda").exists()
    allowed = run_bake(inside / "scene.usda", "--allow-outside")
    assert allowed.exit_code == 0 and "made /World/Looks/Fabric" in allowed.output, allowed.output
