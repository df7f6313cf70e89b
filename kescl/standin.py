"""The analytic stand-in of a kescl USD material: MaterialX surfaces fitted to a model.

The standard_surface network itself (diffuse, an anisotropic specular lobe per
fibre family with the coat as the second, sheen where it pays) is fitted to the
source model on a fixed set of direction pairs, evaluated as MaterialX defines
it (:func:`fit_surface`, :mod:`kescl.materialx`); OpenPBR and UsdPreviewSurface
take the same lobes through their own roughness conventions
(:func:`open_pbr_roughness`, :func:`preview_roughness`). The fit's error, in
:func:`fit_metrics`' terms, travels with the :class:`StandIn`; :mod:`kescl.usd`
writes it into the layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kescl.errors import KesclError
from kescl.materialx import MAX_ANISOTROPY
from kescl.models.base import Model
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
    fraction of the error each saved; ``metrics`` the fit's error (fit_metrics);
    ``open_pbr_metrics`` the same for the OpenPBR network the layer writes from
    these lobes (:func:`open_pbr_values`), which is mapped, not fitted.
    """

    inputs: dict
    lobes: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    rms_log_error: float = 0.0
    open_pbr_metrics: dict = field(default_factory=dict)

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
                "metrics": dict(self.metrics), "rms_log_error": self.rms_log_error,
                "open_pbr_metrics": dict(self.open_pbr_metrics)}

    @classmethod
    def from_dict(cls, d: dict) -> "StandIn":
        inputs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d["standard_surface"].items()}
        return cls(inputs=inputs, lobes=dict(d.get("lobes", {})), metrics=dict(d.get("metrics", {})),
                   rms_log_error=float(d.get("rms_log_error", 0.0)),
                   open_pbr_metrics=dict(d.get("open_pbr_metrics", {})))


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
        return _with_open_pbr_metrics(StandIn(inputs=inputs, lobes=lobes, rms_log_error=err,
                                              metrics=fit_metrics(standard_surface_brdf(inputs, wi, wo), ref)),
                                      wi, wo, ref)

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
    return _with_open_pbr_metrics(StandIn(inputs=inputs, lobes=lobes, metrics=metrics, rms_log_error=err),
                                  wi, wo, ref)


def _with_open_pbr_metrics(fit: StandIn, wi, wo, ref) -> StandIn:
    from kescl.materialx import open_pbr_surface_brdf

    values = open_pbr_values(fit, fit.inputs["base_color"])
    fit.open_pbr_metrics = fit_metrics(open_pbr_surface_brdf(values, wi, wo, *open_pbr_tangents(fit)), ref)
    return fit


def open_pbr_values(fit: StandIn, base_color) -> dict:
    """OpenPBR Surface inputs carrying the stand-in's lobes (specular, coat, fuzz = sheen).

    Roughness by OpenPBR's own convention (:func:`open_pbr_roughness`); its
    anisotropy follows geometry_tangent / geometry_coat_tangent
    (:func:`open_pbr_tangents`, recorded per lobe in customData). OpenPBR's
    graph changes a lobe under a coat, so the values undo what it does where
    they can (open_pbr_surface.mtlx): coat_weight stays in [0, 1], a fitted
    weight above 1 going into the coat's Fresnel (its IOR); specular_ior is
    chosen so that the IOR the graph derives relative to the coat is the fitted
    η (a coat of the same η would otherwise leave the specular lobe nothing to
    reflect); specular_roughness so that the coat-roughened roughness is the
    fitted one (where the coat is not already rougher); coat_darkening 0, as
    standard_surface has no such term. The mapping is not fitted: its error is
    evaluated and recorded apart (StandIn.open_pbr_metrics).
    """
    from kescl.materialx import ior_to_f0

    p = fit.inputs
    r, a, _ = open_pbr_roughness(*fit.lobe_alphas("specular"))
    out = {"base_weight": 1.0, "base_color": tuple(float(x) for x in base_color),
           "specular_weight": float(p["specular"]), "specular_color": tuple(float(x) for x in p["specular_color"]),
           "specular_roughness": r, "specular_roughness_anisotropy": a, "specular_ior": fit.eta}
    if p.get("coat", 0.0) > 0:
        rc, ac, _ = open_pbr_roughness(*fit.lobe_alphas("coat"))
        cw = min(float(p["coat"]), 1.0)
        f0 = min(ior_to_f0(float(p["coat_IOR"])) * float(p["coat"]) / cw, 0.99)
        coat_ior = (1.0 + math.sqrt(f0)) / (1.0 - math.sqrt(f0))
        # eta_s = mix(specular_ior / coat_ior, specular_ior, cw) = fitted eta (the ratio is >= 1 here)
        spec_ior = fit.eta / (1.0 - cw + cw / coat_ior)
        # effective roughness mix((2 rc^4 + rs^4)^(1/4), rs, cw) = fitted r, by bisection in rs
        eff = lambda rs: (1.0 - cw) * rs + cw * min(1.0, 2.0 * rc ** 4 + rs ** 4) ** 0.25
        lo, hi = 0.0, r
        if eff(lo) < r:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if eff(mid) < r else (lo, mid)
        out.update({"specular_ior": spec_ior, "specular_roughness": hi, "coat_weight": cw,
                    "coat_color": tuple(float(x) for x in p["coat_color"]), "coat_roughness": rc,
                    "coat_roughness_anisotropy": ac, "coat_ior": coat_ior, "coat_darkening": 0.0})
    if p.get("sheen", 0.0) > 0:
        out.update({"fuzz_weight": float(p["sheen"]), "fuzz_color": tuple(float(x) for x in p["sheen_color"]),
                    "fuzz_roughness": float(p["sheen_roughness"])})
    return out


def open_pbr_tangents(fit: StandIn) -> tuple[str, str]:
    """The fabric directions ('weft' or 'warp') geometry_tangent and geometry_coat_tangent must follow."""
    coat = open_pbr_roughness(*fit.lobe_alphas("coat"))[2] if fit.inputs.get("coat", 0.0) > 0 else "weft"
    return open_pbr_roughness(*fit.lobe_alphas("specular"))[2], coat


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
