/* The KES distribution as a normalised microfacet NDF (1/Z folded into the
 * packed coefficients), Smith or V-cavity masking and dielectric Fresnel:
 * f = rho_d/pi + rho_s F(wi.h) D(h) G / (4 cos i cos o). Reference: kescl/models/kes.py.
 * Packed after kes_dist.h's layout: p[14] = 1 for Smith masking (0: V-cavity), and after
 * the twenty curve tables the Smith table B(cos theta, phi), KES_MASK_NT rows of
 * KES_MASK_NP + 1 values (kes.py backfacing_area; zeros for V-cavity). */
#define KES_MASK_NT 46  /* kes.py MASK_NT: cos theta = 1, 44/45, ..., 0 */
#define KES_MASK_NP 24  /* kes.py MASK_NP: phi = 0, 7.5, ..., 180 degrees (wrap column) */

/* B of the unit direction (x, y, z), bilinear in (cos theta, phi mod pi): kes.py bilinear_backfacing.
 * "+ 0 * after" (after: a finite value computed before) makes the lookup wait for it, or the
 * SLP vectoriser pairs the two lookups (or one with kes_rho) and the work-item loop stays scalar. */
KINLINE REAL kes_backfacing(REAL x0, REAL y0, REAL z0, REAL after, __global const REAL* restrict t)
{
    const REAL x = x0 + R(0.0) * after, y = y0 + R(0.0) * after, z = z0 + R(0.0) * after;
    const REAL r = K_SQRT(x * x + y * y);
    /* phi mod pi: (x, y) turned into the upper half plane, then its angle from the
     * nearer of the +-x axes (k_polar_angle's first quadrant). Below KES_R_MIN phi is
     * arbitrary but row 0 (z = 1) is constant. */
    const REAL flip = y < R(0.0) ? R(-1.0) : R(1.0);
    const REAL xs = x * flip, ir = R(1.0) / k_max(r, KES_R_MIN);
    const REAL ax = xs < R(0.0) ? -xs : xs;
    const REAL from_x = k_polar_angle(y * flip * ir, ax * ir);
    const REAL phi = xs < R(0.0) ? K_PI - from_x : from_x;
    const REAL u = (R(1.0) - k_clamp(z, R(0.0), R(1.0))) * (REAL)(KES_MASK_NT - 1);
    const REAL v = k_clamp(phi * R(7.639437268410976), R(0.0), (REAL)KES_MASK_NP);  /* 24 / pi */
    const int i = (int)k_min(u, (REAL)(KES_MASK_NT - 2));
    const int j = (int)k_min(v, (REAL)(KES_MASK_NP - 1));
    const REAL a = u - (REAL)i, b = v - (REAL)j;
    __global const REAL* restrict q = t + i * (KES_MASK_NP + 1) + j;
    const REAL row0 = q[0] + b * (q[1] - q[0]);
    const REAL row1 = q[KES_MASK_NP + 1] + b * (q[KES_MASK_NP + 2] - q[KES_MASK_NP + 1]);
    return row0 + a * (row1 - row0);
}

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
#ifndef KES_NO_VCAVITY
    const REAL den_v = k_max(R(4.0) * ci * co, R(2.0) * cd * k_max(ci, co) / k_max(hz, K_TINY));
#endif
#ifndef KES_NO_SMITH
    /* height-correlated Smith G = 1 / (1 + B_i / ci + B_o / co), folded likewise:
     * G / (4 ci co) = 1 / (4 (ci co + (B_i co + B_o ci))), symmetric bit for bit */
    __global const REAL* restrict tab = p + KES_NODE0 + 20 * (int)p[0];
    const REAL bi = kes_backfacing(ix, iy, iz, D, tab);
    const REAL bo = kes_backfacing(ox, oy, oz, bi, tab);
    const REAL den_s = R(4.0) * (ci * co + (bi * co + bo * ci));
#endif
#if defined(KES_NO_SMITH)
    const REAL den = den_v;
#elif defined(KES_NO_VCAVITY)
    const REAL den = den_s;
#else
    const REAL den = p[14] > R(0.5) ? den_s : den_v;  /* the general program (a fit) */
#endif
    const REAL F = k_fresnel_dielectric(cd, p[12]);
    const REAL s = up * F * D / k_max(den, p[13]);  /* p[13]: the denominator floor (kes.py DEN_FLOOR) */
    const REAL d = up * K_INV_PI;
    rgb_t f = { d * p[4] + s * p[7], d * p[5] + s * p[8], d * p[6] + s * p[9] };
    return f;
}
