"""Energy of a BRDF: directional albedo and peak value by quadrature, the warning
that a table adds energy, and the grazing cap that makes the paper form renderable.

The directional albedo a(wi) = integral of f(wi, wo) cos(theta_o) d wo is
integrated over the half vector h instead of wo (d wo = 4 (wi.h) d h): the
lobe is a function of h, so Gauss-Legendre segments that follow the KES nodes
and cusps (kescl.models.kes.hemisphere_rule) resolve it however narrow it is.
Only the horizon cut (wo.z = 0) is not followed; for kes-microfacet the
integrand vanishes there (its masking, Smith or V-cavity, goes as cos theta_o),
for the paper form the error is
~1e-3 of the albedo. Works for any object with ``reference(wi, wo)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kescl.models.kes import gauss_segments, psi_breaks

THETA_I_DEG = (0.0, 45.0, 75.0, 85.0, 89.0, 89.9)  # incidences at which the albedo is measured
ALBEDO_TARGET = 0.999  # the grazing cap aims below 1 by more than the quadrature error
CAP_MODELS = ("kes",)  # models with a cos_floor parameter (the grazing cap)


@dataclass
class Energy:
    max_albedo: float          # largest directional albedo over the incidences and channels
    theta_i_deg: float         # where it occurs
    phi_i_deg: float
    peak: float                # largest value of f seen (1/sr), mirror directions included
    albedo_at_normal: float    # max channel at theta_i = 0

    def line(self) -> str:
        return (f"directional albedo: max {self.max_albedo:.4g} (theta_i = {self.theta_i_deg:g} deg, "
                f"phi_i = {self.phi_i_deg:g} deg), {self.albedo_at_normal:.4g} at normal incidence; "
                f"peak value {self.peak:.4g} 1/sr")


def _theta_breaks(model) -> np.ndarray:
    curves = getattr(model, "curves", None)
    if curves is not None:
        return curves.theta_breaks()
    graded = 1e-4 * 2.0 ** np.arange(11)  # narrow analytic lobes (roughness down to 1e-3)
    return np.unique(np.concatenate([[0.0], graded, np.linspace(0.1, 0.5 * np.pi, 89)]))


def _h_rule(model, points: int = 4):
    th, wt = gauss_segments(_theta_breaks(model), points)
    ps, wp = gauss_segments(psi_breaks(2.0 * np.pi, levels=4), points)
    T, P = np.meshgrid(th, ps, indexing="ij")
    st = np.sin(T)
    h = np.stack([st * np.cos(P), st * np.sin(P), np.cos(T)], axis=-1).reshape(-1, 3)
    w = (wt * np.sin(th))[:, None] * wp[None, :]
    return h, w.ravel()


def _incidences(model) -> list[tuple[float, float]]:
    phis = (0.0, 90.0) if getattr(model, "mirror_symmetric", False) else (0.0, 45.0, 90.0, 135.0)
    return [(t, p) for t in THETA_I_DEG for p in phis]


def _samples(model, wi: np.ndarray, h: np.ndarray, w: np.ndarray):
    """(wo, jacobian weight) of the h-rule samples whose wo lies above the horizon."""
    cd = h @ wi
    wo = 2.0 * cd[:, None] * h - wi
    ok = (cd > 0) & (wo[:, 2] > 0)
    return wo[ok], (w * 4.0 * cd)[ok] * wo[ok, 2]


def _direction(theta_deg: float, phi_deg: float) -> np.ndarray:
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


def _split_lambert(model):
    """(model without its Lambertian term, that term's albedo rho_d): the Lambertian part is
    integrated exactly, the rest by quadrature. Only for the KES models, whose diffuse term is
    a plain rho_d / pi (others couple theirs to Fresnel); otherwise (model, 0)."""
    if getattr(model, "name", "") in ("kes", "kes-microfacet"):
        return model.with_params(diffuse=0.0), np.asarray(model.params["diffuse"])
    return model, np.zeros(3)


def directional_albedo(model, wi: np.ndarray, rule=None) -> np.ndarray:
    """RGB directional albedo at the unit incidence wi (reference, by the h-space rule)."""
    h, w = rule if rule is not None else _h_rule(model)
    rest, lambert = _split_lambert(model)
    wo, jw = _samples(model, np.asarray(wi, dtype=np.float64), h, w)
    f = rest.reference(np.broadcast_to(wi, wo.shape), wo)
    return lambert + (f * jw[:, None]).sum(axis=0)


def energy(model) -> Energy:
    """Max directional albedo over a set of incidences down to 89.9 degrees, and the peak value."""
    rule = _h_rule(model)
    rest, lambert = _split_lambert(model)
    best, where, normal, peak = -1.0, (0.0, 0.0), 0.0, 0.0
    for t, p in _incidences(model):
        wi = _direction(t, p)
        wo, jw = _samples(model, wi, *rule)
        f = rest.reference(np.broadcast_to(wi, wo.shape), wo)
        a = float((lambert + (f * jw[:, None]).sum(axis=0)).max())
        peak = max(peak, float((f + lambert / math.pi).max(initial=0.0)))
        if t == 0.0:
            normal = max(normal, a)
        if a > best:
            best, where = a, (t, p)
    # the mirror direction itself (theta_h = 0), where the lobe peaks
    th = np.radians(np.linspace(0.0, 89.99, 400))
    for p in (0.0, 45.0, 90.0, 135.0):
        ph = math.radians(p)
        wi = np.stack([np.sin(th) * math.cos(ph), np.sin(th) * math.sin(ph), np.cos(th)], axis=1)
        wo = wi * [-1.0, -1.0, 1.0]
        peak = max(peak, float(model.reference(wi, wo).max()))
    return Energy(best, where[0], where[1], peak, normal)


def albedo_warning(model, what: str, e: Energy | None = None) -> str | None:
    """One line when the model's (hence its table's) albedo exceeds 1, with the way out; else None."""
    e = e or energy(model)
    if e.max_albedo <= 1.0:
        return None
    fix = ("`--grazing-cap auto` (or a larger cos_floor in the model file) caps 1/(cos theta_i "
           "cos theta_o) to make it renderable"
           if model.name in CAP_MODELS else "lower its specular scale to make it renderable")
    return (f"warning: {what}: directional albedo reaches {e.max_albedo:.3g} > 1 at theta_i = "
            f"{e.theta_i_deg:g} deg, so a renderer gains energy; {fix} (formats/model.md).")


def grazing_cap(model) -> tuple[float, np.ndarray]:
    """The renderable variant of a paper-form model: (cos_floor, per-channel specular factor).

    The paper form is rho_d / pi + A(wi, wo) / max(cos i cos o, cos_floor), so
    per incidence the albedo is a cheap function of cos_floor once A is
    sampled. cos_floor: the smallest value in [current, 1] whose max albedo is
    <= ALBEDO_TARGET, or 1 where no cap reaches it (bisection in log cos_floor). Where even the
    incidences up to 45 degrees exceed 1 (diffuse plus specular too bright), no
    cap helps: rho_s is first scaled down so they do not, then capped; the
    factor (<= 1; the albedo is linear in rho_s) keeps every channel's max
    albedo <= ALBEDO_TARGET.
    """
    if model.name not in CAP_MODELS:
        raise ValueError(f"the grazing cap applies to {', '.join(CAP_MODELS)}, not {model.name}")
    spec_only = model.with_params(diffuse=0.0, specular=1.0, cos_floor=1.0)  # A: max(cc, 1) = 1
    rule = _h_rule(model)
    parts = []
    for t, p in _incidences(model):
        wi = _direction(t, p)
        wo, jw = _samples(model, wi, *rule)
        a = spec_only.reference(np.broadcast_to(wi, wo.shape), wo)[:, 0] * jw
        parts.append((a, wi[2] * wo[:, 2], float(jw.sum()) / math.pi))
    diffuse, specular = np.asarray(model.params["diffuse"]), np.asarray(model.params["specular"])

    def spec_albedo(floor: float) -> np.ndarray:  # (incidences,) of the unit-specular term
        return np.array([float((a / np.maximum(cc, floor)).sum()) for a, cc, _ in parts])

    def worst(floor: float) -> float:
        return float((diffuse[None, :] * d[:, None] + specular[None, :] * spec_albedo(floor)[:, None]).max())

    d = np.array([dd for _, _, dd in parts])  # the diffuse term's albedo per unit rho_d (~1)
    low = np.array([t <= 45.0 for t, _ in _incidences(model)])

    def factor_for(floor: float, rows) -> np.ndarray:  # largest specular factor keeping rows <= target
        room = ALBEDO_TARGET - diffuse[None, :] * d[rows, None]
        need = specular[None, :] * spec_albedo(floor)[rows, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.clip(np.where(need > room, room / need, 1.0).min(axis=0), 0.0, 1.0)

    # where even normal incidence exceeds 1 no cap helps: scale rho_s for it first
    specular = specular * factor_for(model.params["cos_floor"], low)
    lo, hi = math.log(model.params["cos_floor"]), 0.0
    if worst(math.exp(lo)) <= ALBEDO_TARGET:
        hi = lo
    elif worst(1.0) <= ALBEDO_TARGET:
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if worst(math.exp(mid)) > ALBEDO_TARGET else (lo, mid)
    floor = math.exp(hi)
    total = specular * factor_for(floor, slice(None)) / np.asarray(model.params["specular"]).clip(1e-300)
    return floor, np.where(np.asarray(model.params["specular"]) > 0, total, 1.0)


def energy_provenance(model) -> dict:
    """The grazing-cap note :func:`renderable` left on a model (empty otherwise), for table metadata."""
    prov = getattr(model, "provenance", None) or {}
    return {k: prov[k] for k in ("grazing_cap", "specular_factor") if k in prov}


def parse_grazing_cap(cap: str | float | None) -> str | float | None:
    """--grazing-cap's value: None, "auto" or a cos_floor in [1e-4, 1]; anything else one sentence."""
    from kescl.errors import KesclError

    if cap is None or cap == "auto":
        return cap
    try:
        floor = float(cap)
    except ValueError:
        floor = math.nan
    if not 1e-4 <= floor <= 1.0:     # also refuses nan
        raise KesclError(f"--grazing-cap takes 'auto' or a number in [1e-4, 1], got {cap!r}.")
    return floor


def renderable(model, cap: str | float | None):
    """The model a renderer-bound output is made from, and a note for its provenance.

    cap None: the model as it is; "auto": :func:`grazing_cap` (the cap, and a
    specular factor where the cap alone cannot bring the albedo to 1); a
    number: that cos_floor. Returns (model, note or None).
    """
    from kescl.errors import KesclError

    if cap is None:
        return model, None
    if model.name not in CAP_MODELS:
        raise KesclError(f"--grazing-cap applies to the {', '.join(CAP_MODELS)} model (its cos_floor), "
                         f"not '{model.name}'.")
    factor = np.ones(3)
    cap = parse_grazing_cap(cap)
    if cap == "auto":
        floor, factor = grazing_cap(model)
    else:
        floor = cap
    if np.any(np.asarray(model.params["diffuse"]) > ALBEDO_TARGET):
        raise KesclError(f"{model.source}: the diffuse albedo alone exceeds 1; lower it.")
    note = {"grazing_cap": max(floor, model.params["cos_floor"]), "specular_factor": [float(x) for x in factor]}
    return with_cap(model, note), note


def with_cap(model, note: dict):
    """``model`` with a grazing-cap note applied (its cos_floor, its specular x the factor), the
    note in its provenance: how :func:`renderable` caps, and how a bake remakes the capped model
    from the note its manifest keeps."""
    capped = model.with_params(cos_floor=float(note["grazing_cap"]),
                               specular=np.asarray(model.params["specular"]) * np.asarray(note["specular_factor"]))
    capped.provenance = {**getattr(model, "provenance", {}), **note}
    return capped


def for_renderer(model, cap: str | float | None, what: str):
    """The model a table, USD material or bake is made from, and the lines to tell the user.

    Applies ``cap`` (see :func:`renderable`), then checks the energy: one
    warning line when the albedo still exceeds 1.
    """
    out, note = renderable(model, cap)
    lines = []
    if note:
        lines.append(f"{what}: grazing cap cos_floor = {note['grazing_cap']:.4g}, specular x "
                     f"[{', '.join(f'{x:.4g}' for x in note['specular_factor'])}] "
                     "(recorded in the tables' metadata where the format has any, and in a USD "
                     "material's customData)")
    warning = albedo_warning(out, what)
    if warning:
        lines.append(warning)
    return out, lines
