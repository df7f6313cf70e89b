"""The virtual fabric the virtual OGM measures: a microfacet satin built from fibre geometry.

Its reflectance deliberately does NOT come from kescl's KES model, so fitting a
capture of it is a real test. It is a single-scattering microfacet BRDF

    f(wi, wo) = rho_d / pi  +  F(wi.h) D(h) G2(wi, wo) / (4 cos(theta_i) cos(theta_o))

with dielectric Fresnel (polyester, eta ~ 1.57), Smith height-correlated
masking G2 = 1 / (1 + Lambda(wi) + Lambda(wo)) and a normal distribution D
derived from the seed's fibre cross-section (section 2.4, Fig. 7):

* A filament fibre's cross-section is a rounded triangle, apex up, squashed
  flat by the weave ("上下につぶされた扁平な丸味をもつ三角柱"). Its upper
  surface is two straight flanks plus a rounded crest. Seen along the fibre,
  most facets face the left/right flanks, fewer lie between flank and top, and
  the flattened crest adds many near-horizontal facets again.
* Along the fibre the surface is nearly straight: a narrow Gaussian spread.
* A satin's top layer is mostly warp floats (fibres along y); a smaller weight
  of weft fibres (along x) makes the two side bumps the seed saw in the warp
  direction. ``bias_deg`` leans the warp floats off the y axis (twill-like),
  which breaks the 45/135 degree symmetry.

Everything is built in slope space (Heitz 2014, "Understanding the
masking-shadowing function"): the slope distribution P22(p, q) is a mixture of
2D Gaussians, one per cross-section facet sample, so

* D(m) = P22(-mx/mz, -my/mz) / mz^4 integrates to exactly 1 against cos(theta_m)
  (each Gaussian integrates to 1 over the slope plane, the weights sum to 1);
* Lambda has a closed form: a mixture's projected slope distribution along any
  azimuth is a 1D Gaussian mixture, and for a Gaussian N(mu, s)
  int_a^inf (x - a) N(x) dx = s * (pdf(z) - z * Q(z)), z = (a - mu) / s.

Every factor is symmetric in wi and wo, so the BRDF is reciprocal.

Fabrics whose physics kescl's models do not share (beyond the Smith masking
from the fibre NDF that every preset has, where kes-microfacet assumes
V-cavity masking):

* ``acetate``: a lower index (eta = 1.48) and a heavy-tailed dispersion of
  fibre slopes: each facet's Gaussian becomes a scale mixture
  (``slope_scales`` x the spreads, weights ``slope_scale_weights``), so the
  lobe has a sharp core and long skirts that no single Gaussian, Beckmann or
  GGX width follows. Lambda stays exact (still a Gaussian mixture).
* ``dyed``: light that enters the fibres and leaves tinted by the dye, on the
  fibres' specular cone (Kajiya-Kay / Marschner's TT-TRT cone, without its
  azimuthal structure): for a fibre along unit t,

      f_fibre = fibre_albedo / pi * exp(-(t.(wi + wo))^2 / (2 fibre_spread^2))

  summed over warp and weft with their weights. It is coloured where the
  surface reflection is white, and lies off the specular plane's half-vector
  structure, so only the diffuse colour and off-plane samples can follow it.
  Each term is at most a Lambertian of albedo ``fibre_albedo``, so energy stays
  bounded, and it is symmetric in wi and wo.
* ``retro_albedo`` (any preset; ``dyed`` uses a little): a retro-reflective
  lobe, retro_albedo / pi * exp(-(1 - wi.wo) / retro_width), light sent back
  toward the source by fibre loops; bounded and reciprocal the same way.
"""

from __future__ import annotations

import math

import numpy as np

from kescl.errors import KesclError

# Presets: parameter overrides on top of _DEFAULTS. "satin" is the seed's black
# polyester satin; "twill" leans its floats; "plain" is a balanced weave.
_DEFAULTS = dict(
    eta=1.57,                          # polyester refractive index
    diffuse=(0.020, 0.017, 0.015),     # Lambertian albedo per RGB channel (a black fabric)
    warp_weight=0.80,                  # share of the top layer that is warp floats
    flatten=0.30,                      # vertical squash of the triangular cross-section
    corner_radius=1.0,                 # crest rounding radius / inner-triangle circumradius
    roughness=0.10,                    # slope spread across the fibre (surface roughness, yarn curvature)
    axis_spread=0.07,                  # slope spread along the fibre (float curvature)
    bias_deg=0.0,                      # warp floats lean this far from the y axis toward x
    slope_scales=(1.0,),               # scale mixture of the slope spreads (heavy tails)...
    slope_scale_weights=(1.0,),        # ...and its weights (sum to 1)
    fibre_albedo=(0.0, 0.0, 0.0),      # dye-tinted fibre-scattering lobe on the fibres' cone, RGB
    fibre_spread=0.25,                 # width of that lobe in t.(wi + wo)
    retro_albedo=(0.0, 0.0, 0.0),      # retro-reflective lobe, RGB
    retro_width=0.05,                  # its width in 1 - wi.wo
)

FABRICS: dict[str, dict] = {
    "satin": {},
    "twill": dict(warp_weight=0.65, bias_deg=12.0, axis_spread=0.09),
    "plain": dict(warp_weight=0.50, axis_spread=0.15, roughness=0.14,
                  diffuse=(0.30, 0.05, 0.04)),
    "acetate": dict(eta=1.48, roughness=0.08, axis_spread=0.05, slope_scales=(0.6, 1.0, 2.6),
                    slope_scale_weights=(0.45, 0.40, 0.15), diffuse=(0.03, 0.03, 0.035)),
    "dyed": dict(diffuse=(0.06, 0.02, 0.015), fibre_albedo=(0.30, 0.06, 0.03), fibre_spread=0.25,
                 retro_albedo=(0.04, 0.02, 0.015), retro_width=0.05),
}

_CREST_SAMPLES = 24  # quadrature points along the rounded crest (smoothed by `roughness`)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _cross_section_slopes(flatten: float, corner_radius: float):
    """Normal slopes across one fibre and their projected widths (weights, summing to 1).

    The inner triangle has circumradius 1 and apex up, so each flank's outward
    normal is 60 degrees from vertical and a flank is sqrt(3) long; its
    projected width is sqrt(3)/2. The crest arc of radius r covers normals
    -60..60 degrees with projected width r cos(t) dt. Squashing heights by
    `flatten` keeps widths and scales slopes: slope = flatten * tan(t).
    """
    flank_slope = flatten * math.tan(math.radians(60.0))
    flank_width = math.sqrt(3.0) / 2.0
    edges = np.linspace(-math.pi / 3, math.pi / 3, _CREST_SAMPLES + 1)
    mid = 0.5 * (edges[:-1] + edges[1:])
    crest_width = corner_radius * (np.sin(edges[1:]) - np.sin(edges[:-1]))  # exact per-cell width
    slopes = np.concatenate([[-flank_slope, flank_slope], flatten * np.tan(mid)])
    widths = np.concatenate([[flank_width, flank_width], crest_width])
    return slopes, widths / widths.sum()


class VirtualFabric:
    """A woven fabric's true BRDF, computed from fibre geometry (see the module docstring)."""

    def __init__(self, name: str = "satin", **overrides):
        if name not in FABRICS:
            raise KesclError(f"unknown virtual fabric '{name}'; choose one of {', '.join(FABRICS)}.")
        params = dict(_DEFAULTS, **FABRICS[name])
        unknown = sorted(set(overrides) - set(params))
        if unknown:
            raise KesclError(f"unknown virtual-fabric parameter(s) {', '.join(unknown)}; "
                             f"known: {', '.join(sorted(params))}.")
        params.update(overrides)
        self.name = name
        self.params = params
        self.eta = float(params["eta"])
        self.diffuse = np.asarray(params["diffuse"], dtype=np.float64).reshape(3)
        self.fibre_albedo = np.asarray(params["fibre_albedo"], dtype=np.float64).reshape(3)
        self.retro_albedo = np.asarray(params["retro_albedo"], dtype=np.float64).reshape(3)
        scales = np.asarray(params["slope_scales"], dtype=np.float64)
        scale_w = np.asarray(params["slope_scale_weights"], dtype=np.float64)
        if not (self.eta > 1.0 and np.all(self.diffuse >= 0) and np.all(self.diffuse < 1)
                and 0.0 <= params["warp_weight"] <= 1.0 and params["roughness"] > 0
                and params["axis_spread"] > 0 and params["flatten"] > 0
                and params["corner_radius"] >= 0
                and scales.shape == scale_w.shape and scales.ndim == 1 and np.all(scales > 0)
                and np.all(scale_w >= 0) and abs(scale_w.sum() - 1.0) < 1e-9
                and np.all(self.fibre_albedo >= 0) and np.all(self.retro_albedo >= 0)
                and np.all(self.diffuse + self.fibre_albedo + self.retro_albedo < 1)
                and params["fibre_spread"] > 0 and params["retro_width"] > 0):
            raise KesclError(f"virtual fabric '{name}' has out-of-range parameters {params}.")
        self._build_mixture()

    def _build_mixture(self):
        """Slope-space Gaussian mixture: weights (K,), means (K, 2), covariances (K, 2, 2)."""
        p = self.params
        slopes, widths = _cross_section_slopes(p["flatten"], p["corner_radius"])
        weights, means, covs = [], [], []
        layers = ((p["warp_weight"], 90.0 - p["bias_deg"]), (1.0 - p["warp_weight"], 0.0))
        self._fibre_axes = []                               # (weight, unit axis in 3D) per layer
        for layer_weight, axis_deg in layers:
            if layer_weight == 0.0:
                continue
            a = math.radians(axis_deg)
            along = np.array([math.cos(a), math.sin(a)])    # fibre axis in the x-y plane
            across = np.array([math.sin(a), -math.cos(a)])  # across the fibre
            self._fibre_axes.append((layer_weight, np.array([along[0], along[1], 0.0])))
            for k, kw in zip(p["slope_scales"], p["slope_scale_weights"]):
                cov = k * k * (p["roughness"] ** 2 * np.outer(across, across)
                               + p["axis_spread"] ** 2 * np.outer(along, along))
                for s, w in zip(slopes, widths):
                    weights.append(layer_weight * w * kw)
                    means.append(s * across)
                    covs.append(cov)
        self._w = np.array(weights)
        self._mu = np.array(means)
        self._cov = np.array(covs)
        self._cov_inv = np.linalg.inv(self._cov)
        self._norm = 1.0 / (2.0 * math.pi * np.sqrt(np.linalg.det(self._cov)))

    # --- microfacet pieces --------------------------------------------------------

    def ndf(self, m) -> np.ndarray:
        """D(m) for unit normals m (N, 3); normalised so that the integral of D cos(theta_m) is 1."""
        m = np.asarray(m, dtype=np.float64)
        mz = m[..., 2]
        out = np.zeros(mz.shape)
        up = mz > 0
        mu = m[up]
        slope = -mu[:, :2] / mu[:, 2:3]                            # (n, 2)
        d = slope[:, None, :] - self._mu[None, :, :]               # (n, K, 2)
        q = np.einsum("nki,kij,nkj->nk", d, self._cov_inv, d)
        p22 = (np.exp(-0.5 * q) * (self._w * self._norm)).sum(axis=1)
        out[up] = p22 / mu[:, 2] ** 4
        return out

    def smith_lambda(self, w) -> np.ndarray:
        """Smith's Lambda(w) for unit directions (N, 3) above the surface (0 at the normal)."""
        from scipy.special import erfc  # here, so listing FABRICS for --help stays light
        w = np.asarray(w, dtype=np.float64)
        sin_t = np.hypot(w[..., 0], w[..., 1])
        out = np.zeros(sin_t.shape)
        tilted = sin_t > 1e-12
        wt = w[tilted]
        st = sin_t[tilted]
        u = wt[:, :2] / st[:, None]                                 # azimuth direction (n, 2)
        a = wt[:, 2] / st                                           # cot(theta)
        mean = u @ self._mu.T                                       # (n, K) projected slope means
        var = np.einsum("ni,kij,nj->nk", u, self._cov, u)
        s = np.sqrt(var)
        z = (a[:, None] - mean) / s
        tail = s * (_INV_SQRT_2PI * np.exp(-0.5 * z * z) - z * 0.5 * erfc(z / math.sqrt(2.0)))
        out[tilted] = (tail * self._w).sum(axis=1) / a
        return out

    def fresnel(self, cos_theta) -> np.ndarray:
        """Unpolarised dielectric Fresnel reflectance for incidence cosines (Walter et al. 2007, eq. 22)."""
        c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)
        g = np.sqrt(self.eta ** 2 - 1.0 + c * c)
        a = (g - c) / (g + c)
        b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
        return 0.5 * a * a * (1.0 + b * b)

    # --- the BRDF -------------------------------------------------------------------

    def true_brdf(self, wi, wo) -> np.ndarray:
        """BRDF (N, 3) in 1/sr for unit directions wi, wo (N, 3) in the fabric frame; 0 below the horizon."""
        wi = np.atleast_2d(np.asarray(wi, dtype=np.float64))
        wo = np.atleast_2d(np.asarray(wo, dtype=np.float64))
        ci, co = wi[:, 2], wo[:, 2]
        out = np.zeros((wi.shape[0], 3))
        ok = (ci > 0) & (co > 0)
        if not ok.any():
            return out
        wi, wo, ci, co = wi[ok], wo[ok], ci[ok], co[ok]
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        spec = (self.fresnel(np.einsum("ni,ni->n", wi, h)) * self.ndf(h)
                / (1.0 + self.smith_lambda(wi) + self.smith_lambda(wo)) / (4.0 * ci * co))
        out[ok] = self.diffuse / math.pi + spec[:, None]
        if np.any(self.fibre_albedo > 0):
            s = wi + wo
            cone = sum(w * np.exp(-0.5 * (s @ t / self.params["fibre_spread"]) ** 2)
                       for w, t in self._fibre_axes)
            out[ok] += (cone / math.pi)[:, None] * self.fibre_albedo
        if np.any(self.retro_albedo > 0):
            retro = np.exp(-(1.0 - np.einsum("ni,ni->n", wi, wo)) / self.params["retro_width"])
            out[ok] += (retro / math.pi)[:, None] * self.retro_albedo
        return out

    def describe(self) -> str:
        """One line naming the preset and its parameters (for the device identity and --help)."""
        return f"{self.name}: " + ", ".join(f"{k}={v}" for k, v in self.params.items())
