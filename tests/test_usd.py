"""USD material export: the layer passes UsdUtils.ComplianceChecker (with MaterialX's own
node definitions registered, so shader input types are really checked), opens with
Usd.Stage.Open, moves with its tables, and its analytic parameters come from a fit."""

import math
import shutil
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.cli import main
from kescl.errors import KesclError
from kescl.models import model_from_dict
from kescl.presets import example_model
from kescl.usd import (export_material, fit_surface, open_pbr_roughness, register_shader_definitions,
                       standard_surface_roughness, write_tables)

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Sdr, Usd, UsdShade, UsdUtils  # noqa: E402

mx = pytest.importorskip("MaterialX", reason="the test extra installs MaterialX")

MTLX_TO_SDF = {"float": Sdf.ValueTypeNames.Float, "color3": Sdf.ValueTypeNames.Color3f,
               "color4": Sdf.ValueTypeNames.Color4f, "integer": Sdf.ValueTypeNames.Int,
               "boolean": Sdf.ValueTypeNames.Bool, "string": Sdf.ValueTypeNames.String,
               "filename": Sdf.ValueTypeNames.Asset, "vector2": Sdf.ValueTypeNames.Float2,
               "vector3": Sdf.ValueTypeNames.Float3, "vector4": Sdf.ValueTypeNames.Float4}
MTLX_NODES = ("ND_standard_surface_surfaceshader", "ND_open_pbr_surface_surfaceshader")
_KEEP = []


def register_materialx_nodes():
    """Sdr definitions of the MaterialX surfaces, from MaterialX's own library.

    usd-core is built without MaterialX, so its Sdr does not know ND_* nodes and
    the checker's type-conformance rule would have nothing to check against.
    """
    if _KEEP:
        return
    doc = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), doc)
    stage = Usd.Stage.CreateInMemory()
    for name in MTLX_NODES:
        nodedef = doc.getNodeDef(name)
        shader = UsdShade.Shader.Define(stage, f"/{name}")
        shader.SetShaderId(name)
        shader.SetSourceAsset(Sdf.AssetPath(nodedef.getSourceUri()), "mtlx")
        for inp in nodedef.getActiveInputs():
            if inp.getType() in MTLX_TO_SDF:
                shader.CreateInput(inp.getName(), MTLX_TO_SDF[inp.getType()])
        out = shader.CreateOutput("out", Sdf.ValueTypeNames.Token)
        out.SetSdrMetadataByKey("renderType", "terminal surface")
        for result in UsdShade.ShaderDefUtils.GetDiscoveryResults(shader, stage.GetRootLayer().identifier):
            Sdr.Registry().AddDiscoveryResult(result)
    _KEEP.append(stage)
    register_shader_definitions()
    for name in MTLX_NODES + ("kescl_fabric",):
        assert Sdr.Registry().GetShaderNodeByIdentifier(name), name


def compliance(path):
    if not hasattr(UsdUtils, "ComplianceChecker"):
        pytest.skip("this usd-core has no UsdUtils.ComplianceChecker (the test extra pins < 26.8)")
    register_materialx_nodes()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        checker = UsdUtils.ComplianceChecker()
        checker.CheckCompliance(str(path))
    return checker.GetErrors(), checker.GetFailedChecks(), checker.GetWarnings()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("usd")
    model = example_model("kes")
    tables = write_tables(model, out / "tables", "satin", ("exr",))
    from models_common import write_aniso
    write_aniso(out / "tables" / "satin.bsdf", model, (4, 8, 4, 8), show_progress=False)
    tables["aniso"] = out / "tables" / "satin.bsdf"
    path = export_material(model, out / "fabric.usda", tables, tint=(0.6, 0.05, 0.05),
                           model_path=out / "tables" / "satin.exr")
    return out, path


def test_layer_passes_the_compliance_checker(exported):
    _, path = exported
    errors, failed, warns = compliance(path)
    assert errors == [] and failed == [] and warns == []


def test_the_checker_does_check_input_types(exported, tmp_path):
    """A wrongly typed standard_surface input is caught (the test can fail)."""
    _, path = exported
    bad = tmp_path / "bad.usda"
    stage = Usd.Stage.Open(str(path))
    std = next(p for p in stage.Traverse() if p.GetName() == "StandardSurface")
    std.RemoveProperty("inputs:specular_roughness")
    UsdShade.Shader(std).CreateInput("specular_roughness", Sdf.ValueTypeNames.Double).Set(0.3)
    stage.GetRootLayer().Export(str(bad))
    for name in ("tables",):
        shutil.copytree(path.parent / name, tmp_path / name, dirs_exist_ok=True)
    _, failed, _ = compliance(bad)
    assert any("specular_roughness" in f and "Incorrect type" in f for f in failed), failed


def test_layer_content(exported):
    out, path = exported
    stage = Usd.Stage.Open(str(path))
    assert stage is not None
    assert stage.GetMetadata("upAxis") == "Y" and stage.GetMetadata("metersPerUnit") == 1.0
    root = stage.GetDefaultPrim()
    material = UsdShade.Material(next(p for p in Usd.PrimRange(root) if p.IsA(UsdShade.Material)))
    shaders = {UsdShade.Shader(p).GetShaderId(): UsdShade.Shader(p)
               for p in Usd.PrimRange(material.GetPrim()) if p.IsA(UsdShade.Shader)}
    assert set(shaders) == {"ND_standard_surface_surfaceshader", "ND_open_pbr_surface_surfaceshader",
                            "UsdPreviewSurface", "kescl_fabric"}
    std = shaders["ND_standard_surface_surfaceshader"]
    for name in ("specular_roughness", "specular_anisotropy", "specular_rotation", "base_color"):
        assert std.GetInput(name).Get() is not None, name
    assert tuple(std.GetInput("base_color").Get()) == pytest.approx((0.6, 0.05, 0.05))  # --tint
    # render contexts: universal -> preview, mtlx -> standard_surface (OpenPBR by variant), kescl
    src = lambda ctx: material.GetSurfaceOutput(ctx).GetConnectedSources()[0][0].source.GetPrim()
    assert src("").GetName() == "PreviewSurface" and src("kescl").GetName() == "KesclFabric"
    assert src("mtlx").GetName() == "StandardSurface"
    material.GetPrim().GetVariantSet("mtlxSurface").SetVariantSelection("open_pbr")
    assert src("mtlx").GetName() == "OpenPBRSurface"
    kes = shaders["kescl_fabric"]
    assert kes.GetInput("exrTable").Get().path == "./tables/satin.exr"  # relative: the package moves
    assert kes.GetInput("anisoTable").Get().path == "./tables/satin.bsdf"
    assert list(kes.GetInput("param:rho_0").Get()) == example_model("kes").params["rho_0"].tolist()


def test_package_moves(exported, tmp_path):
    out, _ = exported
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    errors, failed, _ = compliance(moved / "fabric.usda")  # MissingReferenceChecker resolves assets
    assert errors == [] and failed == []
    stage = Usd.Stage.Open(str(moved / "fabric.usda"))
    kes = next(UsdShade.Shader(p) for p in stage.Traverse() if p.GetName() == "KesclFabric")
    assert kes.GetInput("exrTable").Get().resolvedPath.startswith(str(moved))


def test_fit_recovers_ggx_and_moves_with_the_model():
    ggx = example_model("ggx-aniso")
    fit = fit_surface(ggx)
    assert fit.alpha_x == pytest.approx(0.35, rel=1e-3) and fit.alpha_y == pytest.approx(0.12, rel=1e-3)
    assert fit.eta == pytest.approx(1.57, rel=1e-3)
    np.testing.assert_allclose(fit.diffuse, ggx.params["diffuse"], rtol=1e-3)
    rougher = fit_surface(ggx.with_params(alpha_y=0.5))
    assert rougher.alpha_y == pytest.approx(0.5, rel=1e-3) and rougher.alpha_x == pytest.approx(0.35, rel=1e-3)
    # a KES fabric: sharpen the warp curve and the fitted warp roughness drops
    base = example_model("kes-microfacet")
    params = dict(base.to_dict()["params"])
    params["rho_90"] = [v * math.exp(-0.02 * i * i) for i, v in enumerate(params["rho_90"])]
    sharper = model_from_dict({"model": "kes-microfacet", "params": params})
    a, b = fit_surface(base), fit_surface(sharper)
    assert abs(b.alpha_y - a.alpha_y) > 0.01 or abs(b.alpha_x - a.alpha_x) > 0.01


def test_roughness_mappings_invert_the_materialx_conventions():
    for ax, ay in ((0.35, 0.12), (0.1, 0.4), (0.2, 0.2)):
        r, a, rot = standard_surface_roughness(ax, ay)
        aspect = math.sqrt(1 - a)
        at, ab = r * r / aspect, r * r * aspect          # mx_roughness_anisotropy
        assert (at, ab) == pytest.approx((max(ax, ay), min(ax, ay)), rel=1e-9)
        assert rot == (0.0 if ax >= ay else 0.25)
        r2, a2, axis = open_pbr_roughness(ax, ay)
        at2 = r2 * r2 * math.sqrt(2 / (1 + (1 - a2) ** 2))  # open_pbr_anisotropy
        assert (at2, (1 - a2) * at2) == pytest.approx((max(ax, ay), min(ax, ay)), rel=1e-9)
        assert axis == ("weft" if ax >= ay else "warp")


def test_cli_export_usd(tmp_path):
    model = tmp_path / "satin.json"
    from kescl.presets import example_text
    model.write_text(example_text("kes-microfacet-satin.json"))
    result = CliRunner().invoke(main, ["export-usd", str(model), "-o", str(tmp_path / "out" / "f.usda"),
                                       "--tables", "aniso", "--aniso-shape", "4,8,4,8",
                                       "--tint", "0.6", "0.05", "0.05"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / "f.bsdf").exists()
    errors, failed, _ = compliance(tmp_path / "out" / "f.usda")
    assert errors == [] and failed == []
    bad = CliRunner().invoke(main, ["export-usd", str(model), "-o", str(tmp_path / "g.usda"),
                                    "--tables", "none", "--tint", "2", "0", "0"])
    assert bad.exit_code == 1 and "--tint takes three numbers in [0, 1]" in bad.output
    assert not (tmp_path / "g.usda").exists()


def test_missing_table_is_refused(tmp_path):
    with pytest.raises(KesclError, match="no such table file"):
        export_material(example_model("ggx-aniso"), tmp_path / "x.usda", {"exr": tmp_path / "none.exr"})
