/* The KES distribution as a normalised microfacet NDF (1/Z folded into the
 * packed coefficients), V-cavity masking and dielectric Fresnel:
 * f = rho_d/pi + rho_s F(wi.h) D(h) G / (4 cos i cos o). Reference: kescl/models/kes.py. */
KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL up = (iz > R(0.0) && oz > R(0.0)) ? R(1.0) : R(0.0);
    /* cos theta_d = |wi + wo| / 2 = (wi + wo).h / 2: symmetric, so f(wi, wo) = f(wo, wi) bit for bit */
    const REAL cd = k_clamp(R(0.5) * ((ix + ox) * hx + (iy + oy) * hy + (iz + oz) * hz), K_TINY, R(1.0));
    const REAL D = kes_rho(hx, hy, hz, p);
    /* V-cavity masking G = min(1, 2 hz min(ci, co) / cd) (wi.h = wo.h = cd), folded
     * into the cosine term: G / (4 ci co) = 1 / max(4 ci co, 2 cd max(ci, co) / hz),
     * which never divides by a cosine. (k_min(1, g) here also kept PoCL 3.0 from
     * vectorising the work-item loop.) */
    const REAL ci = k_max(iz, R(0.0)), co = k_max(oz, R(0.0));
    const REAL den = k_max(R(4.0) * ci * co, R(2.0) * cd * k_max(ci, co) / k_max(hz, K_TINY));
    const REAL F = k_fresnel_dielectric(cd, p[12]);
    const REAL s = up * F * D / k_max(den, p[13]);  /* p[13]: the denominator floor (kes.py DEN_FLOOR) */
    const REAL d = up * K_INV_PI;
    rgb_t f = { d * p[4] + s * p[7], d * p[5] + s * p[8], d * p[6] + s * p[9] };
    return f;
}
