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
Between nodes the reciprocals 1/rho_psi are interpolated linearly in theta_h
(so (1) holds at every theta_h, and exactly at the four measured orientations).
psi is the half vector's azimuth phi_h; at theta_h = 0 exactly, where phi_h is
undefined, the psi-average of (1) is used (3/8 c0 + 1/8 G + 3/8 c90).

Rules kescl adds, each documented in formats/model.md:

* Pole: for strongly anisotropic inputs the right-hand side of (1) can reach
  zero or go negative between measured orientations. The reciprocal is floored
  at 1 / (pole_cap * max(rho_0, rho_45, rho_90, rho_135)) at each node, so the
  interpolant never exceeds pole_cap times the largest measured value there;
  the four measured values are untouched (pole_cap >= 1). :meth:`KesCurves.poles`
  reports where the floor is active.
* Tail: beyond the last node theta_L the curves decay by exp(-k step) per node,
  k = max(1 / tail_efold, the mean log-slope of the last two nodes), instead of
  holding the last value (which diverges near grazing in the paper form): the
  node tables are extended at the same spacing up to 90 degrees with all four
  reciprocals multiplied by exp(k m step) at the m-th extra node (so G, H and
  the anisotropy contrast keep their last shape), and interpolated like any
  other node.
* Four-leaf correction (seed eq. (3); the printed equation is garbled in the
  source text, this is kescl's reading of it): the KES error is biaxial and
  four-leafed, so rho is multiplied by 1 + a u(theta_h)^b |sin 4 psi|^c with
  u = |rho_0 - rho_90| / (rho_0 + rho_90) the curves' anisotropy contrast. It
  vanishes at the four measured orientations; a >= -0.9 keeps rho positive.
  The seed's fitted a = 4, b = 0.9, c = 50 lie inside the bounds.

Forms:

* ``kes`` (seed eq. (6)): f = rho_d / pi + rho_s rho_kes / (cos theta_i cos theta_o),
  with rho_kes = rho(theta_h, psi) * cos(2 theta_h) / 2, the cosine product of the
  specular-plane geometry, so that with rho_d = 0, rho_s = 1 the model returns the
  measured curves at the measured poses. cos theta_i cos theta_o is floored at
  COS_FLOOR so grazing pairs stay finite.
* ``kes-microfacet``: the KES distribution as a normalised microfacet NDF,
  D(h) = rho(theta_h, phi_h) / Z with Z = integral of rho cos theta_h over the
  hemisphere, V-cavity masking G = min(1, 2 h_z cos theta_i / (wi.h),
  2 h_z cos theta_o / (wo.h)) and dielectric Fresnel:
  f = rho_d / pi + rho_s F(wi.h) D G / (4 cos theta_i cos theta_o).
  Reciprocal by construction; with rho_d + rho_s <= 1 its directional albedo is <= 1.
"""

from __future__ import annotations

import math
from functools import cached_property, lru_cache

import numpy as np

from kescl.errors import KesclError
from kescl.models.base import INV_PI, Model, Param, fresnel_dielectric, half_vector

ORIENTATIONS_DEG = (0, 45, 90, 135)
CURVE_NAMES = ("rho_0", "rho_45", "rho_90", "rho_135")
COS_FLOOR = 1e-4  # floor of cos(theta_i) cos(theta_o) in the paper form
TAIL_INV_MAX = 1e30  # largest reciprocal a tail node may reach
NODE0 = 16  # packed layout: header slots, then six node tables (c0, G, c90, H, floor, u^b)
# Quadrature of the microfacet normalisation Z (midpoint rule).
Z_THETA_STEPS = 1024
Z_PSI_STEPS = 64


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
        Param("correction_b", 1, 0.0, 4.0, 1.0, "four-leaf correction contrast exponent b (eq. 3)"),
        Param("correction_c", 1, 0.5, 64.0, 2.0, "four-leaf correction leaf sharpness c (eq. 3)"),
        Param("pole_cap", 1, 1.0, 100.0, 2.0, "cap of the interpolant, as a multiple of the largest "
              "measured value at that theta_h (pole rule)", fit=False),
        Param("tail_efold_deg", 1, 0.5, 45.0, 5.0, "slowest decay past the last node: one e-fold per "
              "this many degrees", fit=False),
        *extra,
    )


class KesCurves:
    """The four curves and the node tables both forms share (float64)."""

    def __init__(self, params: dict):
        self.step = math.radians(params["theta_h_step_deg"])
        self.rho = np.stack([params[n] for n in CURVE_NAMES])  # (4, n_measured)
        self.n_measured = self.rho.shape[1]
        self.theta_last = (self.n_measured - 1) * self.step
        slope = -np.mean(np.log(self.rho[:, -1] / self.rho[:, -2])) / self.step
        self.k_tail = max(1.0 / math.radians(params["tail_efold_deg"]), slope)
        # Tail nodes at the same spacing until theta_h = 90 degrees is covered.
        n_extra = max(0, math.ceil((0.5 * math.pi - self.theta_last) / self.step - 1e-9))
        growth = np.exp(self.k_tail * self.step * np.arange(1, n_extra + 1))
        inv = 1.0 / self.rho
        # capped so the float32 kernel's packed tables stay finite (rho >= 1e-30 /sr)
        inv = np.concatenate([inv, np.minimum(inv[:, -1:] * growth, TAIL_INV_MAX)], axis=1)
        self.n = inv.shape[1]
        i0, i45, i90, i135 = inv
        self.c0, self.c90 = i0, i90
        self.G = 2.0 * (i45 + i135) - i0 - i90                                  # eq. (2)
        self.H = i45 - i135
        self.floor = 1.0 / (params["pole_cap"] * (1.0 / inv).max(axis=0))
        r0, r90 = 1.0 / i0, 1.0 / i90
        self.contrast_b = (np.abs(r0 - r90) / (r0 + r90)) ** params["correction_b"]
        self.a = params["correction_a"]
        self.c = params["correction_c"]

    def node_table(self) -> np.ndarray:
        """(6, n_nodes): c0, G, c90, H, pole floor, contrast^b (the kernel's structure of arrays)."""
        return np.stack([self.c0, self.G, self.c90, self.H, self.floor, self.contrast_b])

    def poles(self, psi_steps: int = 180) -> np.ndarray:
        """theta_h (degrees) of the nodes where the raw interpolant (1) reaches the floor."""
        psi = (np.arange(psi_steps) + 0.5) * (np.pi / psi_steps)
        inv = self._raw_inv(np.cos(psi)[:, None], np.sin(psi)[:, None],
                            self.c0, self.G, self.c90, self.H)
        hit = (inv <= self.floor).any(axis=0)[: self.n_measured]
        return np.degrees(np.nonzero(hit)[0] * self.step)

    @staticmethod
    def _raw_inv(c, s, c0, G, c90, H):
        c2, s2 = c * c, s * s
        return c0 * c2 * c2 + G * s2 * c2 + c90 * s2 * s2 + H * s * c  # eq. (1)

    def rho_at(self, theta_h: np.ndarray, hx: np.ndarray, hy: np.ndarray) -> np.ndarray:
        """rho(theta_h, psi = phi_h) with the pole, tail and four-leaf rules (float64 reference).

        At theta_h = 0 exactly the kernel blends to the psi-average with weight
        t = tiny / (r^2 + tiny); here that is the exact switch (they differ only
        for r^2 below 1e-30).
        """
        u = np.clip(theta_h / self.step, 0.0, self.n - 1)
        i = np.minimum(u.astype(np.int64), self.n - 2)
        w = u - i
        lerp = lambda a: (1.0 - w) * a[i] + w * a[i + 1]
        r2 = hx * hx + hy * hy
        at_pole = r2 < 1e-300
        rr = np.where(at_pole, 1.0, np.sqrt(r2))
        c, s = hx / rr, hy / rr
        inv = self._raw_inv(c, s, lerp(self.c0), lerp(self.G), lerp(self.c90), lerp(self.H))
        # theta_h = 0 exactly: phi_h is undefined; use the psi-average of (1).
        inv_mean = 0.375 * lerp(self.c0) + 0.125 * lerp(self.G) + 0.375 * lerp(self.c90)
        inv = np.where(at_pole, inv_mean, inv)
        inv = np.maximum(inv, lerp(self.floor))                              # pole rule
        rho = 1.0 / inv
        sin4 = np.where(at_pole, 0.0, 4.0 * c * s * (c * c - s * s))         # sin 4 psi
        leaf = np.abs(sin4) ** self.c
        return rho * (1.0 + self.a * lerp(self.contrast_b) * leaf)           # eq. (3)

    def normalisation(self) -> float:
        """Z = integral over the hemisphere of rho(theta, psi) cos(theta) d omega (midpoint rule)."""
        th = (np.arange(Z_THETA_STEPS) + 0.5) * (0.5 * np.pi / Z_THETA_STEPS)
        psi = (np.arange(Z_PSI_STEPS) + 0.5) * (np.pi / Z_PSI_STEPS)  # period pi: x2 below
        T, P = np.meshgrid(th, psi, indexing="ij")
        st = np.sin(T)
        rho = self.rho_at(T, st * np.cos(P), st * np.sin(P))
        dth, dpsi = 0.5 * np.pi / Z_THETA_STEPS, np.pi / Z_PSI_STEPS
        return float(2.0 * np.sum(rho * np.cos(T) * st) * dth * dpsi)


def _distribution_key(params: dict) -> tuple:
    """What rho(theta_h, psi) depends on (not diffuse, specular or eta), hashable."""
    return tuple((n, params[n].tobytes() if isinstance(params[n], np.ndarray) else params[n])
                 for n in ("theta_h_step_deg", *CURVE_NAMES, "correction_a", "correction_b",
                           "correction_c", "pole_cap", "tail_efold_deg"))


@lru_cache(maxsize=256)
def _normalisation(key: tuple) -> float:
    # A fit changes diffuse, specular and eta far more often than the curves:
    # Z (a 65,536-point quadrature, ~13 ms) is computed once per distribution.
    params = {n: (np.frombuffer(v) if isinstance(v, bytes) else v) for n, v in key}
    return KesCurves(params).normalisation()


class _KesBase(Model):
    kernel_headers = ("kes_dist.h",)
    # Fitter capabilities (see Model): the curves come from the specular plane (seed mode).
    seed_curves = CURVE_NAMES
    curve_step_param = "theta_h_step_deg"
    seed_neutral = {"diffuse": [0.0] * 3, "specular": [1.0] * 3, "correction_a": 0.0}
    leaf_params = ("correction_a", "correction_b", "correction_c")

    def _check_joint(self, params):
        lengths = {n: len(params[n]) for n in CURVE_NAMES}
        if len(set(lengths.values())) != 1:
            raise KesclError(f"{self.source}: the four KES curves must have one value per theta_h node "
                             f"each, got lengths {lengths}.")
        if (lengths["rho_0"] - 1) * params["theta_h_step_deg"] > 90.0 + 1e-9:
            raise KesclError(f"{self.source}: the KES curves reach beyond theta_h = 90 degrees; "
                             "drop nodes or reduce theta_h_step_deg.")

    @cached_property
    def curves(self) -> KesCurves:
        return KesCurves(self.params)

    @property
    def mirror_symmetric(self) -> bool:
        # H = 0 and the leaf term is even in psi -> f(x, -y) = f(x, y).
        return bool(np.array_equal(self.params["rho_45"], self.params["rho_135"]))

    @property
    def kernel_defines(self) -> tuple[str, ...]:
        # With a = 0 the four-leaf term is 1 everywhere: a program without it
        # skips the leaf power (a log and an exp per evaluation, ~30% of the cost).
        return ("KES_NO_CORRECTION",) if self.params["correction_a"] == 0.0 else ()

    @property
    def iso_mirror_symmetric(self) -> bool:
        # rho depends on the half vector alone and the remaining factors on
        # cos(theta_i), cos(theta_o) (symmetrically) and cos(theta_d): see
        # Model.iso_mirror_symmetric. True even when rho_45 != rho_135.
        return True

    def poles(self) -> np.ndarray:
        return self.curves.poles()

    def _pack(self, z: float, eta: float) -> np.ndarray:
        cv, p = self.curves, self.params
        head = np.zeros(NODE0)
        head[:2] = [cv.n, 1.0 / cv.step]
        head[4:7] = p["diffuse"]
        head[7:10] = p["specular"]
        head[10:14] = [cv.a, cv.c, eta, COS_FLOOR]
        table = cv.node_table().copy()
        table[:5] *= z  # fold 1/Z into the reciprocal coefficients: rho / Z = 1 / (inv Z)
        return np.concatenate([head, table.ravel()])

    def _rho(self, h: np.ndarray) -> np.ndarray:
        theta_h = np.arctan2(np.hypot(h[:, 0], h[:, 1]), h[:, 2])  # arccos loses digits near 0
        return self.curves.rho_at(theta_h, h[:, 0], h[:, 1])


class KesModel(_KesBase):
    name = "kes"
    kernel_file = "kes.cl"
    summary = "the seed's extended-KES model, BRDF form of eq. (6)"
    schema = _kes_schema()

    def pack(self) -> np.ndarray:
        return self._pack(1.0, 0.0)

    def reference(self, wi, wo):
        p = self.params
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        h = half_vector(wi, wo)
        cos2h = np.maximum(2.0 * h[:, 2] ** 2 - 1.0, 0.0)            # cos 2 theta_h
        rho_kes = self._rho(h) * 0.5 * cos2h
        cc = np.maximum(wi[:, 2] * wo[:, 2], COS_FLOOR)
        spec = np.where(up, rho_kes / cc, 0.0)                        # eq. (6)
        diff = np.where(up, INV_PI, 0.0)
        return diff[:, None] * p["diffuse"] + spec[:, None] * p["specular"]


class KesMicrofacet(_KesBase):
    name = "kes-microfacet"
    kernel_file = "kes_microfacet.cl"
    summary = "the KES distribution as a normalised microfacet NDF (V-cavity masking, Fresnel)"
    schema = _kes_schema((Param("eta", 1, 1.01, 3.0, 1.57, "relative refractive index (Fresnel)"),))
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
        return _normalisation(_distribution_key(self.params))

    def pack(self) -> np.ndarray:
        return self._pack(self.z, self.params["eta"])

    def reference(self, wi, wo):
        p = self.params
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        ci = np.maximum(wi[:, 2], 0.0)
        co = np.maximum(wo[:, 2], 0.0)
        h = half_vector(wi, wo)
        D = self._rho(h) / self.z
        cd = np.clip(np.sum(wi * h, axis=1), 1e-300, 1.0)            # wi.h = wo.h
        # G / (4 ci co) with G = min(1, 2 h_z min(ci, co) / cd), written without
        # dividing by a cosine: 1 / max(4 ci co, 2 cd max(ci, co) / h_z).
        den = np.maximum(4.0 * ci * co, 2.0 * cd * np.maximum(ci, co) / np.maximum(h[:, 2], 1e-300))
        F = fresnel_dielectric(cd, p["eta"])
        spec = np.where(up, F * D / np.maximum(den, 1e-300), 0.0)
        diff = np.where(up, INV_PI, 0.0)
        return diff[:, None] * p["diffuse"] + spec[:, None] * p["specular"]
