"""Float64 references of the MaterialX closures kescl's stand-in uses, and the
``standard_surface`` and ``open_pbr_surface`` networks built from them, as
MaterialX 1.39 defines them.

Each function transcribes one function of MaterialX's GLSL library
(``libraries/pbrlib/genglsl``, named in its docstring) with the same clamps and
the same analytic fits (``DIRECTIONAL_ALBEDO_METHOD`` 0, the generators'
default). :func:`standard_surface_response` follows the node graph
``NG_standard_surface_surfaceshader_100`` (``libraries/bxdf/standard_surface.mtlx``)
for the lobes kescl sets: Oren-Nayar diffuse under sheen, under the dielectric
specular lobe, under the coat (metalness, transmission, subsurface, thin film and
emission left at zero, coat_affect_* at zero). :func:`open_pbr_surface_response`
follows ``NG_open_pbr_surface_surfaceshader`` (``libraries/bxdf/open_pbr_surface.mtlx``)
for the lobes kescl sets: energy-compensated Oren-Nayar diffuse under the
dielectric specular lobe (its IOR taken relative to the coat's and scaled by
specular_weight, its roughness raised by the coat), the coat's darkening of
the base, the coat lobe and Zeltner's fuzz on top (metalness, transmission,
subsurface, thin film and emission at zero). The stand-in's fit error is
computed with these, so it is the error of the network a MaterialX renderer
draws, not of kescl's own GGX.

Directions are in the fabric frame (x = weft = the mesh tangent, y = warp,
z = normal); ``wi`` is the light direction L and ``wo`` the view direction V.
"""

from __future__ import annotations

import math

import numpy as np

M_FLOAT_EPS = 1e-8   # stdlib/genglsl/lib/mx_math.glsl
FUJII_CONSTANT_1 = 0.5 - 2.0 / (3.0 * math.pi)          # lib/mx_microfacet_diffuse.glsl
FUJII_CONSTANT_2 = 2.0 / 3.0 - 28.0 / (15.0 * math.pi)
MAX_ANISOTROPY = 0.98  # mx_roughness_anisotropy clamps anisotropy here

# mx_ggx_dir_albedo_analytic: rows are the vec4 coefficients of 1, x, y, xy, x2, y2, x2y, xy2, x2y2
GGX_DIR_ALBEDO_COEFFS = np.array([
    (0.1003, 0.9345, 1.0, 1.0),
    (-0.6303, -2.323, -1.765, 0.2281),
    (9.748, 2.229, 8.263, 15.94),
    (-2.038, -3.748, 11.53, -55.83),
    (29.34, 1.424, 28.96, 13.08),
    (-8.245, -0.7684, -7.507, 41.26),
    (-26.44, 1.436, -36.11, 54.9),
    (19.99, 0.2913, 15.86, 300.2),
    (-5.448, 0.6286, 33.37, -285.1),
])
# mx_imageworks_sheen_dir_albedo_analytic: vec2 coefficients of 1, x, r, xr, x2, r2
SHEEN_DIR_ALBEDO_COEFFS = np.array([
    (13.67300, 1.0),
    (-68.78018, 61.57746),
    (799.08825, 442.78211),
    (-905.00061, 2597.49308),
    (60.28956, 121.81241),
    (1086.96473, 3045.55075),
])


def _clamp(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


def roughness_anisotropy(roughness: float, anisotropy: float) -> tuple[float, float]:
    """mx_roughness_anisotropy.glsl: (alpha along the tangent, alpha along the bitangent)."""
    r2 = min(max(roughness * roughness, M_FLOAT_EPS), 1.0)
    if anisotropy > 0.0:
        aspect = math.sqrt(1.0 - min(max(anisotropy, 0.0), MAX_ANISOTROPY))
        return min(r2 / aspect, 1.0), r2 * aspect
    return r2, r2


def ggx_ndf(h_t: np.ndarray, alpha: tuple[float, float]) -> np.ndarray:
    """mx_ggx_NDF (mx_microfacet_specular.glsl), h_t in the lobe's tangent frame."""
    ax, ay = alpha
    denom = (h_t[:, 0] / ax) ** 2 + (h_t[:, 1] / ay) ** 2 + h_t[:, 2] ** 2
    return 1.0 / (math.pi * ax * ay * denom * denom)


def ggx_smith_g2(n_l, n_v, alpha: float):
    """mx_ggx_smith_G2: height-correlated Smith, isotropic in the average alpha."""
    a2 = alpha * alpha
    lam_l = np.sqrt(a2 + (1.0 - a2) * n_l * n_l)
    lam_v = np.sqrt(a2 + (1.0 - a2) * n_v * n_v)
    return 2.0 * n_l * n_v / (lam_l * n_v + lam_v * n_l)


def ggx_dir_albedo(n_v, alpha: float, f0, f90):
    """mx_ggx_dir_albedo_analytic: rational fit of GGX directional albedo, F0 * A + F90 * B."""
    x, y = np.asarray(n_v, dtype=np.float64), float(alpha)
    terms = np.stack([np.ones_like(x), x, np.full_like(x, y), x * y, x * x, np.full_like(x, y * y),
                      x * x * y, x * y * y, x * x * y * y], axis=-1)
    r = terms @ GGX_DIR_ALBEDO_COEFFS
    a = _clamp(r[..., 0] / r[..., 2], 0.0, 1.0)
    b = _clamp(r[..., 1] / r[..., 3], 0.0, 1.0)
    return f0 * a + f90 * b


def fresnel_dielectric(cos_theta, ior: float):
    """mx_fresnel_dielectric (unpolarised, total internal reflection gives 1)."""
    c = np.asarray(cos_theta, dtype=np.float64)
    g2 = ior * ior + c * c - 1.0
    g = np.sqrt(np.maximum(g2, 0.0))
    f = 0.5 * ((g - c) / (g + c)) ** 2 * (1.0 + (((g + c) * c - 1.0) / ((g - c) * c + 1.0)) ** 2)
    return np.where(g2 < 0.0, 1.0, f)


def ior_to_f0(ior: float) -> float:
    return ((ior - 1.0) / (ior + 1.0)) ** 2


def _tangent_frame(rotation: float, anisotropy: float):
    """X, Y of a lobe: the tangent (weft) rotated by rotation x 360 deg about N when anisotropic
    (standard_surface's tangent_rotate / main_tangent), Y = N x X."""
    t = math.radians(360.0 * rotation) if anisotropy > 0.0 else 0.0
    x = np.array([math.cos(t), math.sin(t), 0.0])
    return x, np.cross([0.0, 0.0, 1.0], x)


def dielectric_reflection(wi, wo, weight: float, tint, ior: float, roughness: tuple[float, float],
                          rotation: float = 0.0, anisotropy: float = 0.0):
    """mx_dielectric_bsdf, reflection closure: (response, throughput), each (N, 3).

    response = D F G comp tint weight / (4 NdotV) (the BRDF times NdotL);
    throughput = 1 - dirAlbedo weight, what the layers below receive.
    """
    n_v = _clamp(wo[:, 2], M_FLOAT_EPS, 1.0)
    n_l = _clamp(wi[:, 2], M_FLOAT_EPS, 1.0)
    safe = (min(max(roughness[0], M_FLOAT_EPS), 1.0), min(max(roughness[1], M_FLOAT_EPS), 1.0))
    avg = math.sqrt(safe[0] * safe[1])
    h = wi + wo
    h = h / np.linalg.norm(h, axis=1, keepdims=True)
    v_h = _clamp(np.sum(wo * h, axis=1), M_FLOAT_EPS, 1.0)
    x, y = _tangent_frame(rotation, anisotropy)
    h_t = np.stack([h @ x, h @ y, h[:, 2]], axis=1)
    f = fresnel_dielectric(v_h, ior)
    d = ggx_ndf(h_t, safe)
    g = ggx_smith_g2(n_l, n_v, avg)
    ess = ggx_dir_albedo(n_v, avg, 1.0, 1.0)
    comp = 1.0 + f * (1.0 - ess) / ess
    dir_albedo = ggx_dir_albedo(n_v, avg, ior_to_f0(ior), 1.0) * comp
    tint = np.maximum(np.asarray(tint, dtype=np.float64), 0.0)
    response = (d * f * g * comp * weight / (4.0 * n_v))[:, None] * tint[None, :]
    throughput = np.repeat((1.0 - dir_albedo * weight)[:, None], 3, axis=1)
    return response, throughput


def imageworks_sheen_dir_albedo(n_v, roughness: float):
    """mx_imageworks_sheen_dir_albedo_analytic, clamped to [0, 1]."""
    x, r = np.asarray(n_v, dtype=np.float64), float(roughness)
    terms = np.stack([np.ones_like(x), x, np.full_like(x, r), x * r, x * x, np.full_like(x, r * r)], axis=-1)
    v = terms @ SHEEN_DIR_ALBEDO_COEFFS
    return _clamp(v[..., 0] / v[..., 1], 0.0, 1.0)


def sheen_reflection(wi, wo, weight: float, color, roughness: float):
    """mx_sheen_bsdf in mode 0 (conty_kulla, the default standard_surface uses): (response, throughput).

    D = (2 + 1/r) sin^(1/r) theta_h / (2 pi) (mx_imageworks_sheen_NDF), with the smoother
    denominator 4 (NdotL + NdotV - NdotL NdotV); response = color D / denom NdotL weight.
    """
    n_v = _clamp(wo[:, 2], M_FLOAT_EPS, 1.0)
    n_l = _clamp(wi[:, 2], M_FLOAT_EPS, 1.0)
    h = wi + wo
    h = h / np.linalg.norm(h, axis=1, keepdims=True)
    n_h = _clamp(h[:, 2], M_FLOAT_EPS, 1.0)
    inv_r = 1.0 / max(roughness, 0.005)
    sin2 = 1.0 - n_h * n_h
    d = (2.0 + inv_r) * np.power(np.maximum(sin2, 0.0), inv_r * 0.5) / (2.0 * math.pi)
    fr = d / (4.0 * (n_l + n_v - n_l * n_v))
    color = np.asarray(color, dtype=np.float64)
    response = (fr * n_l * weight)[:, None] * color[None, :]
    throughput = np.repeat((1.0 - imageworks_sheen_dir_albedo(n_v, roughness) * weight)[:, None], 3, axis=1)
    return response, throughput


def oren_nayar_reflection(wi, wo, weight: float, color, roughness: float = 0.0):
    """mx_oren_nayar_diffuse_bsdf without energy compensation (standard_surface's default)."""
    n_v = _clamp(wo[:, 2], M_FLOAT_EPS, 1.0)
    n_l = _clamp(wi[:, 2], M_FLOAT_EPS, 1.0)
    l_v = _clamp(np.sum(wi * wo, axis=1), M_FLOAT_EPS, 1.0)
    s = l_v - n_l * n_v
    stinv = np.where(s > 0.0, s / np.maximum(n_l, n_v), 0.0)
    sigma2 = roughness * roughness
    a = 1.0 - 0.5 * (sigma2 / (sigma2 + 0.33))
    b = 0.45 * sigma2 / (sigma2 + 0.09)
    color = np.asarray(color, dtype=np.float64)
    return ((a + b * stinv) * weight * n_l / math.pi)[:, None] * color[None, :]


def layer(top, base_response):
    """mx_layer_bsdf: top.response + base.response * top.throughput."""
    response, throughput = top
    return response + base_response * throughput


STANDARD_SURFACE_DEFAULTS = {
    "base": 1.0, "base_color": (0.8, 0.8, 0.8), "diffuse_roughness": 0.0,
    "specular": 1.0, "specular_color": (1.0, 1.0, 1.0), "specular_roughness": 0.2,
    "specular_IOR": 1.5, "specular_anisotropy": 0.0, "specular_rotation": 0.0,
    "sheen": 0.0, "sheen_color": (1.0, 1.0, 1.0), "sheen_roughness": 0.3,
    "coat": 0.0, "coat_color": (1.0, 1.0, 1.0), "coat_roughness": 0.1, "coat_anisotropy": 0.0,
    "coat_rotation": 0.0, "coat_IOR": 1.5,
}


def standard_surface_response(inputs: dict, wi, wo) -> np.ndarray:
    """The standard_surface network's reflected response (BRDF x NdotL), (N, 3).

    ``inputs`` holds standard_surface input values by their MaterialX names; the
    rest take STANDARD_SURFACE_DEFAULTS (ND_standard_surface_surfaceshader's).
    """
    p = {**STANDARD_SURFACE_DEFAULTS, **inputs}
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    diffuse = oren_nayar_reflection(wi, wo, p["base"], np.maximum(p["base_color"], 0.0), p["diffuse_roughness"])
    sheen = sheen_reflection(wi, wo, p["sheen"], p["sheen_color"], p["sheen_roughness"])
    below = layer(sheen, diffuse) if p["sheen"] >= M_FLOAT_EPS else diffuse
    spec_alpha = roughness_anisotropy(p["specular_roughness"], p["specular_anisotropy"])
    if p["specular"] >= M_FLOAT_EPS:
        below = layer(dielectric_reflection(wi, wo, p["specular"], p["specular_color"], p["specular_IOR"],
                                            spec_alpha, p["specular_rotation"], p["specular_anisotropy"]), below)
    attenuation = (1.0 - p["coat"]) * np.ones(3) + p["coat"] * np.asarray(p["coat_color"], dtype=np.float64)
    below = below * attenuation[None, :]
    if p["coat"] >= M_FLOAT_EPS:
        coat_alpha = roughness_anisotropy(p["coat_roughness"], p["coat_anisotropy"])
        below = layer(dielectric_reflection(wi, wo, p["coat"], (1.0, 1.0, 1.0), p["coat_IOR"], coat_alpha,
                                            p["coat_rotation"], p["coat_anisotropy"]), below)
    return np.where(up[:, None], below, 0.0)


def standard_surface_brdf(inputs: dict, wi, wo) -> np.ndarray:
    """The network's BRDF (1/sr): its response divided by the clamped NdotL it carries."""
    return standard_surface_response(inputs, wi, wo) / _clamp(wi[:, 2], M_FLOAT_EPS, 1.0)[:, None]


# --- OpenPBR Surface ------------------------------------------------------------------

OPEN_PBR_DEFAULTS = {   # ND_open_pbr_surface_surfaceshader's values of the inputs used here
    "base_weight": 1.0, "base_color": (0.8, 0.8, 0.8), "base_diffuse_roughness": 0.0,
    "specular_weight": 1.0, "specular_color": (1.0, 1.0, 1.0), "specular_roughness": 0.3,
    "specular_ior": 1.5, "specular_roughness_anisotropy": 0.0,
    "coat_weight": 0.0, "coat_color": (1.0, 1.0, 1.0), "coat_roughness": 0.0,
    "coat_roughness_anisotropy": 0.0, "coat_ior": 1.6, "coat_darkening": 1.0,
    "fuzz_weight": 0.0, "fuzz_color": (1.0, 1.0, 1.0), "fuzz_roughness": 0.5,
}


def open_pbr_anisotropy(roughness: float, anisotropy: float) -> tuple[float, float]:
    """NG_open_pbr_anisotropy: (alpha along the tangent, alpha along the bitangent)."""
    inv = 1.0 - anisotropy
    a_x = roughness * roughness * math.sqrt(2.0 / (1.0 + inv * inv))
    return a_x, inv * a_x


def _fujii_dir_albedo(cos_theta, roughness: float):
    """mx_oren_nayar_fujii_diffuse_dir_albedo."""
    a = 1.0 / (1.0 + FUJII_CONSTANT_1 * roughness)
    si = np.sqrt(np.maximum(0.0, 1.0 - cos_theta * cos_theta))
    g = si * (np.arccos(_clamp(cos_theta, -1.0, 1.0)) - si * cos_theta) \
        + 2.0 * ((si / cos_theta) * (1.0 - si ** 3) - si) / 3.0
    return a + roughness * a * g / math.pi


def oren_nayar_compensated_reflection(wi, wo, weight: float, color, roughness: float = 0.0):
    """mx_oren_nayar_diffuse_bsdf with energy_compensation (mx_oren_nayar_compensated_diffuse)."""
    n_v = _clamp(wo[:, 2], M_FLOAT_EPS, 1.0)
    n_l = _clamp(wi[:, 2], M_FLOAT_EPS, 1.0)
    l_v = _clamp(np.sum(wi * wo, axis=1), M_FLOAT_EPS, 1.0)
    s = l_v - n_l * n_v
    stinv = np.where(s > 0.0, s / np.maximum(n_l, n_v), s)
    color = np.asarray(color, dtype=np.float64)
    a = 1.0 / (1.0 + FUJII_CONSTANT_1 * roughness)
    single = color[None, :] * (a * (1.0 + roughness * stinv))[:, None]
    avg = a * (1.0 + FUJII_CONSTANT_2 * roughness)
    color_ms = color * color * avg / (1.0 - color * max(0.0, 1.0 - avg))
    ms = (np.maximum(M_FLOAT_EPS, 1.0 - _fujii_dir_albedo(n_v, roughness))
          * np.maximum(M_FLOAT_EPS, 1.0 - _fujii_dir_albedo(n_l, roughness)) / max(M_FLOAT_EPS, 1.0 - avg))
    return (single + color_ms[None, :] * ms[:, None]) * (weight * n_l / math.pi)[:, None]


def zeltner_sheen_dir_albedo(x, y: float):
    """mx_zeltner_sheen_dir_albedo: Gaussian-plus-offset fit in (NdotV, roughness)."""
    s = y * (0.0206607 + 1.58491 * y) / (0.0379424 + y * (1.32227 + y))
    m = y * (-0.193854 + y * (-1.14885 + y * (1.7932 - 0.95943 * y * y))) / (0.046391 + y)
    o = y * (0.000654023 + (-0.0207818 + 0.119681 * y) * y) / (1.26264 + y * (-1.92021 + y))
    return np.exp(-0.5 * ((x - m) / s) ** 2) / (s * math.sqrt(2.0 * math.pi)) + o


def zeltner_sheen_reflection(wi, wo, weight: float, color, roughness: float):
    """mx_sheen_bsdf in mode 1 (zeltner, OpenPBR's fuzz): (response, throughput).

    The LTC of mx_zeltner_sheen_brdf in the frame whose X is V projected on the
    surface; response = dirAlbedo color D_ltc weight (the LTC carries NdotL).
    """
    n_v = _clamp(wo[:, 2], M_FLOAT_EPS, 1.0)
    r = min(max(roughness, 0.01), 1.0)
    x = np.stack([wo[:, 0], wo[:, 1], np.zeros(len(wo))], axis=1)
    length = np.linalg.norm(x, axis=1, keepdims=True)
    x = np.where(length > 0.0, x / np.where(length > 0.0, length, 1.0), [1.0, 0.0, 0.0])
    y = np.stack([-x[:, 1], x[:, 0], np.zeros(len(wo))], axis=1)            # N x X, N = z
    w = np.stack([np.sum(wi * x, axis=1), np.sum(wi * y, axis=1), wi[:, 2]], axis=1)
    a_inv = (2.58126 * n_v + 0.813703 * r) * r / (1.0 + 0.310327 * n_v * n_v + 2.60994 * n_v * r)
    b_inv = np.sqrt(1.0 - n_v) * (r - 1.0) * r ** 3 / (0.0000254053 + 1.71228 * n_v - 1.71506 * n_v * r
                                                       + 1.34174 * r * r)
    w0 = np.stack([a_inv * w[:, 0] + b_inv * w[:, 2], a_inv * w[:, 1], w[:, 2]], axis=1)
    len_sqr = np.sum(w0 * w0, axis=1)
    brdf = np.maximum(w0[:, 2], 0.0) / math.pi * (a_inv / len_sqr) ** 2
    albedo = zeltner_sheen_dir_albedo(n_v, r)
    color = np.asarray(color, dtype=np.float64)
    response = (albedo * brdf * weight)[:, None] * color[None, :]
    throughput = np.repeat((1.0 - albedo * weight)[:, None], 3, axis=1)
    return response, throughput


def open_pbr_surface_response(inputs: dict, wi, wo, tangent: str = "weft", coat_tangent: str = "weft"):
    """The open_pbr_surface network's reflected response (BRDF x NdotL), (N, 3).

    ``inputs`` by their MaterialX names (the rest OPEN_PBR_DEFAULTS);
    ``tangent`` / ``coat_tangent``: the fabric direction ('weft' = x or 'warp' =
    y) that geometry_tangent / geometry_coat_tangent follow.
    """
    p = {**OPEN_PBR_DEFAULTS, **inputs}
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    cw, s_ior, c_ior = p["coat_weight"], p["specular_ior"], p["coat_ior"]
    mix = lambda fg, bg, t: bg + (np.asarray(fg, dtype=np.float64) - bg) * t    # MaterialX mix
    # the coat roughens the specular lobe below it
    coat_rough = min(1.0, 2.0 * p["coat_roughness"] ** 4 + p["specular_roughness"] ** 4) ** 0.25
    spec_alpha = open_pbr_anisotropy(float(mix(coat_rough, p["specular_roughness"], cw)),
                                     p["specular_roughness_anisotropy"])
    # the specular IOR relative to the coat's (inverted above 1: no TIR), scaled by specular_weight
    ratio = s_ior / c_ior if s_ior / c_ior > 1.0 else c_ior / s_ior
    eta_s = float(mix(ratio, s_ior, cw))
    f0 = min(max(p["specular_weight"] * ior_to_f0(eta_s), 0.0), 0.99999)
    eps = math.copysign(math.sqrt(f0), eta_s - 1.0) if eta_s != 1.0 else 0.0
    eta_mod = (1.0 + eps) / (1.0 - eps)
    base_color = np.asarray(p["base_color"], dtype=np.float64)
    diffuse = oren_nayar_compensated_reflection(wi, wo, p["base_weight"], np.maximum(base_color, 0.0),
                                                p["base_diffuse_roughness"])
    rotation = lambda axis: 0.0 if axis == "weft" else 0.25
    spec = dielectric_reflection(wi, wo, 1.0, p["specular_color"], eta_mod, spec_alpha, rotation(tangent),
                                 p["specular_roughness_anisotropy"])
    below = layer(spec, diffuse)
    # the coat darkens the base (internal reflection) and tints it
    k_coat = 1.0 - (1.0 - ior_to_f0(c_ior)) / (c_ior * c_ior)
    darkening = mix((1.0 - k_coat) / (1.0 - base_color * k_coat), np.ones(3), cw * p["coat_darkening"])
    below = below * (darkening * mix(p["coat_color"], np.ones(3), cw))[None, :]
    if cw >= M_FLOAT_EPS:
        coat_alpha = open_pbr_anisotropy(p["coat_roughness"], p["coat_roughness_anisotropy"])
        below = layer(dielectric_reflection(wi, wo, cw, (1.0, 1.0, 1.0), c_ior, coat_alpha,
                                            rotation(coat_tangent), p["coat_roughness_anisotropy"]), below)
    if p["fuzz_weight"] >= M_FLOAT_EPS:
        below = layer(zeltner_sheen_reflection(wi, wo, p["fuzz_weight"], p["fuzz_color"], p["fuzz_roughness"]),
                      below)
    return np.where(up[:, None], below, 0.0)


def open_pbr_surface_brdf(inputs: dict, wi, wo, tangent: str = "weft", coat_tangent: str = "weft") -> np.ndarray:
    """The OpenPBR network's BRDF (1/sr)."""
    return (open_pbr_surface_response(inputs, wi, wo, tangent, coat_tangent)
            / _clamp(wi[:, 2], M_FLOAT_EPS, 1.0)[:, None])
