"""Ashikhmin & Shirley (2000), "An Anisotropic Phong BRDF Model", JGT 5(2): the
anisotropic Phong peer, reciprocal and energy conserving by construction.

f = f_s + f_d, with h the unit half vector, k = h.wi = h.wo = cos(theta_d) and
  f_s = sqrt((nu+1)(nv+1)) / (8 pi) * h_z^e / (k max(cos i, cos o)) * F(k),
        e = (nu h_x^2 + nv h_y^2) / (1 - h_z^2)                  (specular term)
  F(k) = Rs + (1 - Rs)(1 - k)^5                                  (Schlick Fresnel)
  f_d = 28 Rd / (23 pi) (1 - Rs) (1 - (1 - cos i / 2)^5) (1 - (1 - cos o / 2)^5)
                                                                 (diffuse term)
Rs and Rd are RGB, so F and both terms are per channel. nu sharpens the lobe
along the weft (x), nv along the warp (y). The specular albedo is at most 1 for
Rs = 1: sqrt((nu+1)(nv+1)) h_z^e / (2 pi) is a normalised density of h, and
the max() keeps cos o / max(cos i, cos o) <= 1. Kernel: kernels/ashikhmin_shirley.cl.
"""

from __future__ import annotations

import numpy as np

from kescl.models.base import Model, Param


class AshikhminShirley(Model):
    name = "ashikhmin-shirley"
    kernel_file = "ashikhmin_shirley.cl"
    example_file = "ashikhmin-shirley.json"
    summary = "Ashikhmin-Shirley anisotropic Phong BRDF (Schlick Fresnel, coupled diffuse)"
    schema = (
        Param("nu", 1, 1.0, 1e5, 20.0, "Phong exponent along the weft (x)"),
        Param("nv", 1, 1.0, 1e5, 200.0, "Phong exponent along the warp (y)"),
        Param("specular", 3, 0.0, 1.0, [0.05, 0.05, 0.05], "normal-incidence specular reflectance Rs, RGB"),
        Param("diffuse", 3, 0.0, 1.0, [0.3, 0.3, 0.3], "diffuse reflectance Rd of the substrate, RGB"),
    )

    def pack(self) -> np.ndarray:
        p = self.params
        return np.concatenate([[p["nu"], p["nv"]], p["specular"], p["diffuse"]])

    def reference(self, wi, wo):
        p = self.params
        nu, nv, rs, rd = p["nu"], p["nv"], p["specular"], p["diffuse"]
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        ci = np.where(up, wi[:, 2], 1.0)
        co = np.where(up, wo[:, 2], 1.0)
        s = np.where(up[:, None], wi + wo, [0.0, 0.0, 1.0])
        s_len = np.linalg.norm(s, axis=1)
        h = s / s_len[:, None]
        # k = |wi + wo| / 2 for unit wi, wo: exact to rounding where the dot
        # product h.wi loses digits (theta_d -> 90 degrees).
        k = 0.5 * s_len
        # 1 - k = sin^2(theta_d) / (1 + k), sin^2(theta_d) = |wi - wo|^2 / 4: no cancellation as k -> 1.
        one_minus_k = 0.25 * np.sum((wi - wo) ** 2, axis=1) / (1.0 + k)
        # The exponent's 1 - h_z^2 is sin^2(theta_h) = h_x^2 + h_y^2; at h = n it is 0/0
        # and h_z^e = 1 for any e, so the mean exponent stands in.
        sin2_h = h[:, 0] ** 2 + h[:, 1] ** 2
        tiny = sin2_h < 1e-300
        e = np.where(tiny, 0.5 * (nu + nv),
                     (nu * h[:, 0] ** 2 + nv * h[:, 1] ** 2) / np.where(tiny, 1.0, sin2_h))
        # h_z^e = exp(e log(h_z^2) / 2), log(h_z^2) from whichever of h_z, sin^2 theta_h is
        # not a cancellation: near h = n a rounded h_z would cost e * 1e-16 of relative
        # accuracy (1e-11 at e = 1e5), near grazing h so would 1 - sin^2 theta_h.
        with np.errstate(divide="ignore"):
            log_hz2 = np.where(sin2_h < 0.5, np.log1p(-sin2_h), 2.0 * np.log(h[:, 2]))
        hz_pow_e = np.exp(0.5 * e * log_hz2)
        lobe = np.sqrt((nu + 1.0) * (nv + 1.0)) / (8.0 * np.pi) * hz_pow_e / (k * np.maximum(ci, co))
        fresnel = rs + (1.0 - rs) * one_minus_k[:, None] ** 5
        spec = lobe[:, None] * fresnel

        def one_minus_pow5(x):  # 1 - (1 - x)^5 without cancellation at grazing (x -> 0)
            return -np.expm1(5.0 * np.log1p(-x))

        diff_dirs = one_minus_pow5(0.5 * ci) * one_minus_pow5(0.5 * co)
        diff = 28.0 / (23.0 * np.pi) * rd * (1.0 - rs) * diff_dirs[:, None]
        return np.where(up[:, None], spec + diff, 0.0)

    @property
    def mirror_symmetric(self) -> bool:
        return True  # f depends on h_y only through h_y^2

    half_vector_anisotropy = True  # the exponent's azimuth is phi_h's; the rest is rotation-invariant

    def lobe_azimuth_width(self) -> float:
        """h_z^(nu cos^2 + nv sin^2) is Ward's lobe with alpha^2 ~ 2 / (n + 1): the same rule."""
        nu, nv = self.params["nu"], self.params["nv"]
        return float(0.5 * np.sqrt((min(nu, nv) + 1.0) / (max(nu, nv) + 1.0)))
