"""Anisotropic GGX: the analytic microfacet peer every renderer accepts.

f = rho_d / pi + rho_s F(wi.h) D(h) G2(wi, wo) / (4 cos theta_i cos theta_o), with
D(h) = 1 / (pi ax ay (hx^2/ax^2 + hy^2/ay^2 + hz^2)^2)            (Trowbridge-Reitz)
G2 = 1 / (1 + Lambda(wi) + Lambda(wo)),
Lambda(w) = (sqrt(1 + (ax^2 wx^2 + ay^2 wy^2) / wz^2) - 1) / 2   (height-correlated Smith)
and F the unpolarised dielectric Fresnel term for index eta. alpha_x acts along
the weft (x), alpha_y along the warp (y). Kernel: kernels/ggx_aniso.cl.

Both implementations use the identity G2 / (4 cos i cos o) = 1 / (2 (cos o S_i +
cos i S_o)), S = sqrt(cos^2 + ax^2 wx^2 + ay^2 wy^2), which never divides by a
cosine and so stays finite at grazing.
"""

from __future__ import annotations

import numpy as np

from kescl.models.base import INV_PI, Model, Param, fresnel_dielectric, half_vector, roughness_pair


class GGXAniso(Model):
    name = "ggx-aniso"
    kernel_file = "ggx_aniso.cl"
    example_file = "ggx-aniso.json"
    summary = "anisotropic GGX microfacet BRDF (Smith masking, dielectric Fresnel)"
    schema = (
        *roughness_pair("GGX roughness"),
        Param("eta", 1, 1.01, 3.0, 1.57, "relative refractive index of the fibre (Fresnel)"),
        Param("diffuse", 3, 0.0, 1.0, [0.05, 0.05, 0.05], "Lambertian albedo rho_d, RGB"),
        Param("specular", 3, 0.0, 10.0, [1.0, 1.0, 1.0], "specular scale rho_s, RGB"),
    )
    fresnel_params = ("eta",)

    def pack(self) -> np.ndarray:
        p = self.params
        return np.concatenate([[p["alpha_x"], p["alpha_y"], p["eta"]], p["diffuse"], p["specular"]])

    def reference(self, wi, wo):
        p = self.params
        ax, ay = p["alpha_x"], p["alpha_y"]
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        ci = np.maximum(wi[:, 2], 0.0)
        co = np.maximum(wo[:, 2], 0.0)
        h = half_vector(wi, wo)
        q = h[:, 0] ** 2 / ax**2 + h[:, 1] ** 2 / ay**2 + h[:, 2] ** 2
        D = INV_PI / (ax * ay * q * q)
        s_i = np.sqrt(ci**2 + ax**2 * wi[:, 0] ** 2 + ay**2 * wi[:, 1] ** 2)
        s_o = np.sqrt(co**2 + ax**2 * wo[:, 0] ** 2 + ay**2 * wo[:, 1] ** 2)
        g2_over_4cc = 1.0 / np.maximum(2.0 * (co * s_i + ci * s_o), 1e-300)
        F = fresnel_dielectric(np.clip(np.sum(wi * h, axis=1), 0.0, 1.0), p["eta"])
        spec = np.where(up, F * D * g2_over_4cc, 0.0)
        diff = np.where(up, INV_PI, 0.0)
        return diff[:, None] * p["diffuse"] + spec[:, None] * p["specular"]

    @property
    def mirror_symmetric(self) -> bool:
        return True

    def lobe_azimuth_width(self) -> float:
        """D's lobe in phi_h at grazing h is alpha_lo / alpha_hi wide."""
        ax, ay = self.params["alpha_x"], self.params["alpha_y"]
        return min(ax, ay) / max(ax, ay)
