"""The seed's extended-KES anisotropic reflectance model, in two forms.

Four specular-plane curves rho_0, rho_45, rho_90, rho_135 (the BRDF measured at
theta_d = 45 degrees, i.e. the angle between light and camera held at 90
degrees, with the plane of incidence at orientation psi from the weft) are
sampled at theta_h = 0, step, 2 step, ... . The value at any orientation psi
and any theta_h is the extended KES interpolation (seed eqs. (1)-(2), with the
bias-asymmetry term H that reproduces rho_45 != rho_135):

    1/rho(psi) = cos^4 psi / rho_0 + G sin^2 psi cos^2 psi + sin^4 psi / rho_90
                 + H sin psi cos psi                                      (1)
    G = 2 (1/rho_45 + 1/rho_135) - 1/rho_0 - 1/rho_90,
    H = 1/rho_45 - 1/rho_135                                             (2)

(with rho_45 = rho_135, G is the seed's G' = 4/rho_45 - 1/rho_0 - 1/rho_90).
(1) is evaluated as a weighted sum of the four reciprocals e_k = 1/rho_k,

    1/rho(psi) = w_0 e_0 + w_45 e_45 + w_90 e_90 + w_135 e_135,
    w_0 = c^2 (c-s)(c+s), w_90 = -s^2 (c-s)(c+s),
    w_45 = c s (c+s)^2,   w_135 = -c s (c-s)^2      (c = cos psi, s = sin psi),

which is (1) and (2) rearranged exactly: every weight is a product of factors
with small relative error, so no large packed coefficient (G is ~ -1/rho_0 when
rho_0 is at its 1e-8 floor) cancels, and at a measured orientation three
weights are exactly 0 and one exactly 1.

Rules kescl adds, each documented in formats/model.md:

* Curves in theta_h: ln e_k is interpolated by a monotone (shape-preserving)
  cubic, Fritsch-Carlson slopes (harmonic mean of the neighbouring secants, 0
  at a local extremum, 0 at theta_h = 0 where every curve is even), written
  per interval in Bernstein form. C1, no overshoot (each interval stays
  between its two node values), exact at the nodes.
* Mirror blend: psi = phi_h is undefined at theta_h = 0, so the weights blend
  toward their psi-average 1/4 (the mean of the four reciprocals) as
  W_k = (1 - beta) w_k + beta / 4, beta = (1 - sin^2 theta_h / sin^2 theta_b)^2
  inside theta_b = BLEND_FRACTION step, 0 outside (C1). The blend ends just
  short of the first node (by more than float32's theta_h rounding, where a
  blend weight of 1e-14 beside curves 12 decades apart still shows), so the
  curves are reproduced exactly on the specular plane at every node but
  theta_h = 0, in both precisions. (A 1-degree blend left a
  visible star at the centre of the satin's highlight, where its node-0
  values differ 5x between weft and warp.)
* Pole: for strongly anisotropic inputs the right-hand side of (1) can reach
  zero or go negative between measured orientations. It is floored at
  min_k e_k / pole_cap = 1 / (pole_cap max_k rho_k) at the same theta_h, so
  the interpolant never exceeds pole_cap times the largest of the four curves
  there; the four measured values are untouched (pole_cap >= 1).
  :meth:`KesCurves.poles` reports the nodes where the floor is active.
* Tail: beyond the last node theta_L the curves decay by exp(-k step) per node,
  k = max(1 / tail_efold, the mean log-slope of the last two nodes), instead of
  holding the last value (which diverges near grazing in the paper form):
  extra nodes at the same spacing up to 90 degrees, all four ln e_k raised by
  k m step at the m-th (so the anisotropy contrast keeps its last shape),
  interpolated like any other node (so the tail joins the curve C1).
* Four-leaf correction (seed eq. (3); the printed equation is garbled in the
  source text, this is kescl's reading of it): the KES error is biaxial and
  four-leafed, so rho is multiplied by 1 + a v(theta_h) (1 - beta) |sin 4 psi|^c
  with v the same monotone cubic through u^b at the nodes, u = |rho_0 - rho_90|
  / (rho_0 + rho_90) the curves' anisotropy contrast. b > 0 and c >= 1 (the
  schema's bounds), so the term vanishes for an isotropic fabric (u = 0, no
  0^0 = 1) and at the four measured orientations without amplifying rounding
  (|x|^c with c >= 1 is Lipschitz); a >= -0.9 keeps rho positive.

Forms:

* ``kes`` (seed eq. (6)): f = rho_d / pi + rho_s rho_kes / max(cos theta_i cos theta_o, cos_floor),
  with rho_kes = rho(theta_h, psi) * cos(2 theta_h) / 2, the cosine product of the
  specular-plane geometry, so that with rho_d = 0, rho_s = 1 the model returns the
  measured curves at the measured poses. cos_floor (default 1e-4, the paper
  form) is the grazing cap: raising it makes the table renderable (albedo <= 1).
* ``kes-microfacet``: the KES distribution as a normalised microfacet NDF,
  D(h) = rho(theta_h, phi_h) / Z with Z = integral of rho cos theta_h over the
  hemisphere (by :func:`hemisphere_rule`, which follows the nodes and cusps),
  masking G by the ``masking`` choice: ``smith``, height-correlated
  G = 1 / (1 + Lambda_i + Lambda_o) from D's own projected area, Lambda = B / cos theta
  with B the back-facing projected area (:func:`backfacing_area`, a table read
  bilinearly), the default; or ``v-cavity``, G = min(1, 2 h_z cos theta_i / (wi.h),
  2 h_z cos theta_o / (wo.h)). Smith is the physically consistent one: the masking of the
  distribution D itself (G1 = cos theta / projected area of D toward the direction), where
  V-cavity imposes symmetric V grooves that a measured KES distribution does not have. Seed
  mode's specular-plane factor follows its curves' own Smith G (a fixed point,
  kescl.fit.seed), which is what made it the default (formats/model.md). Z and the Smith table are cached per
  distribution and split at the four-leaf factor (:class:`_LeafSplit`), so a fit
  that moves diffuse, specular and eta reuses them and one that moves a, b, c
  pays a matrix-vector product; and dielectric Fresnel: f = rho_d / pi + rho_s F D G / (4 cos theta_i cos theta_o),
  cos theta_d = |wi + wo| / 2 (symmetric, so reciprocal bit for bit), the
  denominator floored at DEN_FLOOR (pairs within ~1e-5 degrees of the horizon)
  so f stays finite. With rho_d + rho_s <= 1 its directional albedo is <= 1.

Over 500 lines as one module because it is one family: the curves, their
orientation weights, the hemisphere quadrature and the normalisation and
back-facing tables built from them are the KES distribution both forms share,
as their kernels share kernels/kes_dist.h.
"""

from __future__ import annotations

import copy
import math
import threading
from functools import cached_property, lru_cache

import numpy as np

from kescl.errors import KesclError
from kescl.models.base import INV_PI, Model, Param, fresnel_dielectric, half_vector

ORIENTATIONS_DEG = (0, 45, 90, 135)
CURVE_NAMES = ("rho_0", "rho_45", "rho_90", "rho_135")
COS_FLOOR = 1e-4  # default floor of cos(theta_i) cos(theta_o) in the paper form
DEN_FLOOR = 1e-12  # floor of 4 cos(theta_i) cos(theta_o) in the microfacet form
LN_TAIL_MAX = math.log(1e30)  # largest ln(1/rho) a tail node may reach (float32 exp stays finite)
NODE0 = 16  # packed layout: header slots, then N_TABLES tables of one value per interval
N_TABLES = 20  # 4 curves x 4 Bernstein coefficients of ln(1/rho_k), then 4 of the leaf contrast
BLEND_FRACTION = 0.99  # the mirror blend ends at this fraction of the first node
GL_POINTS = 6  # Gauss-Legendre points per quadrature segment
MASKING = ("smith", "v-cavity")  # kes-microfacet's masking choices
DEFAULT_MASKING = "smith"  # G from D itself; seed mode follows it by a fixed point (formats/model.md)
MASK_NT = 46  # Smith table: the direction's cos(theta) at 1, 44/45, ..., 0 (dense toward grazing)
MASK_NP = 24  # ... times phi at 0, 7.5, ..., 172.5 degrees (D is pi-periodic), plus a wrap column
LOBE_PSI_SAMPLES = 1440  # psi samples per half turn measuring the lobe's width (0.125 degree)
GGX_HALF_MAX_WIDTH = 2.0 * math.sqrt(math.sqrt(2.0) - 1.0)  # FWHM of 1 / (1 + x^2)^2: 1.287


def _kes_schema(extra: tuple[Param, ...] = ()) -> tuple[Param, ...]:
    curves = tuple(Param(n, 0, 1e-8, 1e4, None, f"specular-plane BRDF at orientation {d} deg (1/sr), "
                         "one value per theta_h node", fit=False)
                   for n, d in zip(CURVE_NAMES, ORIENTATIONS_DEG))
    return (
        Param("theta_h_step_deg", 1, 0.1, 15.0, 3.0, "spacing of the theta_h nodes (first node at 0)",
              fit=False),
        *curves,
        Param("diffuse", 3, 0.0, 1.0, [0.0, 0.0, 0.0], "Lambertian albedo rho_d, RGB (the seed's dye)"),
        Param("specular", 3, 0.0, 100.0, [1.0, 1.0, 1.0], "specular scale rho_s, RGB"),
        Param("correction_a", 1, -0.9, 20.0, 0.0, "four-leaf correction amplitude a (eq. 3); 0 = off"),
        Param("correction_b", 1, 0.5, 4.0, 1.0, "four-leaf correction contrast exponent b (eq. 3)"),
        Param("correction_c", 1, 1.0, 64.0, 2.0, "four-leaf correction leaf sharpness c (eq. 3)"),
        Param("pole_cap", 1, 1.0, 100.0, 2.0, "cap of the interpolant, as a multiple of the largest "
              "measured value at that theta_h (pole rule)", fit=False),
        Param("tail_efold_deg", 1, 0.5, 45.0, 5.0, "slowest decay past the last node: one e-fold per "
              "this many degrees", fit=False),
        *extra,
    )


def monotone_bernstein(y: np.ndarray, dx: float) -> np.ndarray:
    """Bernstein coefficients (..., 4, n-1) of the C1 monotone cubic through y (..., n).

    Fritsch-Carlson slopes: the harmonic mean of the two neighbouring secants
    where they agree in sign, else 0; 0 at the first node (the curves are even
    in theta_h); the last secant at the last node. The harmonic mean is at
    most twice the smaller secant, so the inner control points y0 + dx m0 / 3,
    y1 - dx m1 / 3 lie between y0 and y1: the cubic is monotone on every
    interval and never leaves its node values' range (no overshoot).
    """
    d = np.diff(y, axis=-1) / dx
    m = np.zeros_like(y)
    a, b = d[..., :-1], d[..., 1:]
    same = a * b > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        m[..., 1:-1] = np.where(same, 2.0 * a * b / np.where(same, a + b, 1.0), 0.0)
    m[..., -1] = d[..., -1]
    y0, y1 = y[..., :-1], y[..., 1:]
    return np.stack([y0, y0 + dx * m[..., :-1] / 3.0, y1 - dx * m[..., 1:] / 3.0, y1], axis=-2)


def bernstein(coef: np.ndarray, i: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Cubic of interval i at local t in [0, 1]: a sum of nonnegative terms times the coefficients."""
    s = 1.0 - t
    return (coef[..., 0, i] * (s * s * s) + coef[..., 1, i] * (3.0 * s * s * t)
            + coef[..., 2, i] * (3.0 * s * t * t) + coef[..., 3, i] * (t * t * t))


def orientation_weights(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(4, ...) weights of e_0, e_45, e_90, e_135 in (1) at cos psi = c, sin psi = s."""
    p, m = c + s, c - s
    return np.stack([c * c * m * p, c * s * p * p, -s * s * m * p, -c * s * m * m])


class KesCurves:
    """The four curves and the interpolation tables both forms share (float64)."""

    def __init__(self, params: dict):
        self.step = math.radians(params["theta_h_step_deg"])
        self.rho = np.stack([params[n] for n in CURVE_NAMES])  # (4, n_measured)
        self.n_measured = self.rho.shape[1]
        self.theta_last = (self.n_measured - 1) * self.step
        slope = -np.mean(np.log(self.rho[:, -1] / self.rho[:, -2])) / self.step
        self.k_tail = max(1.0 / math.radians(params["tail_efold_deg"]), slope)
        # Tail nodes at the same spacing until theta_h = 90 degrees is covered.
        n_extra = max(0, math.ceil((0.5 * math.pi - self.theta_last) / self.step - 1e-9))
        rise = self.k_tail * self.step * np.arange(1, n_extra + 1)
        log_inv = -np.log(self.rho)
        log_inv = np.concatenate([log_inv, np.minimum(log_inv[:, -1:] + rise, LN_TAIL_MAX)], axis=1)
        self.log_inv = log_inv                          # (4, n) ln(1/rho_k) at the nodes
        self.n = log_inv.shape[1]
        self.coef = monotone_bernstein(log_inv, self.step)  # (4, 4, n - 1)
        r0, r90 = np.exp(-log_inv[0]), np.exp(-log_inv[2])
        self.contrast = np.abs(r0 - r90) / (r0 + r90)
        self.inv_cap = 1.0 / params["pole_cap"]
        self.theta_blend = BLEND_FRACTION * self.step  # the mirror blend ends just inside the first node
        self.r2_blend = math.sin(self.theta_blend) ** 2
        self._set_leaf(params["correction_a"], params["correction_b"], params["correction_c"])

    def _set_leaf(self, a: float, b: float, c: float) -> None:
        self.contrast_b = self.contrast ** b  # b >= 0.5: 0 where isotropic
        self.leaf_coef = monotone_bernstein(self.contrast_b, self.step)  # (4, n - 1)
        self.a = a
        self.c = c

    def with_leaf(self, a: float, b: float, c: float) -> "KesCurves":
        """These curves with other four-leaf parameters: only the leaf's tables are rebuilt (the
        rest, which the leaf does not change, is shared read-only), as KesCurves would build them."""
        out = copy.copy(self)
        out._set_leaf(a, b, c)
        return out

    def tables(self) -> np.ndarray:
        """(N_TABLES, n - 1): the kernel's structure of arrays (4 x 4 curve coefficients, 4 leaf)."""
        return np.concatenate([self.coef.reshape(16, -1), self.leaf_coef])

    def _locate(self, theta_h):
        u = np.clip(np.asarray(theta_h, dtype=np.float64) / self.step, 0.0, self.n - 1)
        i = np.minimum(u.astype(np.int64), self.n - 2)
        return i, u - i

    def reciprocals(self, theta_h) -> np.ndarray:
        """(4, ...) e_k = 1/rho_k(theta_h), the interpolated curves."""
        i, t = self._locate(theta_h)
        return np.exp(bernstein(self.coef, i, t))

    def poles(self, psi_steps: int = 180) -> np.ndarray:
        """theta_h (degrees) of the measured nodes where the raw interpolant (1) reaches the floor."""
        psi = (np.arange(psi_steps) + 0.5) * (np.pi / psi_steps)
        w = orientation_weights(np.cos(psi), np.sin(psi))            # (4, psi)
        e = np.exp(self.log_inv[:, : self.n_measured])                # (4, nodes)
        inv = np.einsum("kp,kn->pn", w, e)
        hit = (inv <= e.min(axis=0) * self.inv_cap).any(axis=0)
        return np.degrees(np.nonzero(hit)[0] * self.step)

    def rho_at(self, theta_h: np.ndarray, hx: np.ndarray, hy: np.ndarray) -> np.ndarray:
        """rho(theta_h, psi = phi_h) with the blend, pole, tail and four-leaf rules (float64 reference).

        (hx, hy) is the half vector's in-plane part, of length sin(theta_h);
        only its direction (and length, for the blend) is used.
        """
        theta_h = np.asarray(theta_h, dtype=np.float64)
        i, t = self._locate(theta_h)
        e = np.exp(bernstein(self.coef, i, t))                        # (4, ...) reciprocals
        r = np.hypot(hx, hy)                                          # no underflow near the pole
        safe = np.where(r > 0, r, 1.0)
        c, s = np.where(r > 0, hx / safe, 0.0), np.where(r > 0, hy / safe, 0.0)
        x = np.minimum(r * r / self.r2_blend, 1.0)
        keep = 1.0 - (1.0 - x) ** 2                                   # 1 - beta
        w = keep * orientation_weights(c, s) + 0.25 * (1.0 - keep)
        inv = np.sum(w * e, axis=0)                                   # eq. (1)
        inv = np.maximum(inv, e.min(axis=0) * self.inv_cap)           # pole rule
        return self._leaf(theta_h, hx, hy) / inv                      # eq. (3)

    def condition(self, theta_h: np.ndarray, hx: np.ndarray, hy: np.ndarray) -> np.ndarray:
        """kappa = sum_k e_k / (1/rho): how much rounding in the weights (of psi) is amplified.

        1 for equal curves; large only between orientations whose curves differ by
        decades (near a pole, or beside a measured orientation whose curve is far
        above the others). The kernels' documented bounds scale with it.
        """
        e = self.reciprocals(theta_h)
        return np.sum(e, axis=0) / (1.0 / self.rho_at(theta_h, hx, hy) * self._leaf(theta_h, hx, hy))

    def log_slope(self, theta_h: np.ndarray) -> np.ndarray:
        """max_k |d ln(1/rho_k) / d theta_h| (1/rad): how much an error in theta_h is amplified."""
        i, t = self._locate(theta_h)
        b, s = self.coef, 1.0 - t
        d = 3.0 * ((b[:, 1, i] - b[:, 0, i]) * s * s + 2.0 * (b[:, 2, i] - b[:, 1, i]) * s * t
                   + (b[:, 3, i] - b[:, 2, i]) * t * t) / self.step
        return np.abs(d).max(axis=0)

    def _leaf(self, theta_h, hx, hy):
        if self.a == 0.0:
            return 1.0
        i, t = self._locate(theta_h)
        r = np.hypot(hx, hy)
        safe = np.where(r > 0, r, 1.0)
        c, s = np.where(r > 0, hx / safe, 0.0), np.where(r > 0, hy / safe, 0.0)
        keep = 1.0 - (1.0 - np.minimum(r * r / self.r2_blend, 1.0)) ** 2
        sin4 = 4.0 * c * s * (c - s) * (c + s)
        return 1.0 + self.a * keep * bernstein(self.leaf_coef, i, t) * np.abs(sin4) ** self.c

    def theta_breaks(self) -> np.ndarray:
        """Segment ends in theta_h that a quadrature of rho must respect, up to 90 degrees.

        The nodes (the cubic changes there), the blend edge, and subdivisions
        of any interval where ln(1/rho_k) moves by more than two units (a
        peaked node makes a cusp far narrower than the node spacing), so each
        Gauss-Legendre segment sees exp of a cubic varying by at most e^2.
        Where consecutive intervals are all exactly linear in ln(1/rho) (the
        tail), the node breaks are dropped until the curves have moved by two
        units; runs of intervals where every curve is below 1e-18 of the
        largest value anywhere are merged too (they cannot matter).
        """
        d = np.diff(self.coef, axis=1)                                   # (4, 3, n - 1)
        var = np.abs(d).sum(axis=1).max(axis=0)                          # control-polygon variation
        parts = np.clip(np.ceil(var / 2.0), 1, 256).astype(int)
        linear = np.all(np.abs(d - d[:, :1]) <= 1e-9 * (1.0 + np.abs(d[:, :1])), axis=(0, 1))
        low = self.coef.min(axis=(0, 1))                 # ln(1/rho) of each interval's largest value
        negligible = low > low.min() + math.log(1e18)
        pieces, moved = [], np.inf
        for i, k in enumerate(parts):
            smooth_join = i > 0 and ((linear[i] and linear[i - 1]) or (negligible[i] and negligible[i - 1]))
            if smooth_join and moved + var[i] <= 2.0:
                moved += var[i]
                continue
            pieces.append(i * self.step + self.step * np.arange(k) / k)
            moved = var[i] if k == 1 else np.inf
        breaks = np.concatenate(pieces + [[self.theta_blend, 0.5 * np.pi]])
        return np.unique(breaks[breaks <= 0.5 * np.pi])


def gauss_segments(breaks: np.ndarray, n: int = GL_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on every segment between consecutive breaks."""
    x, w = np.polynomial.legendre.leggauss(n)
    a, b = breaks[:-1, None], breaks[1:, None]
    half = 0.5 * (b - a)
    return ((a + b) * 0.5 + half * x).ravel(), (half * w).ravel()


def psi_breaks(period: float, levels: int = 6) -> np.ndarray:
    """Segment ends in psi over [0, period): octants (the leaf's cusps at multiples of 45 degrees),
    each in 8 equal parts, the first and last graded 4x toward the measured orientations,
    where a curve far below the others makes a spike ~(rho_min / rho_max)^(1/4) rad wide."""
    oct_ = np.pi / 4
    fine = oct_ / 8 * 4.0 ** -np.arange(levels + 1)
    one = np.unique(np.concatenate([np.linspace(0, oct_, 9), fine, oct_ - fine, [0.0]]))
    return np.unique(np.concatenate([k * oct_ + one for k in range(int(round(period / oct_)))]))


def hemisphere_rule(curves: KesCurves, period: float = math.pi):
    """Product rule over (theta_h in [0, 90 deg], psi in [0, period)) for integrals of rho.

    Returns theta, psi (broadcastable grids) and weights including sin(theta_h)
    (the solid angle). Stated error bound for Z: 1e-6 relative, tested against
    nested adaptive scipy.integrate.quad (tests/test_kes_numerics.py; measured
    4e-9 on the satin preset, 1e-13 on a peaked node). Pole-floor kinks are not
    followed; they cost accuracy only where the floor is active.
    """
    th, wt = gauss_segments(curves.theta_breaks())
    ps, wp = gauss_segments(psi_breaks(period))
    return th[:, None], ps[None, :], (wt * np.sin(th))[:, None] * wp[None, :]


LEAF_PARAMS = ("correction_a", "correction_b", "correction_c")
SHAPE_PARAMS = ("theta_h_step_deg", *CURVE_NAMES, "pole_cap", "tail_efold_deg")  # rho apart from the leaf


def _key(params: dict, names) -> tuple:
    return tuple((n, params[n].tobytes() if isinstance(params[n], np.ndarray) else params[n]) for n in names)


def _params_of(key: tuple) -> dict:
    return {n: (np.frombuffer(v) if isinstance(v, bytes) else v) for n, v in key}


def _distribution_key(params: dict) -> tuple:
    """What rho(theta_h, psi) depends on (not diffuse, specular or eta), hashable."""
    return _key(params, (*SHAPE_PARAMS, *LEAF_PARAMS))


@lru_cache(maxsize=16)
def _leafless_curves(shape_key: tuple) -> KesCurves:
    """The curves of a distribution shape (SHAPE_PARAMS) with the leaf off: what a new a, b, c keeps."""
    return KesCurves({**_params_of(shape_key), "correction_a": 0.0, "correction_b": 1.0, "correction_c": 1.0})


@lru_cache(maxsize=64)
def _curves(key: tuple) -> KesCurves:
    # a fit moves a, b and c far more often than the curves: their shape part is kept
    leaf = _params_of(key[len(SHAPE_PARAMS):])
    return _leafless_curves(key[: len(SHAPE_PARAMS)]).with_leaf(
        leaf["correction_a"], leaf["correction_b"], leaf["correction_c"])


def curves_of(params: dict) -> KesCurves:
    """The (shared, read-only) KesCurves of a parameter set, built once per distribution."""
    return _curves(_distribution_key(params))


class _LeafSplit:
    """Integrals of rho over a hemisphere rule, split at the four-leaf factor.

    rho = L / inv (KesCurves.rho_at) with L = 1 + a g(theta_h) h(psi), g = (1 - beta) v_b,
    h = |sin 4 psi|^c: a sum of rho times a weight w over the rule is
    sum(w / inv) + a g . (w / inv) . h. The first and the matrix w / inv depend on the
    curves, step, pole cap and tail alone, so they are kept while a fit moves a, b and c,
    which then cost one matrix-vector product instead of the whole rule (and the same
    sum, reordered).
    """

    def __init__(self, shape_key: tuple, period: float):
        cv = _leafless_curves(shape_key)
        T, P, self.weight = hemisphere_rule(cv, period)
        self.theta, self.psi = T[:, 0], P[0]
        st = np.sin(T)
        self.plain = cv.rho_at(T, st * np.cos(P), st * np.sin(P))          # rho without the leaf
        x = np.minimum(np.sin(self.theta) ** 2 / cv.r2_blend, 1.0)
        self.keep = 1.0 - (1.0 - x) ** 2                                    # 1 - beta
        c, s = np.cos(self.psi), np.sin(self.psi)
        self.sin4 = np.abs(4.0 * c * s * (c - s) * (c + s))
        self.locate = cv._locate(self.theta)

    def g(self, cv: KesCurves) -> np.ndarray:
        return self.keep * bernstein(cv.leaf_coef, *self.locate)


@lru_cache(maxsize=16)
def _z_split(shape_key: tuple) -> tuple:
    split = _LeafSplit(shape_key, math.pi)
    mass = split.plain * np.cos(split.theta)[:, None] * split.weight
    return split, mass, float(mass.sum())


@lru_cache(maxsize=256)
def _normalisation(key: tuple) -> float:
    # A fit changes diffuse, specular and eta far more often than the curves, and the
    # four-leaf parameters without them: the leafless part of the rule is kept (_LeafSplit).
    cv = _curves(key)
    split, mass, plain = _z_split(key[: len(SHAPE_PARAMS)])
    if cv.a == 0.0:
        return 2.0 * plain
    # einsum, not BLAS (whose threads contend with the OpenCL device's during a fit: losses.py);
    # two contractions, not one over three operands (which einsum loops over naively: 4x slower)
    leaf = np.einsum("t,t->", split.g(cv), np.einsum("tp,p->t", mass, split.sin4 ** cv.c))
    return float(2.0 * (plain + cv.a * leaf))  # psi over [0, pi): x2 by the period


def normalisation(params: dict) -> float:
    """Z = integral over the hemisphere of rho(theta_h, psi) cos(theta_h) d omega."""
    return _normalisation(_distribution_key(params))


def _mask_directions() -> np.ndarray:
    th = np.arccos(np.linspace(1.0, 0.0, MASK_NT))[:, None]
    ph = (np.arange(MASK_NP) * (math.pi / MASK_NP))[None, :]
    return np.stack(np.broadcast_arrays(np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)),
                    -1).reshape(-1, 3)


class _BackfacingRule:
    """The Smith table's rule for one distribution shape (curves, step, pole cap, tail): a full
    turn of psi (Z's half-turn rule and its copy turned by pi), its leafless mass rho0 dm per
    point, and per (row, table direction) the arc of psi points whose facets face away from the
    direction (:func:`_backfacing_arcs`), all on the OpenCL device once. A table for given
    four-leaf parameters then costs two small launches (kernels/kes_backfacing.cl): prefix sums
    over psi per row, arc sums per direction. The rule's device buffers are rewritten by every
    table, so one table at a time (a lock: a Dask worker may run fits in threads).

    The arcs: -w.m > 0 exactly where cos(psi - phi_w - pi) > kappa = cos theta_w cos theta_r /
    (sin theta_w sin theta_r), an arc of half-width arccos(kappa) (none where kappa >= 1: a
    facet at theta_r faces away from w only if theta_r + theta_w > 90 degrees). A point the
    arccos's rounding puts on the wrong side has -w.m within a few ulps of 0, so the sums do
    not see it. Rows holding none of the leafless mass (points under 1e-14 of its mean, which
    B cannot notice: the leaf factor is at most 21) are left out; most of a narrow lobe's are.
    """

    def __init__(self, shape_key: tuple):
        import pyopencl as cl

        from kescl.cl.context import build_program, get_context

        # Z's half-turn rule and its copy turned by pi (rho is pi-periodic; max(-w.m, 0) is not):
        # Z and B share one evaluation of rho per distribution shape
        self.split = split = _z_split(shape_key)[0]
        psi = np.concatenate([split.psi, split.psi + math.pi])
        self.sin4 = np.tile(split.sin4, 2)
        mass = np.tile(split.plain * split.weight, 2)                           # (theta, psi)
        mass = np.where(mass > 1e-14 * mass.sum() / mass.size, mass, 0.0)
        st, ct = np.sin(split.theta), np.cos(split.theta)
        self.rows = rows = np.nonzero(mass.any(axis=1) & (st > 0.0))[0]
        w = _mask_directions()
        arcs = _backfacing_arcs(split.theta.tobytes(), psi.tobytes())[rows]
        # per table row (a work-group: one theta_w, every phi_w), the first rule row with an arc
        held = (arcs[..., 0] != arcs[..., 1]).reshape(rows.size, MASK_NT, MASK_NP).any(axis=2)
        start = np.where(held.any(axis=0), np.argmax(held, axis=0), rows.size)
        ctx, mf = get_context(), cl.mem_flags
        up = lambda a, t=np.float64: cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,  # noqa: E731
                                               hostbuf=np.ascontiguousarray(a, dtype=t))
        self.n_psi = psi.size
        self.mass, self.cp, self.sp = up(mass[rows]), up(np.cos(psi)), up(np.sin(psi))
        self.dirs, self.trig = up(w), up(np.stack([st[rows], ct[rows]], axis=1))
        self.arcs, self.start = up(arcs, np.int32), up(start, np.int32)
        self.q = cl.Buffer(ctx, mf.READ_WRITE, rows.size * 3 * (psi.size + 1) * 8)
        self.h, self.g = cl.Buffer(ctx, mf.READ_ONLY, psi.size * 8), cl.Buffer(ctx, mf.READ_ONLY, rows.size * 8)
        self.out = cl.Buffer(ctx, mf.WRITE_ONLY, w.shape[0] * 8)
        program = build_program(("kes_backfacing.cl",), True)
        self.prefix = cl.Kernel(program, "kes_backfacing_prefix")
        self.prefix.set_args(self.mass, self.cp, self.sp, self.h, self.g, np.int32(psi.size), self.q)
        self.table = cl.Kernel(program, "kes_backfacing_table")
        self.table.set_args(self.dirs, self.trig, self.arcs, self.q, np.int32(rows.size), np.int32(psi.size),
                            self.start, self.out)
        self.lock = threading.Lock()

    def sums(self, cv: KesCurves) -> np.ndarray:
        """(MASK_NT * MASK_NP,) B before normalisation: the rule's sum of max(-w.m, 0) rho dm."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        q = get_queue()
        # h and g stay referenced until the blocking read below, which follows their writes
        h = self.sin4 ** cv.c
        g = cv.a * self.split.g(cv)[self.rows] if cv.a != 0.0 else np.zeros(self.rows.size)
        out = np.empty(MASK_NT * MASK_NP)
        with self.lock:
            cl.enqueue_copy(q, self.h, h, is_blocking=False)
            cl.enqueue_copy(q, self.g, g, is_blocking=False)
            cl.enqueue_nd_range_kernel(q, self.prefix, (self.rows.size,), None)
            cl.enqueue_nd_range_kernel(q, self.table, (MASK_NT * MASK_NP,), (MASK_NP,))
            cl.enqueue_copy(q, out, self.out)  # blocking: after the writes, in queue order
        return out


@lru_cache(maxsize=8)
def _backfacing_arcs(theta: bytes, psi: bytes) -> np.ndarray:
    """(theta rows, table directions, 2) int32: per row and direction, the first and end index of
    the psi points (sorted, a full turn) whose facets face away from the direction (both 0 where
    none does). Kept by the rows alone: seed mode's rounds of curves share one theta rule."""
    th, ps = np.frombuffer(theta), np.frombuffer(psi)
    st, ct = np.sin(th), np.cos(th)
    w = _mask_directions()
    sw = np.hypot(w[:, 0], w[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (w[None, :, 2] * ct[:, None]) / (sw[None, :] * st[:, None])   # (rows, W)
    reach = (sw[None, :] > 0.0) & (st[:, None] > 0.0) & (kappa < 1.0)
    half = np.arccos(np.clip(np.where(reach, kappa, 1.0), -1.0, 1.0))
    centre = np.mod(np.arctan2(w[:, 1], w[:, 0]) + math.pi, 2.0 * math.pi)[None, :]
    first = np.searchsorted(ps, np.mod(centre - half, 2.0 * math.pi), side="right")  # strictly inside
    end = np.searchsorted(ps, np.mod(centre + half, 2.0 * math.pi), side="left")
    return np.where(reach[..., None], np.stack([first, end], -1), 0).astype(np.int32)


@lru_cache(maxsize=4)
def _backfacing_rule(shape_key: tuple) -> _BackfacingRule:
    return _BackfacingRule(shape_key)


def backfacing_area_reference(params: dict) -> np.ndarray:
    """:func:`backfacing_area` by the direct float64 NumPy sum over the same rule (the tests'
    twin of the device's prefix sums): every point, every direction, no arcs."""
    cv = curves_of(params)
    T, P, W = hemisphere_rule(cv, 2.0 * math.pi)
    st = np.sin(T)
    x, y = st * np.cos(P), st * np.sin(P)
    m = np.stack(np.broadcast_arrays(x, y, np.cos(T)), -1).reshape(-1, 3)
    d = (cv.rho_at(T, x, y) * W).ravel() / normalisation(params)
    out = np.array([np.sum(np.maximum(-(m @ w), 0.0) * d) for w in _mask_directions()])
    out = out.reshape(MASK_NT, MASK_NP)
    out[0] = 0.0
    return np.concatenate([out, out[:, :1]], axis=1)


@lru_cache(maxsize=256)
def _backfacing_table(key: tuple) -> np.ndarray:
    # Like Z, once per distribution (it depends on nothing else), with D normalised by the
    # cached Z; a fit that moves only a, b and c keeps the rule (_BackfacingRule) on the device.
    out = _backfacing_rule(key[: len(SHAPE_PARAMS)]).sums(_curves(key))
    out = out.reshape(MASK_NT, MASK_NP) / _normalisation(key)
    out[0] = 0.0  # the normal sees no back-facing facet
    return np.concatenate([out, out[:, :1]], axis=1)  # wrap column: phi = pi is phi = 0


def backfacing_area(params: dict) -> np.ndarray:
    """(MASK_NT, MASK_NP + 1) B(theta, phi) = integral of max(-w.m, 0) D(m) dm over the hemisphere.

    The projected area of the NDF toward w is A = cos(theta) + B (the mean
    normal of a two-fold symmetric D is the z axis), so the Smith
    Lambda = A / cos(theta) - 1 = B / cos(theta) >= 0, 0 wherever no facet
    faces away from w. Tabulated on a regular (cos theta, phi) grid, phi in
    [0, pi] (the last column repeats the first): regular in cos theta puts
    the nodes 1.3 degrees apart at grazing, where B varies fastest, and 12
    near the normal, where B is flat (even in theta). Read with
    :func:`bilinear_backfacing`.
    """
    return _backfacing_table(_distribution_key(params))


def bilinear_backfacing(table: np.ndarray, w: np.ndarray) -> np.ndarray:
    """B at unit directions w (N, 3), bilinear in (cos theta, phi mod pi): continuous everywhere
    (row 0 is constant, the wrap column closes phi), the kernels' kes_backfacing."""
    phi = np.mod(np.arctan2(w[:, 1], w[:, 0]), math.pi)
    u = np.clip((1.0 - np.clip(w[:, 2], 0.0, 1.0)) * (MASK_NT - 1), 0.0, MASK_NT - 1)
    v = np.clip(phi * (MASK_NP / math.pi), 0.0, MASK_NP)
    i = np.minimum(u.astype(np.int64), MASK_NT - 2)
    j = np.minimum(v.astype(np.int64), MASK_NP - 1)
    t, s = u - i, v - j
    row0 = table[i, j] + s * (table[i, j + 1] - table[i, j])
    row1 = table[i + 1, j] + s * (table[i + 1, j + 1] - table[i + 1, j])
    return row0 + t * (row1 - row0)


class _KesBase(Model):
    kernel_headers = ("kes_dist.h",)
    # Fitter capabilities (see Model): the curves come from the specular plane (seed mode).
    seed_curves = CURVE_NAMES
    curve_step_param = "theta_h_step_deg"
    seed_neutral = {"diffuse": [0.0] * 3, "specular": [1.0] * 3, "correction_a": 0.0}
    leaf_params = ("correction_a", "correction_b", "correction_c")
    leaf_shape_param = "correction_c"

    def _check_joint(self, params):
        lengths = {n: len(params[n]) for n in CURVE_NAMES}
        if len(set(lengths.values())) != 1:
            raise KesclError(f"{self.source}: the four KES curves must have one value per theta_h node "
                             f"each, got lengths {lengths}.")
        if (lengths["rho_0"] - 1) * params["theta_h_step_deg"] > 90.0 + 1e-9:
            raise KesclError(f"{self.source}: the KES curves reach beyond theta_h = 90 degrees; "
                             "drop nodes or reduce theta_h_step_deg.")

    @cached_property
    def _distribution(self) -> tuple:
        # the caches' key, made once per model (pack reads the curves, Z and the Smith table)
        return _distribution_key(self.params)

    @property
    def curves(self) -> KesCurves:
        return _curves(self._distribution)

    @property
    def mirror_symmetric(self) -> bool:
        # equal bias curves and an even leaf term -> f(x, -y) = f(x, y).
        return bool(np.array_equal(self.params["rho_45"], self.params["rho_135"]))

    @property
    def kernel_defines(self) -> tuple[str, ...]:
        # With a = 0 the four-leaf term is 1 everywhere: a program without it
        # skips the leaf power (a log and an exp per evaluation).
        return ("KES_NO_CORRECTION",) if self.params["correction_a"] == 0.0 else ()

    half_vector_anisotropy = True  # rho(theta_h, phi_h); Smith masking (kes-microfacet) aside

    @property
    def iso_mirror_symmetric(self) -> bool:
        # rho depends on the half vector alone and the remaining factors on
        # cos(theta_i), cos(theta_o) (symmetrically) and cos(theta_d): see
        # Model.iso_mirror_symmetric. True even when rho_45 != rho_135.
        return True

    def poles(self) -> np.ndarray:
        return self.curves.poles()

    def rotation_kinks(self) -> str | None:
        # the pole floor is a max over psi: rho has a kink wherever it takes over
        return "pole floor" if len(self.poles()) else None

    def grid_rotation_values(self, az: np.ndarray) -> np.ndarray:
        """Per rotation psi = az (kernels/kes_dist.h): the four orientation weights of eq. (1),
        the leaf's |sin 4 psi|^c and psi mod pi in Smith-table columns."""
        w = orientation_weights(np.cos(az), np.sin(az))
        leaf = np.abs(np.sin(4.0 * az)) ** self.params["correction_c"]
        return np.stack([*w, leaf, np.mod(az, math.pi) * (MASK_NP / math.pi)], axis=1)

    def lobe_azimuth_width(self) -> float:
        """The narrowest width of rho(theta_h, psi) in psi, over the theta_h where rho's peak
        is above 1e-6 of its largest (below that no table cell counts): its full width at
        half maximum over 1.287, which for GGX's grazing profile 1 / (1 + psi^2 / w^2)^2 is
        w = alpha_lo / alpha_hi (the GGX model's rule). Where the pole rule is active
        (poles()) rho has kinks in psi and the rotation average converges only
        algebraically, which no width describes (BENCHMARKS.md): rotation_kinks says so,
        and kescl.tabulate.rotations_for measures the count instead."""
        theta = np.radians(np.arange(0.25, 90.0, 0.5))[:, None]
        psi = (np.arange(LOBE_PSI_SAMPLES) + 0.5) * (math.pi / LOBE_PSI_SAMPLES)
        rho = self.curves.rho_at(theta, np.sin(theta) * np.cos(psi), np.sin(theta) * np.sin(psi))
        peak = rho.max(axis=1)
        width = np.mean(rho >= 0.5 * peak[:, None], axis=1) * (math.pi / GGX_HALF_MAX_WIDTH)
        return float(min(1.0, width[peak >= 1e-6 * peak.max()].min()))

    def _pack(self, z: float, eta: float, cos_floor: float) -> np.ndarray:
        cv, p = self.curves, self.params
        head = np.zeros(NODE0)
        head[:4] = [cv.n - 1, 1.0 / cv.step, 1.0 / cv.r2_blend, cv.inv_cap]
        head[4:7] = p["diffuse"]
        head[7:10] = p["specular"]
        head[10:14] = [cv.a, cv.c, eta, cos_floor]
        table = cv.tables().copy()
        table[:16] += math.log(z)  # fold 1/Z into the reciprocals: rho / Z = 1 / (Z e)
        return np.concatenate([head, table.ravel()])

    def _rho(self, h: np.ndarray) -> np.ndarray:
        r = np.hypot(h[:, 0], h[:, 1])
        theta_h = np.arctan2(r, h[:, 2])  # arccos loses digits near 0
        return self.curves.rho_at(theta_h, h[:, 0], h[:, 1])

    def condition(self, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(kappa, log-slope) of KesCurves at the pairs' half vectors: the kernels' error
        bounds scale with them (formats/model.md, "Numerical guarantees")."""
        h = half_vector(wi, wo)
        th = np.arctan2(np.hypot(h[:, 0], h[:, 1]), h[:, 2])
        return self.curves.condition(th, h[:, 0], h[:, 1]), self.curves.log_slope(th)


class KesModel(_KesBase):
    name = "kes"
    kernel_file = "kes.cl"
    example_file = "kes-satin.json"
    summary = "the seed's extended-KES model, BRDF form of eq. (6)"
    schema = _kes_schema((Param("cos_floor", 1, COS_FLOOR, 1.0, COS_FLOOR,
                                "grazing cap: floor of cos(theta_i) cos(theta_o) (1e-4 = the paper "
                                "form; larger values bound the albedo)", fit=False),))

    def pack(self) -> np.ndarray:
        return self._pack(1.0, 0.0, self.params["cos_floor"])

    def reference(self, wi, wo):
        p = self.params
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        h = half_vector(wi, wo)
        cos2h = np.maximum(2.0 * h[:, 2] ** 2 - 1.0, 0.0)            # cos 2 theta_h
        rho_kes = self._rho(h) * 0.5 * cos2h
        cc = np.maximum(wi[:, 2] * wo[:, 2], p["cos_floor"])
        spec = np.where(up, rho_kes / cc, 0.0)                        # eq. (6)
        diff = np.where(up, INV_PI, 0.0)
        return diff[:, None] * p["diffuse"] + spec[:, None] * p["specular"]


class KesMicrofacet(_KesBase):
    name = "kes-microfacet"
    kernel_file = "kes_microfacet.cl"
    example_file = "kes-microfacet-satin.json"
    summary = "the KES distribution as a normalised microfacet NDF (Smith or V-cavity masking, Fresnel)"
    schema = _kes_schema((Param("eta", 1, 1.01, 3.0, 1.57, "relative refractive index (Fresnel)"),))
    choices = (Param.choice("masking", MASKING, DEFAULT_MASKING, "shadowing-masking: smith "
                            "(height-correlated, from D's own projected area) or v-cavity"),)
    earlier_choice_defaults = {1: {"masking": "v-cavity"}}  # the default until model files of version 2
    # V-cavity needs no Smith table for each new distribution: its evaluations on the global stage's
    # stride cost a third of Smith's (the starts it finds serve both maskings, fitter.run_fit)
    shared_search_choices = {"masking": "v-cavity"}
    fresnel_params = ("eta",)
    energy_budget = ("specular", "diffuse", 1.0)
    curves_normalised = True

    def _check_joint(self, params):
        super()._check_joint(params)
        total = params["diffuse"] + params["specular"]
        if np.any(total > 1.0 + 1e-12):
            raise KesclError(f"{self.source}: kes-microfacet needs diffuse + specular <= 1 in every "
                             f"channel (energy conservation), got {total.tolist()}.")

    @cached_property
    def z(self) -> float:
        return _normalisation(self._distribution)

    @property
    def smith(self) -> bool:
        return self.params["masking"] == "smith"

    @property
    def half_vector_anisotropy(self) -> bool:
        return not self.smith  # Smith's B reads each direction's own azimuth

    def rotation_kinks(self) -> str | None:
        # B is bilinear in phi: G has a kink wherever a direction crosses a table column
        kinks = [k for k in ("Smith table" if self.smith else None, super().rotation_kinks()) if k]
        return " and ".join(kinks) or None

    @cached_property
    def backfacing(self) -> np.ndarray:
        """The Smith table B(theta, phi) (zeros for V-cavity masking, which reads none)."""
        return _backfacing_table(self._distribution) if self.smith else np.zeros((MASK_NT, MASK_NP + 1))

    @classmethod
    def seed_factor_follows_curves(cls, params: dict) -> bool:
        # Smith's G follows D; V-cavity's is the geometry's alone
        return params.get("masking", DEFAULT_MASKING) == "smith"

    @classmethod
    def choice_defines(cls, params: dict) -> tuple[str, ...]:
        # the masking not chosen is left out (of a fit's program too: it computed both)
        masking = params.get("masking", next(p.default for p in cls.choices if p.name == "masking"))
        smith = masking == "smith"
        return ("KES_NO_VCAVITY" if smith else "KES_NO_SMITH",)

    @property
    def kernel_defines(self) -> tuple[str, ...]:
        return (*super().kernel_defines, *self.choice_defines(self.params))

    def pack(self) -> np.ndarray:
        p = self._pack(self.z, self.params["eta"], DEN_FLOOR)
        p[14] = 1.0 if self.smith else 0.0
        return np.concatenate([p, self.backfacing.ravel()])  # after the curve tables

    def reference(self, wi, wo):
        p = self.params
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        ci = np.maximum(wi[:, 2], 0.0)
        co = np.maximum(wo[:, 2], 0.0)
        h = half_vector(wi, wo)
        D = self._rho(h) / self.z
        # cos theta_d = |wi + wo| / 2 = ((wi + wo) . h) / 2: symmetric in wi, wo
        cd = np.clip(0.5 * np.sum((wi + wo) * h, axis=1), 1e-300, 1.0)
        if self.smith:
            # height-correlated G = 1 / (1 + Lambda_i + Lambda_o), Lambda = B / cos theta:
            # G / (4 ci co) = 1 / (4 (ci co + (B_i co + B_o ci))), no division by a cosine,
            # and the sum in brackets is symmetric bit for bit.
            bi = bilinear_backfacing(self.backfacing, wi)
            bo = bilinear_backfacing(self.backfacing, wo)
            den = 4.0 * (ci * co + (bi * co + bo * ci))
        else:
            # G / (4 ci co) with G = min(1, 2 h_z min(ci, co) / cd), written without
            # dividing by a cosine: 1 / max(4 ci co, 2 cd max(ci, co) / h_z).
            den = np.maximum(4.0 * ci * co, 2.0 * cd * np.maximum(ci, co) / np.maximum(h[:, 2], 1e-300))
        F = fresnel_dielectric(cd, p["eta"])
        spec = np.where(up, F * D / np.maximum(den, DEN_FLOOR), 0.0)
        diff = np.where(up, INV_PI, 0.0)
        return diff[:, None] * p["diffuse"] + spec[:, None] * p["specular"]
