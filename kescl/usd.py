"""USD material export (spec: formats/usd-material.md).

One UsdShade Material per fabric, with four shaders:

* ``StandardSurface``: MaterialX ``ND_standard_surface_surfaceshader`` (the
  ``mtlx`` render context; a variant set switches it to OpenPBR),
* ``OpenPBRSurface``: MaterialX ``ND_open_pbr_surface_surfaceshader``,
* ``PreviewSurface``: ``UsdPreviewSurface``, the universal fallback,
* ``KesclFabric``: kescl's own shader (``info:id`` ``kescl_fabric``, render
  context ``kescl``) carrying the model's parameters and the tables as asset
  inputs, for a renderer plugin that uses the measured-quality data.

The analytic shaders' values are not copied from the model by hand: the
standard_surface network itself (diffuse, an anisotropic specular lobe per
fibre family with the coat as the second, sheen where it pays) is fitted to the
source model on a fixed set of direction pairs, evaluated as MaterialX defines
it (:func:`fit_surface`, :mod:`kescl.materialx`); OpenPBR and UsdPreviewSurface
take the same lobes through their own roughness conventions
(:func:`open_pbr_roughness`, :func:`preview_roughness`). The fit's error is
recorded in the layer (:func:`surface_fit_record`). Table writing is in one
place, :func:`write_tables`.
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
METRIC_FLOOR = 1e-3    # fit_metrics: values below this x the model's mean read as black
LOBE_MIN_GAIN = 0.05   # keep a coat or sheen lobe only if it cuts the fit error by this fraction
LOBE_SKIP_ERROR = 0.01  # a diffuse + specular fit this close (RMS ln error) tries no more lobes
FIT_MAX_NFEV = 30     # least-squares evaluations per lobe configuration and round
# Robust fit: soft-l1 on the ln residuals (scale FIT_ROBUST_SCALE), by iterative
# reweighting over FIT_ROBUST_ROUNDS least-squares solves: it follows the bulk of
# the directions instead of splitting the difference with the few that no analytic
# lobe can follow (the KES cut-off at theta_h = 45 deg), which lowers the median error.
FIT_ROBUST_ROUNDS, FIT_ROBUST_SCALE = 4, 0.1
FIT_SUBSAMPLE = 3     # the fit uses every 3rd direction pair of fit_directions
# Prior on the fibre's refractive index: textile polymers lie near 1.53-1.57
# (polyester, nylon, silk, cotton); a 10 % change in eta costs as much as a
# 0.2 RMS log error over the whole fit set. ETA_BOUNDS only keeps it finite.
ETA_PRIOR = 1.55
ETA_PRIOR_SIGMA = 0.1
ETA_PRIOR_WEIGHT = 0.2
ETA_BOUNDS = (1.05, 2.9)
# A fabric's peak is many fibres' highlights: brighter than one dielectric
# interface at a sensible eta gives, so the specular and coat weights (soft
# range 0-1 in MaterialX) may exceed 1, up to this.
WEIGHT_MAX = 2.0
# Above this median relative error the stand-in is reported with a warning.
STANDIN_WARN_MEDIAN_REL = 0.25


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


def fit_ggx(model: Model, wi=None, wo=None) -> tuple[dict, float]:
    """One anisotropic GGX lobe (kescl's ggx-aniso) fitted to ``model``: (its params, RMS log error).

    The stand-in's starting point: least squares on log(floor + f cos_i cos_o)
    over :func:`fit_directions`, floor = LOG_FLOOR x the mean of the source's
    f cos_i cos_o.
    """
    from scipy.optimize import least_squares

    from kescl.models.ggx import GGXAniso

    if wi is None:
        wi, wo = fit_directions()
    cc = (wi[:, 2] * wo[:, 2])[:, None]
    target = _target(model, wi, wo) * cc
    floor = LOG_FLOOR * float(target.mean())
    log_target = np.log(floor + target)

    def residual(x):
        p = {"alpha_x": math.exp(x[0]), "alpha_y": math.exp(x[1]), "eta": x[2],
             "diffuse": x[3:6], "specular": x[6:9]}
        f = GGXAniso(p, source="surface fit").reference(wi, wo) * cc
        return (np.log(floor + f) - log_target).ravel()

    lo = np.r_[math.log(2e-3), math.log(2e-3), 1.05, np.zeros(3), np.zeros(3)]
    hi = np.r_[0.0, 0.0, 2.9, np.ones(3), np.ones(3)]
    x0 = np.r_[math.log(0.3), math.log(0.3), 1.5, np.full(3, 0.2), np.full(3, 0.5)]
    res = least_squares(residual, x0, bounds=(lo, hi), x_scale="jac", max_nfev=400, tr_solver="lsmr",
                        ftol=1e-6, xtol=1e-6, gtol=1e-6)
    x = res.x
    params = {"alpha_x": math.exp(x[0]), "alpha_y": math.exp(x[1]), "eta": float(x[2]),
              "diffuse": x[3:6].copy(), "specular": x[6:9].copy()}
    return params, float(np.sqrt(np.mean(res.fun ** 2)))


def _target(model: Model, wi, wo) -> np.ndarray:
    f = model.reference(wi, wo)
    if not np.all(np.isfinite(f)) or f.max() <= 0:
        raise KesclError(f"model '{model.name}' gives no finite, positive reflectance to fit a "
                         "surface shader to.")
    return f


def fit_metrics(fitted: np.ndarray, reference: np.ndarray) -> dict:
    """The stand-in's error in readable terms, over every (direction, channel) of the fit set.

    median_rel / p90_rel: median and 90th percentile of |fit - model| / max(model, floor);
    rms_decades: RMS of log10((floor + fit) / (floor + model)); floor = METRIC_FLOOR x the
    model's mean, the level below which a value reads as black (a fabric fitted with no
    diffuse term is exactly 0 over much of the hemisphere).
    """
    floor = METRIC_FLOOR * float(np.mean(reference))
    fitted = np.maximum(fitted, 0.0)
    rel = np.abs(fitted - reference) / np.maximum(reference, floor)
    dec = np.log10((floor + fitted) / (floor + reference))
    return {"median_rel": float(np.median(rel)), "p90_rel": float(np.percentile(rel, 90)),
            "rms_decades": float(np.sqrt(np.mean(dec * dec)))}


@dataclass
class StandIn:
    """The analytic stand-in: MaterialX standard_surface inputs fitted to a model.

    ``inputs`` are standard_surface input values by their MaterialX names,
    exactly what the layer authors and what :mod:`kescl.materialx` evaluates;
    ``lobes`` the lobes beyond diffuse + specular that the fit kept, with the
    fraction of the error each saved; ``metrics`` the fit's error (fit_metrics).
    """

    inputs: dict
    lobes: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    rms_log_error: float = 0.0

    @property
    def eta(self) -> float:
        return float(self.inputs["specular_IOR"])

    def lobe_alphas(self, lobe: str) -> tuple[float, float]:
        """(alpha along the weft, alpha along the warp) of the specular or coat lobe."""
        from kescl.materialx import roughness_anisotropy

        a_t, a_b = roughness_anisotropy(self.inputs[f"{lobe}_roughness"], self.inputs[f"{lobe}_anisotropy"])
        return (a_b, a_t) if self.inputs[f"{lobe}_rotation"] == 0.25 else (a_t, a_b)

    def warning(self) -> str | None:
        m = self.metrics.get("median_rel")
        if m is not None and m > STANDIN_WARN_MEDIAN_REL:
            return (f"the analytic stand-in is far from the model: median relative error {m:.0%} "
                    f"(above {STANDIN_WARN_MEDIAN_REL:.0%}); renderers that use the MaterialX or preview "
                    "shaders will not look like the fabric; the kescl shader's tables do.")
        return None

    def to_dict(self) -> dict:
        val = lambda v: [float(x) for x in v] if isinstance(v, (tuple, list, np.ndarray)) else float(v)
        return {"standard_surface": {k: val(v) for k, v in self.inputs.items()}, "lobes": dict(self.lobes),
                "metrics": dict(self.metrics), "rms_log_error": self.rms_log_error}

    @classmethod
    def from_dict(cls, d: dict) -> "StandIn":
        inputs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d["standard_surface"].items()}
        return cls(inputs=inputs, lobes=dict(d.get("lobes", {})), metrics=dict(d.get("metrics", {})),
                   rms_log_error=float(d.get("rms_log_error", 0.0)))


def _lobe_inputs(prefix: str, ax: float, ay: float) -> dict:
    r, a, rot = standard_surface_roughness(ax, ay)
    return {f"{prefix}_roughness": r, f"{prefix}_anisotropy": a, f"{prefix}_rotation": rot}


class _Layout:
    """The free parameters of one lobe configuration, as a vector for least squares."""

    def __init__(self, coat: bool, sheen: bool):
        self.coat, self.sheen = coat, sheen
        self.names, lo, hi = [], [], []

        def add(name, n, a, b):
            self.names.append((name, n))
            lo.extend([a] * n)
            hi.extend([b] * n)
        add("base_color", 3, 0.0, 1.0)
        add("specular", 1, 0.0, WEIGHT_MAX)
        add("specular_color", 3, 0.0, 1.0)
        add("spec_log_alpha", 2, math.log(2e-3), 0.0)
        add("log_eta", 1, math.log(ETA_BOUNDS[0]), math.log(ETA_BOUNDS[1]))
        if coat:
            add("coat", 1, 0.0, WEIGHT_MAX)
            add("coat_log_alpha", 2, math.log(2e-3), 0.0)
        if sheen:
            add("sheen", 1, 0.0, 1.0)
            add("sheen_color", 3, 0.0, 1.0)
            add("sheen_roughness", 1, 0.05, 1.0)
        self.lo, self.hi = np.array(lo), np.array(hi)

    def split(self, x) -> dict:
        out, k = {}, 0
        for name, n in self.names:
            out[name] = x[k:k + n]
            k += n
        return out

    def pack(self, parts: dict) -> np.ndarray:
        x = np.concatenate([np.atleast_1d(np.asarray(parts[name], dtype=float)) for name, _ in self.names])
        return np.clip(x, self.lo + 1e-9, self.hi - 1e-9)

    def inputs(self, x) -> dict:
        p = self.split(x)
        eta = float(math.exp(p["log_eta"][0]))
        inputs = {"base": 1.0, "base_color": tuple(p["base_color"]), "specular": float(p["specular"][0]),
                  "specular_color": tuple(p["specular_color"]), "specular_IOR": eta,
                  **_lobe_inputs("specular", *np.exp(p["spec_log_alpha"]))}
        if self.coat:
            inputs.update({"coat": float(p["coat"][0]), "coat_color": (1.0, 1.0, 1.0), "coat_IOR": eta,
                           **_lobe_inputs("coat", *np.exp(p["coat_log_alpha"]))})
        if self.sheen:
            inputs.update({"sheen": float(p["sheen"][0]), "sheen_color": tuple(p["sheen_color"]),
                           "sheen_roughness": float(p["sheen_roughness"][0])})
        return inputs


def fit_surface(model: Model) -> StandIn:
    """Fit MaterialX standard_surface to ``model`` (evaluated as MaterialX defines it).

    Diffuse + an anisotropic specular lobe (one fibre family), then, each kept
    only if it cuts the RMS log error by LOBE_MIN_GAIN: an anisotropic coat lobe
    with its own roughness, anisotropy and rotation (the other fibre family) and
    a sheen lobe. Robust least squares on log(floor + f) over
    :func:`fit_directions`, plus a prior on η (ETA_PRIOR, ETA_PRIOR_SIGMA in
    log η): Fresnel only rescales a fabric's specular term, so the data alone
    would push η to whatever bound lets the scale reach the peak. The coat
    shares the specular lobe's η (one fibre material).
    """
    from scipy.optimize import least_squares

    from kescl.materialx import standard_surface_brdf

    wi, wo = fit_directions()
    ref = _target(model, wi, wo)
    floor = LOG_FLOOR * float(ref.mean())
    # fit on every FIT_SUBSAMPLE-th pair (the metrics use them all)
    sub = slice(None, None, FIT_SUBSAMPLE)
    fwi, fwo, log_target = wi[sub], wo[sub], np.log(floor + ref[sub])
    prior_scale = math.sqrt(log_target.size) * ETA_PRIOR_WEIGHT / ETA_PRIOR_SIGMA

    def solve(layout: _Layout, x0):
        """Robust (soft-l1) least squares by iterative reweighting, so the η prior stays quadratic."""
        weight, x = np.ones(log_target.size), x0
        for _ in range(FIT_ROBUST_ROUNDS):
            def residual(x):
                # weights above 1 can drive the layers below negative (MaterialX does not clamp):
                # counted as black, which the fit then avoids
                f = np.maximum(standard_surface_brdf(layout.inputs(x), fwi, fwo), 0.0)
                data = (np.log(floor + f) - log_target).ravel()
                prior = prior_scale * (layout.split(x)["log_eta"] - math.log(ETA_PRIOR))
                return np.concatenate([data * weight, prior])

            res = least_squares(residual, x, bounds=(layout.lo, layout.hi), x_scale="jac",
                                max_nfev=FIT_MAX_NFEV, tr_solver="lsmr", ftol=1e-6, xtol=1e-6, gtol=1e-6)
            x, data = res.x, res.fun[:-1] / weight
            weight = (1.0 + (data / FIT_ROBUST_SCALE) ** 2) ** -0.25     # sqrt of soft-l1's rho'
        return x, float(np.sqrt(np.mean(data ** 2)))

    ggx, _ = fit_ggx(model, fwi, fwo)
    spec_alpha = np.log([ggx["alpha_x"], ggx["alpha_y"]])
    start = {"base_color": ggx["diffuse"], "specular": 1.0, "specular_color": np.clip(ggx["specular"], 0.05, 1.0),
             "spec_log_alpha": spec_alpha, "log_eta": math.log(ETA_PRIOR)}
    layout = _Layout(coat=False, sheen=False)
    x, err = solve(layout, layout.pack(start))
    parts, lobes = layout.split(x), {}
    if err < LOBE_SKIP_ERROR:      # nothing left for another lobe to save
        inputs = layout.inputs(x)
        return StandIn(inputs=inputs, lobes=lobes, rms_log_error=err,
                       metrics=fit_metrics(standard_surface_brdf(inputs, wi, wo), ref))

    # the other fibre family: a coat lobe, started stretched the other way
    coat_layout = _Layout(coat=True, sheen=False)
    best = solve(coat_layout, coat_layout.pack({**parts, "coat": 0.5,
                                               "coat_log_alpha": parts["spec_log_alpha"][::-1]}))
    if best[1] < (1.0 - LOBE_MIN_GAIN) * err:
        lobes["coat"] = round(1.0 - best[1] / err, 4)
        layout, (x, err) = coat_layout, best
        parts = layout.split(x)

    sheen_layout = _Layout(coat=layout.coat, sheen=True)
    sx, serr = solve(sheen_layout, sheen_layout.pack({**parts, "sheen": 0.3, "sheen_color": np.full(3, 0.3),
                                                       "sheen_roughness": 0.5}))
    if serr < (1.0 - LOBE_MIN_GAIN) * err:
        lobes["sheen"] = round(1.0 - serr / err, 4)
        layout, x, err = sheen_layout, sx, serr

    inputs = layout.inputs(x)
    metrics = fit_metrics(standard_surface_brdf(inputs, wi, wo), ref)
    return StandIn(inputs=inputs, lobes=lobes, metrics=metrics, rms_log_error=err)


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


def plugin_path() -> Path:
    """The folder of kescl's USD plugin: plugInfo.json and the shader definition kescl_fabric.usda."""
    return Path(__file__).resolve().parent / "usdplugin"


def plugin_environment() -> dict:
    """The settings that let any USD process find kescl's shader definition.

    PXR_PLUGINPATH_NAME registers the plugin (Plug finds "kescl" and its
    resources); Sdr's filesystem discovery reads the definition from
    PXR_SDR_FS_PLUGIN_SEARCH_PATHS for the extensions in PXR_SDR_FS_PLUGIN_ALLOWED_EXTS
    (usd-core has no discovery that a plugin can extend without compiled code).
    """
    folder = str(plugin_path())
    return {"PXR_PLUGINPATH_NAME": folder, "PXR_SDR_FS_PLUGIN_SEARCH_PATHS": folder,
            "PXR_SDR_FS_PLUGIN_ALLOWED_EXTS": "usda"}


def shader_definition_layer():
    """The stage of kescl's shader definition (the shipped kescl_fabric.usda)."""
    from pxr import Usd

    return Usd.Stage.Open(str(plugin_path() / f"{KESCL_SHADER_ID}.usda"))


_REGISTERED = []


def register_shader_definitions() -> None:
    """Make kescl's shader known to Sdr in this process (when the environment has not already)."""
    from pxr import Sdr, UsdShade

    if _REGISTERED or Sdr.Registry().GetShaderNodeByIdentifier(KESCL_SHADER_ID):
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
    mprim.SetCustomDataByKey("kescl:openPbrTangent", open_pbr_roughness(*fit.lobe_alphas("specular"))[2])
    if fit.inputs.get("coat", 0.0) > 0:
        mprim.SetCustomDataByKey("kescl:openPbrCoatTangent", open_pbr_roughness(*fit.lobe_alphas("coat"))[2])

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
    if fit.warning():
        record["warning"] = fit.warning()
    return record


def open_pbr_inputs(fit: StandIn, base_color) -> list:
    """OpenPBR Surface inputs carrying the stand-in's lobes (specular, coat, fuzz = sheen).

    Roughness by OpenPBR's own convention (:func:`open_pbr_roughness`); its
    anisotropy follows geometry_tangent / geometry_coat_tangent, recorded per
    lobe in customData. This mapping is not itself fitted: the error recorded is
    standard_surface's (OpenPBR's coat also darkens and re-roughens the base).
    """
    from pxr import Gf, Sdf

    F, C3 = Sdf.ValueTypeNames.Float, Sdf.ValueTypeNames.Color3f
    color = lambda v: Gf.Vec3f(*(float(x) for x in v))
    p = fit.inputs
    r, a, _ = open_pbr_roughness(*fit.lobe_alphas("specular"))
    out = [("base_weight", F, 1.0), ("base_color", C3, color(base_color)),
           ("specular_weight", F, float(p["specular"])), ("specular_color", C3, color(p["specular_color"])),
           ("specular_roughness", F, r), ("specular_roughness_anisotropy", F, a),
           ("specular_ior", F, fit.eta)]
    if p.get("coat", 0.0) > 0:
        rc, ac, _ = open_pbr_roughness(*fit.lobe_alphas("coat"))
        out += [("coat_weight", F, float(p["coat"])), ("coat_color", C3, color(p["coat_color"])),
                ("coat_roughness", F, rc), ("coat_roughness_anisotropy", F, ac),
                ("coat_ior", F, float(p["coat_IOR"]))]
    if p.get("sheen", 0.0) > 0:
        out += [("fuzz_weight", F, float(p["sheen"])), ("fuzz_color", C3, color(p["sheen_color"])),
                ("fuzz_roughness", F, float(p["sheen_roughness"]))]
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

    from kescl.bake import open_scene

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
        fit = prim.GetCustomDataByKey("kescl:surfaceFit")
        if isinstance(fit, dict) and "median_rel_error" in fit:
            lines.append(f"    stand-in ({fit.get('network', 'standard_surface')}; lobes {fit.get('lobes', '?')}; "
                         f"eta {fit.get('eta', float('nan')):.3f}): median relative error "
                         f"{fit['median_rel_error']:.1%}, p90 {fit['p90_rel_error']:.1%}, "
                         f"RMS {fit['rms_decades']:.3f} decades")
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
