"""USD material export: the layer passes the checker of the installed usd-core (UsdValidation,
or UsdUtils.ComplianceChecker where it exists), run in a fresh process that knows kescl's
shader only through the plugin folder and MaterialX's surfaces through MaterialX's own
definitions (so input types are really checked); it opens, moves with its tables, and its
analytic parameters come from a fit."""

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.cli import main
from kescl.errors import KesclError
from kescl.models import model_from_dict
from kescl.presets import example_model
from kescl.standin import (fit_ggx, fit_metrics, fit_surface, open_pbr_roughness,
                            standard_surface_roughness)
from kescl.usd import export_material, write_tables
from kescl.usdplugin import plugin_environment

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdShade, UsdUtils  # noqa: E402

mx = pytest.importorskip("MaterialX", reason="the test extra installs MaterialX")

VALIDATE = Path(__file__).parent / "usd_validate.py"
EXAMPLES_DIR = Path(__file__).parent.parent / "examples"


def plugin_env(with_plugin=True):
    """A clean environment for a USD process that knows kescl only through its plugin folder."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PXR_", "PYTHONPATH"))}
    if with_plugin:
        env.update(plugin_environment())
    return env


def validate(*paths, with_plugin=True):
    """Run usd-core's checker on ``paths`` in a fresh process that does not import kescl."""
    proc = subprocess.run([sys.executable, str(VALIDATE), *map(str, paths)], env=plugin_env(with_plugin),
                          capture_output=True, text=True, timeout=300, cwd=str(Path(paths[0]).parent))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["kescl_imported"] is False
    return report


def compliance(path):
    report = validate(path)
    assert report["kescl_fabric_found"]
    return report["errors"]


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


def test_layer_passes_the_checker_of_the_installed_usd_core(exported):
    _, path = exported
    report = validate(path)
    expected = "UsdUtils.ComplianceChecker" if hasattr(UsdUtils, "ComplianceChecker") else "UsdValidation"
    assert report["checker"] == expected
    assert report["errors"] == []


def test_a_fresh_process_finds_kescl_fabric_through_the_plugin_folder(exported):
    """Without the plugin settings the checker rejects the kescl shader: the settings are what works."""
    _, path = exported
    bare = validate(path, with_plugin=False)
    assert not bare["kescl_fabric_found"]
    assert any("kescl_fabric" in e for e in bare["errors"]), bare
    probe = ("from pxr import Sdr, Plug; import sys; n = Sdr.Registry().GetShaderNodeByIdentifier('kescl_fabric'); "
             "print(bool(n), sorted(n.GetShaderInputNames()) if n else [], "
             "bool(Plug.Registry().GetPluginWithName('kescl')), 'kescl' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", probe], env=plugin_env(), capture_output=True, text=True,
                         timeout=120, cwd=str(path.parent)).stdout.strip().splitlines()[-1]
    assert out.startswith("True [") and "'modelFile'" in out and out.endswith("True False")
    # PXR_PLUGINPATH_NAME alone registers the plugin but, in usd-core, no discovery reads its
    # definition (formats/usd-material.md says why); a usd-core that changes this fails here
    only_plugin_path = {**plugin_env(with_plugin=False), "PXR_PLUGINPATH_NAME": plugin_environment()["PXR_PLUGINPATH_NAME"]}
    out = subprocess.run([sys.executable, "-c", probe], env=only_plugin_path, capture_output=True, text=True,
                         timeout=120, cwd=str(path.parent)).stdout.strip().splitlines()[-1]
    assert out == "False [] True False"


def test_usd_plugin_path_command_prints_the_folder():
    result = CliRunner().invoke(main, ["usd-plugin-path"])
    folder = Path(result.output.strip())
    assert result.exit_code == 0 and (folder / "plugInfo.json").exists() and (folder / "kescl_fabric.usda").exists()
    env = CliRunner().invoke(main, ["usd-plugin-path", "--env"]).output
    for name in plugin_environment():
        assert f"export {name}=" in env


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
    errors = compliance(bad)
    assert any("specular_roughness" in f and "Incorrect type" in f for f in errors), errors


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
    # the stand-in's error, in readable metrics, on the material and in the layer's customData
    record = material.GetPrim().GetCustomDataByKey("kescl:surfaceFit")
    assert 0 < record["median_rel_error"] <= record["p90_rel_error"] and record["rms_decades"] > 0
    assert record["lobes"].startswith("diffuse,specular")
    layer_record = stage.GetRootLayer().customLayerData["kescl"]["standIns"][str(material.GetPath())]
    assert layer_record["median_rel_error"] == record["median_rel_error"]
    # what standard_surface holds is what kescl.materialx evaluated
    assert std.GetInput("specular_IOR").Get() == pytest.approx(record["eta"], rel=1e-6)


def test_open_pbr_error_is_that_of_the_network_the_layer_holds(tmp_path):
    """The OpenPBR variant's recorded error is what MaterialX's OpenPBR graph (kescl.materialx) gives
    for the inputs and tangents read back from the layer."""
    from kescl.materialx import open_pbr_surface_brdf
    from kescl.standin import fit_directions

    model = example_model("kes-microfacet")
    path = export_material(model, tmp_path / "m.usda")
    stage = Usd.Stage.Open(str(path))
    material = next(p for p in stage.Traverse() if p.IsA(UsdShade.Material))
    pbr = UsdShade.Shader(material.GetChild("OpenPBRSurface"))
    values = {i.GetBaseName(): (tuple(i.Get()) if hasattr(i.Get(), "__len__") else i.Get()) for i in pbr.GetInputs()}
    tangents = (material.GetCustomDataByKey("kescl:openPbrTangent"),
                material.GetCustomDataByKey("kescl:openPbrCoatTangent") or "weft")
    wi, wo = fit_directions()
    measured = fit_metrics(open_pbr_surface_brdf(values, wi, wo, *tangents), model.reference(wi, wo))
    record = material.GetCustomDataByKey("kescl:surfaceFit")
    assert record["open_pbr_median_rel_error"] == pytest.approx(measured["median_rel"], abs=1e-4)
    assert record["open_pbr_p90_rel_error"] == pytest.approx(measured["p90_rel"], abs=1e-4)
    info = CliRunner().invoke(main, ["info", str(path)])
    assert "OpenPBR variant (mapped from those lobes): median relative error" in info.output


def test_package_moves(exported, tmp_path):
    out, _ = exported
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    assert compliance(moved / "fabric.usda") == []  # the missing-reference check resolves assets
    stage = Usd.Stage.Open(str(moved / "fabric.usda"))
    kes = next(UsdShade.Shader(p) for p in stage.Traverse() if p.GetName() == "KesclFabric")
    assert kes.GetInput("exrTable").Get().resolvedPath.startswith(str(moved))


def test_ggx_seed_fit_recovers_ggx_and_moves_with_the_model():
    ggx = example_model("ggx-aniso")
    params, err = fit_ggx(ggx)
    assert params["alpha_x"] == pytest.approx(0.35, rel=1e-3) and params["alpha_y"] == pytest.approx(0.12, rel=1e-3)
    assert params["eta"] == pytest.approx(1.57, rel=1e-3) and err < 1e-4
    np.testing.assert_allclose(params["diffuse"], ggx.params["diffuse"], rtol=1e-3)
    rougher, _ = fit_ggx(ggx.with_params(alpha_y=0.5))
    assert rougher["alpha_y"] == pytest.approx(0.5, rel=1e-3) and rougher["alpha_x"] == pytest.approx(0.35, rel=1e-3)


class NetworkModel:
    """A 'model' that is a standard_surface network itself: the fit must find it again."""

    name = "standard_surface"

    def __init__(self, inputs):
        self.inputs = inputs

    def reference(self, wi, wo):
        from kescl.materialx import standard_surface_brdf
        return standard_surface_brdf(self.inputs, wi, wo)


def test_stand_in_recovers_a_two_lobe_network_and_keeps_the_coat():
    """Weft lobe as specular, warp lobe as coat: the fit keeps the coat and finds both families."""
    truth = {"base": 1.0, "base_color": (0.3, 0.05, 0.05), "specular": 1.0, "specular_color": (1, 1, 1),
             "specular_IOR": 1.55, "specular_roughness": 0.35, "specular_anisotropy": 0.7,
             "specular_rotation": 0.0, "coat": 0.8, "coat_color": (1, 1, 1), "coat_IOR": 1.55,
             "coat_roughness": 0.25, "coat_anisotropy": 0.8, "coat_rotation": 0.25}
    fit = fit_surface(NetworkModel(truth))
    assert "coat" in fit.lobes and fit.lobes["coat"] > 0.05
    assert fit.metrics["median_rel"] < 0.02
    (sx, sy), (cx, cy) = fit.lobe_alphas("specular"), fit.lobe_alphas("coat")
    assert (sx > sy) != (cx > cy)            # one lobe per fibre family, at right angles
    assert 1.45 < fit.eta < 1.65
    # the OpenPBR variant draws the same network: its mapping undoes OpenPBR's IOR-ratio rule (a coat
    # of the specular's own eta would cancel that lobe: 45% median error), its coat roughening
    # (the coat is the smoother lobe here) and darkening
    assert fit.open_pbr_metrics["median_rel"] < 0.01, fit.open_pbr_metrics


def test_stand_in_on_a_kes_fabric_keeps_eta_sensible_and_reports_its_error():
    fit = fit_surface(example_model("kes"))
    assert 1.3 < fit.eta < 2.0                       # the prior, not the bound (2.9)
    m = fit.metrics
    assert 0 < m["median_rel"] <= m["p90_rel"] and m["rms_decades"] > 0
    assert (fit.warning() is not None) == (m["median_rel"] > 0.25)


def test_fit_metrics_read_as_relative_errors():
    ref = np.array([[1.0, 2.0, 4.0], [1.0, 1.0, 1.0]])
    m = fit_metrics(ref * 1.1, ref)
    assert m["median_rel"] == pytest.approx(0.1) and m["p90_rel"] == pytest.approx(0.1)
    assert m["rms_decades"] == pytest.approx(math.log10(1.1), rel=2e-3)   # the 1e-3 floor shifts it a little
    black = fit_metrics(np.array([[0.0, 1e-9, 2.0]]), np.array([[0.0, 0.0, 2.0]]))
    assert black["median_rel"] == pytest.approx(0.0, abs=1e-6)           # below the floor reads as black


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
    assert compliance(tmp_path / "out" / "f.usda") == []
    bad = CliRunner().invoke(main, ["export-usd", str(model), "-o", str(tmp_path / "g.usda"),
                                    "--tables", "none", "--tint", "2", "0", "0"])
    assert bad.exit_code == 1 and "--tint takes three numbers in [0, 1]" in bad.output
    assert not (tmp_path / "g.usda").exists()


def test_export_usd_records_the_grazing_cap(tmp_path):
    from kescl.energy import renderable

    src = EXAMPLES_DIR / "kes-satin.json"
    result = CliRunner().invoke(main, ["export-usd", str(src), "-o", str(tmp_path / "c.usda"), "--tables", "none",
                                       "--grazing-cap", "auto"])
    assert result.exit_code == 0, result.output
    _, note = renderable(example_model("kes"), "auto")
    stage = Usd.Stage.Open(str(tmp_path / "c.usda"))
    mat = stage.GetPrimAtPath("/Kes_satin/Materials/Kes_satin")
    assert mat.GetCustomDataByKey("kescl:grazingCap") == pytest.approx(note["grazing_cap"])
    assert tuple(mat.GetCustomDataByKey("kescl:specularFactor")) == pytest.approx(note["specular_factor"])
    kes = UsdShade.Shader(stage.GetPrimAtPath("/Kes_satin/Materials/Kes_satin/KesclFabric"))
    assert kes.GetInput("param:cos_floor").Get() == pytest.approx(note["grazing_cap"])
    info = CliRunner().invoke(main, ["info", str(tmp_path / "c.usda")])
    assert f"grazing cap: cos_floor = {note['grazing_cap']:.4g}" in info.output
    # without the cap the layer says nothing of one
    plain = CliRunner().invoke(main, ["export-usd", str(src), "-o", str(tmp_path / "p.usda"), "--tables", "none"])
    assert plain.exit_code == 0, plain.output
    plain_stage = Usd.Stage.Open(str(tmp_path / "p.usda"))
    assert plain_stage.GetPrimAtPath("/Kes_satin/Materials/Kes_satin").GetCustomDataByKey("kescl:grazingCap") is None


def test_missing_table_is_refused(tmp_path):
    with pytest.raises(KesclError, match="no such table file"):
        export_material(example_model("ggx-aniso"), tmp_path / "x.usda", {"exr": tmp_path / "none.exr"})


def test_info_describes_a_kescl_layer(exported, tmp_path):
    _, path = exported
    result = CliRunner().invoke(main, ["info", str(path)])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "material /Satin/Materials/Satin: kescl fabric, model 'kes'" in out
    assert "StandardSurface (ND_standard_surface_surfaceshader)" in out and "KesclFabric (kescl_fabric)" in out
    assert "exrTable: ./tables/satin.exr (found)" in out and "anisoTable: ./tables/satin.bsdf (found)" in out
    assert "median relative error" in out and "decades" in out
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\n(\n garbage")
    refused = CliRunner().invoke(main, ["info", str(bad)])
    assert refused.exit_code == 1 and "bad.usda: USD cannot read this file as a scene" in refused.output
    assert "Traceback" not in refused.output


def test_report_shows_model_and_stand_in_side_by_side():
    import base64
    import io

    from PIL import Image

    from kescl.report import stand_in_comparison

    def tiles(name):
        uri, metrics = stand_in_comparison(example_model(name), size=64)
        img = np.asarray(Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))).convert("RGB"), float)
        w = (img.shape[1] - 3 * 4) // 4                       # four tiles, 4-pixel gaps
        cut = lambda k: img[:w, k * (w + 4):k * (w + 4) + w]
        return [cut(k) for k in range(4)], metrics

    close, m_close = tiles("ggx-aniso")   # the stand-in family holds ggx-aniso well
    far, m_far = tiles("kes")             # and the paper-form satin poorly
    diff = lambda t: float(np.mean(np.abs(t[0] - t[1])) + np.mean(np.abs(t[2] - t[3])))
    assert m_close["median_rel"] < m_far["median_rel"]
    assert diff(close) < diff(far)
    assert np.mean(close[0]) > 10                              # a lit picture, not a blank tile
