"""USD material export (spec: formats/usd-material.md).

One UsdShade Material per fabric, with four shaders:

* ``StandardSurface``: MaterialX ``ND_standard_surface_surfaceshader`` (the
  ``mtlx`` render context; a variant set switches it to OpenPBR),
* ``OpenPBRSurface``: MaterialX ``ND_open_pbr_surface_surfaceshader``,
* ``PreviewSurface``: ``UsdPreviewSurface``, the universal fallback,
* ``KesclFabric``: kescl's own shader (``info:id`` ``kescl_fabric``, render
  context ``kescl``) carrying the model's parameters and the tables as asset
  inputs, for a renderer plugin that uses the measured-quality data.

The analytic shaders' values come from the stand-in fit (:mod:`kescl.standin`);
this module writes them, with the fit's error (:func:`surface_fit_record`), and
reads a kescl layer back for ``kescl info`` (:func:`describe_layer`). The shader
definition and its plugin folder are :mod:`kescl.usdplugin`. Table writing is in
one place, :func:`write_tables`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from kescl.energy import energy_provenance
from kescl.errors import KesclError
from kescl.fileio import pending_or_exists
from kescl.models.base import Model
from kescl.standin import (STANDIN_WARN_MEDIAN_REL, StandIn, fit_surface, open_pbr_tangents, open_pbr_values,
                            preview_roughness)
from kescl.usdplugin import KESCL_SHADER_ID

DEFAULT_BAKE_TABLES = ("merl", "exr")
def _table_inputs() -> dict:
    from kescl.io.registry import usd_inputs
    return usd_inputs()


TABLE_INPUTS = _table_inputs()  # {table kind: input name}, from the format registry


# --- the layer ----------------------------------------------------------------------

def _prim_name(text: str) -> str:
    from pxr import Tf

    name = Tf.MakeValidIdentifier(text or "Fabric")
    return name[0].upper() + name[1:]


def _set(shader, name: str, sdf_type, value):
    shader.CreateInput(name, sdf_type).Set(value)


def _relative(path: Path, layer_dir: Path) -> str:
    rel = os.path.relpath(Path(path).resolve(), layer_dir.resolve())
    return rel.replace(os.sep, "/") if rel.startswith("..") else "./" + rel.replace(os.sep, "/")


def _model_inputs(shader, model: Model) -> None:
    from pxr import Sdf

    for p in model.parameters():
        v = model.params[p.name]
        name = f"param:{p.name}"
        # double precision: a renderer plugin rebuilds the model from these exactly
        if p.choices:
            _set(shader, name, Sdf.ValueTypeNames.Token, v)
        elif p.size == 1:
            _set(shader, name, Sdf.ValueTypeNames.Double, float(v))
        elif p.size == 3:
            _set(shader, name, Sdf.ValueTypeNames.Color3d, tuple(float(x) for x in v))
        else:
            _set(shader, name, Sdf.ValueTypeNames.DoubleArray, [float(x) for x in v])


def check_tables(tables: dict | None, where) -> dict:
    tables = dict(tables or {})
    for kind, path in tables.items():
        if kind not in TABLE_INPUTS:
            raise KesclError(f"unknown table kind '{kind}'; kescl references {', '.join(TABLE_INPUTS)}.")
        if not pending_or_exists(path):           # written in the same commit_together() counts
            raise KesclError(f"{path}: no such table file to reference from {where}.")
    return tables


def check_tint(tint):
    if tint is None:
        return None
    tint = np.asarray(tint, dtype=np.float64)
    if tint.shape != (3,) or not np.all((tint >= 0) & (tint <= 1)):
        raise KesclError(f"--tint takes three numbers in [0, 1], got {np.ravel(tint).tolist()}.")
    return tint


def author_material(stage, mat_path: str, model: Model, fit: StandIn, layer_dir: Path, *,
                    tables: dict | None = None, tint=None, model_path=None,
                    kescl_shader_path: str | None = None):
    """Author the fabric's Material at ``mat_path`` on ``stage`` (its edit target).

    Used by :func:`export_material` (a new layer) and by kescl bake (an override
    layer over a scene's own material, whose kescl shader is ``kescl_shader_path``).
    Asset paths are relative to ``layer_dir``.
    """
    from pxr import Gf, Sdf, UsdShade

    tables = check_tables(tables, mat_path)
    tint = check_tint(tint)
    std_inputs = dict(fit.inputs)
    if tint is not None:
        std_inputs["base_color"] = tuple(tint)
    diffuse = np.clip(std_inputs["base_color"], 0.0, 1.0)
    color = lambda v: Gf.Vec3f(*(float(x) for x in v))
    F, C3 = Sdf.ValueTypeNames.Float, Sdf.ValueTypeNames.Color3f
    material = UsdShade.Material.Define(stage, mat_path)
    mprim = material.GetPrim()
    mprim.SetCustomDataByKey("kescl:model", model.name)

    # MaterialX standard_surface: the fitted inputs, as kescl.materialx evaluated them
    std = UsdShade.Shader.Define(stage, f"{mat_path}/StandardSurface")
    std.SetShaderId("ND_standard_surface_surfaceshader")
    for k, v in sorted(std_inputs.items()):
        if isinstance(v, (tuple, list, np.ndarray)):
            _set(std, k, C3, color(v))
        else:
            _set(std, k, F, float(v))
    std_out = std.CreateOutput("out", Sdf.ValueTypeNames.Token)

    # OpenPBR Surface: the same lobes in OpenPBR's conventions (specular, coat, fuzz)
    pbr = UsdShade.Shader.Define(stage, f"{mat_path}/OpenPBRSurface")
    pbr.SetShaderId("ND_open_pbr_surface_surfaceshader")
    for k, t, v in open_pbr_inputs(fit, std_inputs["base_color"]):
        _set(pbr, k, t, v)
    pbr_out = pbr.CreateOutput("out", Sdf.ValueTypeNames.Token)
    tangent, coat_tangent = open_pbr_tangents(fit)
    mprim.SetCustomDataByKey("kescl:openPbrTangent", tangent)
    if fit.inputs.get("coat", 0.0) > 0:
        mprim.SetCustomDataByKey("kescl:openPbrCoatTangent", coat_tangent)

    # UsdPreviewSurface fallback (universal render context)
    prev = UsdShade.Shader.Define(stage, f"{mat_path}/PreviewSurface")
    prev.SetShaderId("UsdPreviewSurface")
    for k, t, v in (("diffuseColor", C3, color(diffuse)), ("useSpecularWorkflow", Sdf.ValueTypeNames.Int, 0),
                    ("metallic", F, 0.0), ("roughness", F, preview_roughness(*fit.lobe_alphas("specular"))),
                    ("ior", F, fit.eta)):
        _set(prev, k, t, v)
    material.CreateSurfaceOutput().ConnectToSource(prev.CreateOutput("surface", Sdf.ValueTypeNames.Token))

    # kescl's own shader: the model and its tables
    kes = UsdShade.Shader.Define(stage, kescl_shader_path or f"{mat_path}/KesclFabric")
    kes.SetShaderId(KESCL_SHADER_ID)
    _set(kes, "model", Sdf.ValueTypeNames.String, model.name)
    if model_path:
        _set(kes, "modelFile", Sdf.ValueTypeNames.Asset, Sdf.AssetPath(_relative(Path(model_path), layer_dir)))
    _set(kes, "useTint", Sdf.ValueTypeNames.Bool, tint is not None)
    _set(kes, "diffuseTint", C3, color(tint if tint is not None else (1.0, 1.0, 1.0)))
    for kind, path in sorted(tables.items()):
        _set(kes, TABLE_INPUTS[kind], Sdf.ValueTypeNames.Asset, Sdf.AssetPath(_relative(Path(path), layer_dir)))
    _model_inputs(kes, model)
    material.CreateSurfaceOutput("kescl").ConnectToSource(
        kes.CreateOutput("surface", Sdf.ValueTypeNames.Token))

    # MaterialX render context: standard_surface by default, OpenPBR by variant
    vset = mprim.GetVariantSets().AddVariantSet("mtlxSurface")
    for variant, output in (("standard_surface", std_out), ("open_pbr", pbr_out)):
        vset.AddVariant(variant)
        vset.SetVariantSelection(variant)
        with vset.GetVariantEditContext():
            material.CreateSurfaceOutput("mtlx").ConnectToSource(output)
    vset.SetVariantSelection("standard_surface")

    mprim.SetCustomDataByKey("kescl:surfaceFit", surface_fit_record(fit))
    cap = energy_provenance(model)
    if cap:     # the tables and stand-in are of the capped, renderable model (kescl.energy)
        mprim.SetCustomDataByKey("kescl:grazingCap", float(cap["grazing_cap"]))
        mprim.SetCustomDataByKey("kescl:specularFactor", Gf.Vec3d(*cap["specular_factor"]))
    return material


def record_stand_ins(stage, fits: dict) -> None:
    """The layer's customLayerData["kescl"]["standIns"]: each material's stand-in error."""
    stage.GetRootLayer().customLayerData = {"kescl": {"standIns": {
        path: surface_fit_record(fit) for path, fit in sorted(fits.items())}}}


def surface_fit_record(fit: StandIn) -> dict:
    """What the layer records about the stand-in's fit (customData, formats/usd-material.md)."""
    record = {"network": "standard_surface", "median_rel_error": fit.metrics["median_rel"],
              "p90_rel_error": fit.metrics["p90_rel"], "rms_decades": fit.metrics["rms_decades"],
              "rms_log_error": fit.rms_log_error, "eta": fit.eta,
              "lobes": ",".join(["diffuse", "specular", *fit.lobes]),
              "warn_median_rel_error": STANDIN_WARN_MEDIAN_REL}
    if fit.open_pbr_metrics:      # the OpenPBR network's own error (its lobes are mapped, not fitted)
        record.update({"open_pbr_median_rel_error": fit.open_pbr_metrics["median_rel"],
                       "open_pbr_p90_rel_error": fit.open_pbr_metrics["p90_rel"],
                       "open_pbr_rms_decades": fit.open_pbr_metrics["rms_decades"]})
    if fit.warning():
        record["warning"] = fit.warning()
    return record


def open_pbr_inputs(fit: StandIn, base_color) -> list:
    """OpenPBR Surface inputs carrying the stand-in's lobes, as (name, Sdf type, value)
    (the values: :func:`kescl.standin.open_pbr_values`)."""
    from pxr import Gf, Sdf

    out = []
    for name, v in open_pbr_values(fit, base_color).items():
        if isinstance(v, tuple):
            out.append((name, Sdf.ValueTypeNames.Color3f, Gf.Vec3f(*(float(x) for x in v))))
        else:
            out.append((name, Sdf.ValueTypeNames.Float, float(v)))
    return out


def export_material(model: Model, out_path: str | os.PathLike, tables: dict | None = None,
                    tint=None, *, model_path: str | os.PathLike | None = None,
                    name: str | None = None, fit: StandIn | None = None) -> Path:
    """Write a UsdShade Material for ``model`` to ``out_path`` (.usda/.usd/.usdc); returns the path.

    ``tables`` maps a table format (merl, aniso, exr, exr-aniso) to an existing
    file, referenced by a path relative to the layer; ``tint`` (RGB) replaces
    the diffuse colour; ``model_path`` is referenced as the model file. The
    layer's default prim is a Scope holding Materials/<name>.
    """
    from pxr import Kind, Usd, UsdGeom

    out_path = Path(out_path)
    check_tables(tables, out_path)
    check_tint(tint)
    fit = fit or fit_surface(model)
    name = _prim_name(name or (Path(model_path).stem if model_path else model.name))
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    root = stage.DefinePrim(f"/{name}", "Scope")
    Usd.ModelAPI(root).SetKind(Kind.Tokens.component)
    stage.SetDefaultPrim(root)
    UsdGeom.Scope.Define(stage, f"/{name}/Materials")
    mat_path = f"/{name}/Materials/{name}"
    author_material(stage, mat_path, model, fit, out_path.resolve().parent,
                    tables=tables, tint=tint, model_path=model_path)
    record_stand_ins(stage, {mat_path: fit})
    stage.GetRootLayer().documentation = (f"kescl fabric material for model '{model.name}' "
                                          "(formats/usd-material.md)")
    save_stage(stage, out_path)
    return out_path


# What USD allows as a shader's asset input inside a package (its checker's basic USDZ image
# formats): of kescl's tables, the EXR ones; the model travels as its inputs:param:* values.
USDZ_TABLES = ("exr", "exr-aniso")


def export_usdz(model: Model, out_path: str | os.PathLike, kinds=(), tint=None, *,
                model_path: str | os.PathLike, name: str | None = None, fit: StandIn | None = None,
                aniso_shape=None, show_progress: bool = False) -> Path:
    """Write the material as one .usdz package holding its layer (.usdc) and its EXR tables,
    made by usd-core's UsdUtils.CreateNewUsdzPackage (formats/usd-material.md). The layer
    names no model file (a JSON file is not an asset a package may hold); the parameters
    are on the shader. Built in a hidden folder beside the output and packaged under a
    temporary name, so the package appears whole or not at all."""
    import tempfile

    from pxr import Sdf, UsdUtils

    from kescl.fileio import atomic_path, write_error

    other = [k for k in kinds if k not in USDZ_TABLES]
    if other:
        raise KesclError(f"{out_path}: a .usdz package holds only the image files USD allows in a "
                         f"package, so of kescl's tables only {' and '.join(USDZ_TABLES)}, not "
                         f"{', '.join(other)}; choose --tables {','.join(USDZ_TABLES)} or write a .usda.")
    out_path = Path(out_path)
    check_tint(tint)                          # before any table is made
    try:
        work = tempfile.TemporaryDirectory(prefix=".kescl-usdz-", dir=out_path.resolve().parent)
    except OSError as exc:
        raise write_error(out_path, exc) from None
    with work as folder:
        folder = Path(folder)
        tables = write_tables(model, folder, out_path.stem, kinds, aniso_shape=aniso_shape,
                              show_progress=show_progress)
        layer = export_material(model, folder / f"{out_path.stem}.usdc", tables, tint,
                                name=name or Path(model_path).stem, fit=fit)
        with atomic_path(out_path, suffix=".usdz") as package:
            if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(layer)), str(package)):
                raise KesclError(f"cannot write {out_path}: USD could not make the package; nothing "
                                 "was written.")
    return out_path


def save_stage(stage, out_path: Path) -> None:
    """Export to a temporary name beside out_path, then rename (the file is never half-written)."""
    from kescl.fileio import atomic_path

    with atomic_path(out_path, suffix=out_path.suffix or ".usda") as tmp:
        try:
            written = stage.GetRootLayer().Export(str(tmp))
        except Exception:                        # pxr.Tf.ErrorException: USD's own write errors
            written = False
        if not written:
            st = os.statvfs(tmp.parent)
            why = "the disk is full" if st.f_bavail == 0 else "USD could not write the layer"
            raise KesclError(f"cannot write {out_path}: {why}; nothing was written.")


def table_paths(out_dir, stem: str, kinds) -> dict:
    """{kind: path} of the tables write_tables makes (see kescl.io.dispatch.table_paths)."""
    from kescl.io.dispatch import table_paths as paths

    return paths(out_dir, stem, kinds)


def write_tables(model: Model, out_dir: str | os.PathLike, stem: str, kinds=("merl", "exr"), *,
                 aniso_shape=None, azimuths: int | None = None, show_progress: bool = False) -> dict:
    """Tabulate ``model`` into ``out_dir`` for each kind; returns {kind: path} (see kescl.io.dispatch)."""
    from kescl.io.dispatch import write_tables as write

    return write(model, out_dir, stem, kinds, aniso_shape=aniso_shape, azimuths=azimuths,
                 show_progress=show_progress)


# --- reading a layer back (kescl info) ---------------------------------------------------

def describe_layer(path: Path) -> str:
    """`kescl info` of a USD layer: its kescl materials, their shaders, tables and stand-in error."""
    from pxr import Usd, UsdShade

    from kescl.bake_scene import open_scene

    stage = open_scene(Path(path))
    root = stage.GetRootLayer()
    kescl_data = dict(root.customLayerData.get("kescl", {}) or {})
    lines = [f"{path}: USD layer" + (f" ({root.documentation.splitlines()[0]})" if root.documentation else "")]
    found = 0
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies()):
        if not prim.IsA(UsdShade.Material):
            continue
        shaders = {}
        for p in Usd.PrimRange(prim, Usd.TraverseInstanceProxies()):
            if p.IsA(UsdShade.Shader):
                shaders[p.GetName()] = str(UsdShade.Shader(p).GetShaderId() or "")
        kes = next((UsdShade.Shader(p) for p in Usd.PrimRange(prim, Usd.TraverseInstanceProxies())
                    if p.IsA(UsdShade.Shader) and UsdShade.Shader(p).GetShaderId() == KESCL_SHADER_ID), None)
        if kes is None:
            continue
        found += 1
        model = kes.GetInput("model")
        model = (model.Get() if model else None) or prim.GetCustomDataByKey("kescl:model")
        lines.append(f"  material {prim.GetPath()}: kescl fabric, "
                     + (f"model '{model}'" if model else "model named by its model file"))
        lines.append("    shaders: " + ", ".join(f"{n} ({i})" for n, i in sorted(shaders.items())))
        for name in ("modelFile", *TABLE_INPUTS.values()):
            inp = kes.GetInput(name)
            v = inp.Get() if inp else None
            if v is not None and getattr(v, "path", ""):
                state = "found" if v.resolvedPath else "MISSING"
                lines.append(f"    {name}: {v.path} ({state})")
        cap = prim.GetCustomDataByKey("kescl:grazingCap")
        if cap is not None:
            factor = prim.GetCustomDataByKey("kescl:specularFactor") or (1.0, 1.0, 1.0)
            lines.append(f"    grazing cap: cos_floor = {cap:.4g}, specular x "
                         f"[{', '.join(f'{x:.4g}' for x in factor)}]")
        fit = prim.GetCustomDataByKey("kescl:surfaceFit")
        if isinstance(fit, dict) and "median_rel_error" in fit:
            lines.append(f"    stand-in ({fit.get('network', 'standard_surface')}; lobes {fit.get('lobes', '?')}; "
                         f"eta {fit.get('eta', float('nan')):.3f}): median relative error "
                         f"{fit['median_rel_error']:.1%}, p90 {fit['p90_rel_error']:.1%}, "
                         f"RMS {fit['rms_decades']:.3f} decades")
            if "open_pbr_median_rel_error" in fit:
                lines.append(f"    OpenPBR variant (mapped from those lobes): median relative error "
                             f"{fit['open_pbr_median_rel_error']:.1%}, p90 {fit['open_pbr_p90_rel_error']:.1%}, "
                             f"RMS {fit['open_pbr_rms_decades']:.3f} decades")
            if fit.get("warning"):
                lines.append(f"    warning: {fit['warning']}")
        elif isinstance(fit, dict):
            lines.append("    stand-in: fitted by an older kescl (no error metrics recorded)")
        else:
            lines.append("    stand-in: not yet fitted (run kescl bake)")
    if not found:
        lines.append("  no kescl material (no kescl_fabric shader)")
    if kescl_data.get("standIns"):
        lines.append(f"  stand-in records in the layer's customLayerData: {len(kescl_data['standIns'])}")
    return "\n".join(lines)
