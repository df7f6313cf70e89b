"""USD material export (spec: formats/usd-material.md).

One UsdShade Material per fabric, with four shaders:

* ``StandardSurface``: MaterialX ``ND_standard_surface_surfaceshader`` (the
  ``mtlx`` render context; a variant set switches it to OpenPBR),
* ``OpenPBRSurface``: MaterialX ``ND_open_pbr_surface_surfaceshader``,
* ``PreviewSurface``: ``UsdPreviewSurface``, the universal fallback,
* ``KesclFabric``: kescl's own shader (``info:id`` ``kescl_fabric``, render
  context ``kescl``) carrying the model's parameters and the tables as asset
  inputs, for a renderer plugin that uses the measured-quality data.

The analytic shaders' values are not copied from the model by hand: kescl's
ggx-aniso model is fitted to the source model on a fixed set of direction
pairs (:func:`fit_surface`), then mapped to each shader's parameters by the
shaders' own roughness conventions (documented at :func:`standard_surface_roughness`
and :func:`open_pbr_roughness`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import pending_or_exists
from kescl.models.base import Model

KESCL_SHADER_ID = "kescl_fabric"
DEFAULT_BAKE_TABLES = ("merl", "exr")
def _table_inputs() -> dict:
    from kescl.io.registry import usd_inputs
    return usd_inputs()


TABLE_INPUTS = _table_inputs()  # {table kind: input name}, from the format registry
# MaterialX clamps the anisotropy of standard_surface at 0.98 (mx_roughness_anisotropy).
MAX_ANISOTROPY = 0.98
# The fit's direction set: incidence rings x Fibonacci view directions.
FIT_THETA_I_DEG = (5.0, 20.0, 35.0, 50.0, 65.0, 78.0)
FIT_PHI_I = 8
FIT_VIEWS = 96
LOG_FLOOR = 1e-3       # log(floor + f cos_i cos_o): keeps the peak from dominating the fit
SHEEN_ROUGHNESS = 0.5
SHEEN_MIN_GAIN = 0.05  # add sheen only if it cuts the fit error by at least this fraction


# --- fitting an analytic surface to the model ------------------------------------

def fit_directions() -> tuple[np.ndarray, np.ndarray]:
    """The fixed (wi, wo) set the surface fit samples: every incidence ring x view direction."""
    from kescl import geometry as geo

    th = np.radians(np.repeat(FIT_THETA_I_DEG, FIT_PHI_I))
    ph = np.tile((np.arange(FIT_PHI_I) + 0.5) * (2 * np.pi / FIT_PHI_I), len(FIT_THETA_I_DEG))
    wi = geo.sph_to_vec(th, ph)
    k = np.arange(FIT_VIEWS) + 0.5
    z = 1.0 - k / FIT_VIEWS * 0.97            # view directions up to ~88 degrees
    r = np.sqrt(1.0 - z * z)
    a = k * np.pi * (3.0 - math.sqrt(5.0))     # golden-angle spiral
    wo = np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)
    return np.repeat(wi, len(wo), axis=0), np.tile(wo, (len(wi), 1))


@dataclass
class SurfaceFit:
    """Anisotropic GGX (kescl's ggx-aniso) fitted to a model, plus an optional sheen lobe."""

    alpha_x: float                 # GGX roughness along the weft
    alpha_y: float                 # along the warp
    eta: float                     # dielectric index (Fresnel)
    diffuse: np.ndarray            # Lambertian albedo, RGB
    specular: np.ndarray           # specular scale, RGB, <= 1
    sheen: float = 0.0             # sheen weight (0: not used)
    sheen_color: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sheen_roughness: float = SHEEN_ROUGHNESS
    error: float = 0.0             # RMS log error of the fit
    error_without_sheen: float = 0.0

    def ggx_params(self) -> dict:
        return {"alpha_x": self.alpha_x, "alpha_y": self.alpha_y, "eta": self.eta,
                "diffuse": self.diffuse.tolist(), "specular": self.specular.tolist()}


def sheen_lobe(wi: np.ndarray, wo: np.ndarray, roughness: float) -> np.ndarray:
    """The 'Charlie' sheen distribution (Estevez & Kulla) with Neubelt & Pettineo's visibility.

    D = (2 + 1/r) sin(theta_h)^(1/r) / (2 pi), V = 1 / (4 (cos_i + cos_o - cos_i cos_o)),
    f = D V: the shape MaterialX's sheen_bsdf uses, up to its albedo scaling.
    """
    h = wi + wo
    h = h / np.linalg.norm(h, axis=1, keepdims=True)
    sin_h = np.sqrt(np.maximum(1.0 - h[:, 2] ** 2, 0.0))
    inv_r = 1.0 / roughness
    d = (2.0 + inv_r) * sin_h ** inv_r / (2.0 * np.pi)
    ci, co = wi[:, 2], wo[:, 2]
    return d / (4.0 * (ci + co - ci * co))


def fit_surface(model: Model) -> SurfaceFit:
    """Fit kescl's ggx-aniso model (and, where it helps, a sheen lobe) to ``model``.

    Least squares on log(floor + f cos_i cos_o) over :func:`fit_directions`,
    floor = LOG_FLOOR x the mean of the source's f cos_i cos_o, bounded so the
    result maps onto the shaders (specular scale <= 1, albedo <= 1).
    """
    from scipy.optimize import least_squares

    from kescl.models.ggx import GGXAniso

    wi, wo = fit_directions()
    cc = (wi[:, 2] * wo[:, 2])[:, None]
    target = model.reference(wi, wo) * cc
    if not np.all(np.isfinite(target)) or target.max() <= 0:
        raise KesclError(f"model '{model.name}' gives no finite, positive reflectance to fit a "
                         "surface shader to.")
    floor = LOG_FLOOR * float(target.mean())
    log_target = np.log(floor + target)

    def ggx(x):
        p = {"alpha_x": math.exp(x[0]), "alpha_y": math.exp(x[1]), "eta": x[2],
             "diffuse": x[3:6], "specular": x[6:9]}
        return GGXAniso(p, source="surface fit").reference(wi, wo) * cc

    def residual(x):
        return (np.log(floor + ggx(x)) - log_target).ravel()

    lo = np.r_[math.log(2e-3), math.log(2e-3), 1.05, np.zeros(3), np.zeros(3)]
    hi = np.r_[0.0, 0.0, 2.9, np.ones(3), np.ones(3)]
    x0 = np.r_[math.log(0.3), math.log(0.3), 1.5, np.full(3, 0.2), np.full(3, 0.5)]
    res = least_squares(residual, x0, bounds=(lo, hi), x_scale="jac", max_nfev=400,
                        ftol=1e-6, xtol=1e-6, gtol=1e-6)
    x = res.x
    fit = SurfaceFit(alpha_x=math.exp(x[0]), alpha_y=math.exp(x[1]), eta=float(x[2]),
                     diffuse=x[3:6].copy(), specular=x[6:9].copy())
    fit.error = fit.error_without_sheen = float(np.sqrt(np.mean(res.fun ** 2)))

    # Sheen where it helps: a per-channel weight on a fixed-roughness sheen lobe,
    # fitted to what GGX leaves (log residual, bounded weights), kept if it pays.
    base = ggx(x)
    lobe = (sheen_lobe(wi, wo, SHEEN_ROUGHNESS) * cc[:, 0])[:, None]

    def with_sheen(w):
        return (np.log(floor + base + lobe * w[None, :]) - log_target).ravel()

    sres = least_squares(with_sheen, np.full(3, 0.05), bounds=(np.zeros(3), np.ones(3)))
    err = float(np.sqrt(np.mean(sres.fun ** 2)))
    if err < (1.0 - SHEEN_MIN_GAIN) * fit.error and sres.x.max() > 0:
        weight = float(sres.x.max())
        fit.sheen, fit.sheen_color, fit.error = weight, sres.x / weight, err
    return fit


# --- mapping (alpha_x, alpha_y) onto the shaders' roughness conventions -------------

def standard_surface_roughness(alpha_x: float, alpha_y: float) -> tuple[float, float, float]:
    """(specular_roughness, specular_anisotropy, specular_rotation) of Autodesk Standard Surface.

    MaterialX's standard_surface (mx_roughness_anisotropy) makes
    alpha_t = r^2 / sqrt(1 - a), alpha_b = r^2 sqrt(1 - a) along the tangent
    rotated by specular_rotation x 360 deg, so r = (alpha_t alpha_b)^(1/4) and
    a = 1 - alpha_b / alpha_t with alpha_t the larger roughness. kescl's x axis is
    the weft: rotation 0 when the weft is the rougher axis, 0.25 (90 deg) when the
    warp is.
    """
    a_t, a_b = max(alpha_x, alpha_y), min(alpha_x, alpha_y)
    r = (a_t * a_b) ** 0.25
    aniso = min(1.0 - a_b / a_t, MAX_ANISOTROPY)
    rotation = 0.0 if alpha_x >= alpha_y else 0.25
    return min(r, 1.0), aniso, rotation


def open_pbr_roughness(alpha_x: float, alpha_y: float) -> tuple[float, float, str]:
    """(specular_roughness, specular_roughness_anisotropy, tangent axis) of OpenPBR Surface.

    OpenPBR (open_pbr_anisotropy) makes alpha_t = r^2 sqrt(2 / (1 + (1 - a)^2)),
    alpha_b = (1 - a) alpha_t, so 1 - a = alpha_b / alpha_t and
    r = sqrt(alpha_t sqrt((1 + (1 - a)^2) / 2)). Its axis is geometry_tangent,
    which no scalar rotates: the returned axis ('weft' or 'warp') is the fabric
    direction the mesh tangent must follow.
    """
    a_t, a_b = max(alpha_x, alpha_y), min(alpha_x, alpha_y)
    q = a_b / a_t
    r = math.sqrt(a_t * math.sqrt((1.0 + q * q) / 2.0))
    return min(r, 1.0), 1.0 - q, "weft" if alpha_x >= alpha_y else "warp"


def preview_roughness(alpha_x: float, alpha_y: float) -> float:
    """UsdPreviewSurface is isotropic GGX with alpha = roughness^2: r = (alpha_x alpha_y)^(1/4)."""
    return min((alpha_x * alpha_y) ** 0.25, 1.0)


# --- the layer ----------------------------------------------------------------------

def _prim_name(text: str) -> str:
    from pxr import Tf

    name = Tf.MakeValidIdentifier(text or "Fabric")
    return name[0].upper() + name[1:]


def _set(shader, name: str, sdf_type, value):
    shader.CreateInput(name, sdf_type).Set(value)


def shader_definition_layer():
    """An Sdf layer defining kescl's shader node (its fixed inputs), for Sdr registration.

    Model parameters ride along as extra ``param:*`` inputs that vary by model.
    """
    from pxr import Sdf, Usd, UsdShade

    stage = Usd.Stage.CreateInMemory()
    shader = UsdShade.Shader.Define(stage, f"/{KESCL_SHADER_ID}")
    shader.SetShaderId(KESCL_SHADER_ID)
    prim = shader.GetPrim()
    prim.SetDocumentation("kescl woven-fabric BRDF: model parameters and tables (formats/usd-material.md)")
    # Sdr resolves the implementation asset when it registers the node: point it
    # at this module, which is what implements the shader's data (a renderer
    # plugin registers its own definition with its own implementation).
    shader.SetSourceAsset(Sdf.AssetPath(str(Path(__file__).resolve())), "kescl")
    out = shader.CreateOutput("surface", Sdf.ValueTypeNames.Token)
    out.SetSdrMetadataByKey("renderType", "terminal surface")
    shader.CreateInput("model", Sdf.ValueTypeNames.String).Set("")
    shader.CreateInput("modelFile", Sdf.ValueTypeNames.Asset)
    shader.CreateInput("diffuseTint", Sdf.ValueTypeNames.Color3f).Set((1.0, 1.0, 1.0))
    shader.CreateInput("useTint", Sdf.ValueTypeNames.Bool).Set(False)
    for name in TABLE_INPUTS.values():
        shader.CreateInput(name, Sdf.ValueTypeNames.Asset)
    # what `kescl bake` makes for this material (formats/usd-material.md)
    shader.CreateInput("bakeTables", Sdf.ValueTypeNames.String).Set(",".join(DEFAULT_BAKE_TABLES))
    shader.CreateInput("bakeAnisoShape", Sdf.ValueTypeNames.String).Set("")
    return stage


_REGISTERED = []


def register_shader_definitions() -> None:
    """Make kescl's shader known to Sdr in this process (validators, renderer plugins)."""
    from pxr import Sdr, UsdShade

    if _REGISTERED:
        return
    stage = shader_definition_layer()
    shader = UsdShade.Shader(stage.GetPrimAtPath(f"/{KESCL_SHADER_ID}"))
    uri = stage.GetRootLayer().identifier
    for result in UsdShade.ShaderDefUtils.GetDiscoveryResults(shader, uri):
        Sdr.Registry().AddDiscoveryResult(result)
    _REGISTERED.append(stage)  # the parser reads the layer back by its identifier: keep it alive


def _relative(path: Path, layer_dir: Path) -> str:
    rel = os.path.relpath(Path(path).resolve(), layer_dir.resolve())
    return rel.replace(os.sep, "/") if rel.startswith("..") else "./" + rel.replace(os.sep, "/")


def _model_inputs(shader, model: Model) -> None:
    from pxr import Sdf

    for p in model.schema:
        v = model.params[p.name]
        name = f"param:{p.name}"
        # double precision: a renderer plugin rebuilds the model from these exactly
        if p.size == 1:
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


def author_material(stage, mat_path: str, model: Model, fit: SurfaceFit, layer_dir: Path, *,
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
    diffuse = tint if tint is not None else np.clip(fit.diffuse, 0.0, 1.0)
    color = lambda v: Gf.Vec3f(*(float(x) for x in v))
    F, C3 = Sdf.ValueTypeNames.Float, Sdf.ValueTypeNames.Color3f
    material = UsdShade.Material.Define(stage, mat_path)
    mprim = material.GetPrim()
    mprim.SetCustomDataByKey("kescl:model", model.name)

    # MaterialX standard_surface
    r, a, rot = standard_surface_roughness(fit.alpha_x, fit.alpha_y)
    std = UsdShade.Shader.Define(stage, f"{mat_path}/StandardSurface")
    std.SetShaderId("ND_standard_surface_surfaceshader")
    for k, t, v in (("base", F, 1.0), ("base_color", C3, color(diffuse)), ("specular", F, 1.0),
                    ("specular_color", C3, color(fit.specular)), ("specular_roughness", F, r),
                    ("specular_IOR", F, fit.eta), ("specular_anisotropy", F, a),
                    ("specular_rotation", F, rot)):
        _set(std, k, t, v)
    if fit.sheen > 0:
        for k, t, v in (("sheen", F, fit.sheen), ("sheen_color", C3, color(fit.sheen_color)),
                        ("sheen_roughness", F, fit.sheen_roughness)):
            _set(std, k, t, v)
    std_out = std.CreateOutput("out", Sdf.ValueTypeNames.Token)

    # OpenPBR Surface
    r2, a2, axis = open_pbr_roughness(fit.alpha_x, fit.alpha_y)
    pbr = UsdShade.Shader.Define(stage, f"{mat_path}/OpenPBRSurface")
    pbr.SetShaderId("ND_open_pbr_surface_surfaceshader")
    for k, t, v in (("base_weight", F, 1.0), ("base_color", C3, color(diffuse)),
                    ("specular_weight", F, 1.0), ("specular_color", C3, color(fit.specular)),
                    ("specular_roughness", F, r2), ("specular_roughness_anisotropy", F, a2),
                    ("specular_ior", F, fit.eta)):
        _set(pbr, k, t, v)
    if fit.sheen > 0:
        for k, t, v in (("fuzz_weight", F, fit.sheen), ("fuzz_color", C3, color(fit.sheen_color)),
                        ("fuzz_roughness", F, fit.sheen_roughness)):
            _set(pbr, k, t, v)
    pbr_out = pbr.CreateOutput("out", Sdf.ValueTypeNames.Token)
    mprim.SetCustomDataByKey("kescl:openPbrTangent", axis)

    # UsdPreviewSurface fallback (universal render context)
    prev = UsdShade.Shader.Define(stage, f"{mat_path}/PreviewSurface")
    prev.SetShaderId("UsdPreviewSurface")
    for k, t, v in (("diffuseColor", C3, color(diffuse)), ("useSpecularWorkflow", Sdf.ValueTypeNames.Int, 0),
                    ("metallic", F, 0.0), ("roughness", F, preview_roughness(fit.alpha_x, fit.alpha_y)),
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

    mprim.SetCustomDataByKey("kescl:surfaceFit", {
        "alpha_x": fit.alpha_x, "alpha_y": fit.alpha_y, "eta": fit.eta,
        "rms_log_error": fit.error, "sheen": fit.sheen})
    return material


def export_material(model: Model, out_path: str | os.PathLike, tables: dict | None = None,
                    tint=None, *, model_path: str | os.PathLike | None = None,
                    name: str | None = None, fit: SurfaceFit | None = None) -> Path:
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
    author_material(stage, f"/{name}/Materials/{name}", model, fit, out_path.resolve().parent,
                    tables=tables, tint=tint, model_path=model_path)
    stage.GetRootLayer().documentation = (f"kescl fabric material for model '{model.name}' "
                                          "(formats/usd-material.md)")
    save_stage(stage, out_path)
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
