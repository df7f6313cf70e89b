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

/* The per-cell table interface (grid.h), in the specialised programs (one
 * masking; the general program of a fit tabulates nothing and keeps the scalar
 * path). Per cell: the distribution's invariants (kes_dist.h), Fresnel of
 * cos theta_d, and for V-cavity masking the whole of F G / (4 ci co), which
 * depends on ci, co, cd and h_z alone. Smith's B depends on each direction's
 * azimuth, which the rotation shifts: per cell its table row (from cos theta)
 * and the direction's azimuth in table columns, per rotation the column index
 * and four gathers per direction. */
#if defined(KES_NO_SMITH) || defined(KES_NO_VCAVITY)
#define KESCL_GRID 1
#define GRID_TERMS 1

#ifdef KES_NO_SMITH
typedef struct { kes_grid_t d; VREAL spec; } grid_cell_t;
#else
typedef struct { kes_grid_t d; VREAL F, ci, co, ai, ao, vi, vo; VINT rowi, rowo; } grid_cell_t;

/* B at table row offset row (+ fraction a to the next row) and column position v (in
 * [0, 2 KES_MASK_NP): the azimuth mod 2 pi, folded here to mod pi): kes_backfacing's bilinear
 * read, lane by lane gathers */
KINLINE VREAL kes_grid_backfacing(VINT row, VREAL a, VREAL v0, __global const REAL* restrict t)
{
    const VREAL np = (VREAL)(REAL)KES_MASK_NP;
    const VREAL v = kv_min(kv_max(v0 >= np ? v0 - np : v0, (VREAL)R(0.0)), np);
    const VINT j = VINT_OF(kv_min(v, (VREAL)(REAL)(KES_MASK_NP - 1)));
    const VREAL b = v - VREAL_OF(j);
    __attribute__((aligned(sizeof(int16)))) int il[GRID_VW];
    *(int16*)il = convert_int16(row + j);
    __attribute__((aligned(sizeof(VREAL)))) REAL q[4][GRID_VW];
    for (int l = 0; l < GRID_VW; l++) {
        __global const REAL* restrict e = t + il[l];
        q[0][l] = e[0]; q[1][l] = e[1]; q[2][l] = e[KES_MASK_NP + 1]; q[3][l] = e[KES_MASK_NP + 2];
    }
    const VREAL row0 = *(VREAL*)q[0] + b * (*(VREAL*)q[1] - *(VREAL*)q[0]);
    const VREAL row1 = *(VREAL*)q[2] + b * (*(VREAL*)q[3] - *(VREAL*)q[2]);
    return row0 + a * (row1 - row0);
}
#endif

KINLINE grid_cell_t grid_cell(const grid_in_t* in, __global const REAL* restrict p)
{
    grid_cell_t c;
    c.d = kes_grid_cell(in, p);
    const VREAL cd = kv_min(kv_max(in->cd, (VREAL)K_TINY), (VREAL)R(1.0));
    const VREAL F = kv_fresnel_dielectric(cd, p[12]);
#ifdef KES_NO_SMITH
    const VREAL den = kv_max(R(4.0) * in->ci * in->co,
                             R(2.0) * cd * kv_max(in->ci, in->co) / kv_max(in->ct, (VREAL)K_TINY));
    c.spec = F / kv_max(den, (VREAL)p[13]);
#else
    c.F = F; c.ci = in->ci; c.co = in->co;
    const REAL rows = (REAL)(KES_MASK_NT - 1), cols = R(7.639437268410976);  /* 24 / pi */
    const VREAL ui = (R(1.0) - kv_min(kv_max(in->ci, (VREAL)R(0.0)), (VREAL)R(1.0))) * rows;
    const VREAL uo = (R(1.0) - kv_min(kv_max(in->co, (VREAL)R(0.0)), (VREAL)R(1.0))) * rows;
    const VINT ii = VINT_OF(kv_min(ui, (VREAL)(rows - R(1.0))));
    const VINT io = VINT_OF(kv_min(uo, (VREAL)(rows - R(1.0))));
    c.ai = ui - VREAL_OF(ii); c.ao = uo - VREAL_OF(io);
    c.rowi = ii * (KES_MASK_NP + 1); c.rowo = io * (KES_MASK_NP + 1);
    c.vi = in->pi * cols; c.vo = in->po * cols;
#endif
    return c;
}

KINLINE void grid_terms(VREAL* t, const grid_cell_t* c, __global const REAL* restrict u,
                        __global const REAL* restrict p)
{
    const VREAL inv = kes_grid_inv(&c->d, u);
#ifdef KES_NO_SMITH
    const VREAL r = kv_rcp_pos(inv);
#else
    const REAL vaz = u[5];  /* the rotation mod pi in table columns */
    __global const REAL* restrict tab = p + KES_NODE0 + 20 * (int)p[0];
    const VREAL bi = kes_grid_backfacing(c->rowi, c->ai, c->vi + vaz, tab);
    const VREAL bo = kes_grid_backfacing(c->rowo, c->ao, c->vo + vaz, tab);
    const VREAL den = R(4.0) * (c->ci * c->co + (bi * c->co + bo * c->ci));
    const VREAL r = kv_rcp_pos(inv * kv_max(den, (VREAL)p[13]));
#endif
    t[0] = kes_grid_leaf(&c->d, u, r);
}

KINLINE vrgb_t grid_value(const VREAL* mean, const grid_cell_t* c, __global const REAL* restrict p)
{
#ifdef KES_NO_SMITH
    return kes_grid_rgb(c->spec * mean[0], p);
#else
    return kes_grid_rgb(c->F * mean[0], p);
#endif
}
#endif
