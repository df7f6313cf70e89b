/* Anisotropic GGX (Trowbridge-Reitz) microfacet BRDF with height-correlated
 * Smith masking and dielectric Fresnel; reference: kescl/models/ggx.py.
 * p = [alpha_x, alpha_y, eta, diffuse r g b, specular r g b]. */
KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL ax = p[0], ay = p[1], eta = p[2];
    const REAL iax2 = R(1.0) / (ax * ax), iay2 = R(1.0) / (ay * ay);  /* uniform: hoisted */
    const REAL up = (iz > R(0.0) && oz > R(0.0)) ? R(1.0) : R(0.0);
    const REAL ci = k_max(iz, R(0.0)), co = k_max(oz, R(0.0));
    /* D = 1 / (pi ax ay q^2), q = hx^2/ax^2 + hy^2/ay^2 + hz^2. */
    const REAL q = hx * hx * iax2 + hy * hy * iay2 + hz * hz;
    /* G2 / (4 ci co) = 1 / (2 (co S_i + ci S_o)), S = sqrt(c^2 + ax^2 wx^2 + ay^2 wy^2):
     * the height-correlated Smith term with the cosines multiplied through, so no
     * cosine is ever a divisor (finite at grazing, fewer divisions). */
    const REAL si = K_SQRT(ci * ci + ax * ax * ix * ix + ay * ay * iy * iy);
    const REAL so = K_SQRT(co * co + ax * ax * ox * ox + ay * ay * oy * oy);
    const REAL cos_ih = k_clamp(ix * hx + iy * hy + iz * hz, R(0.0), R(1.0));
    const REAL F = k_fresnel_dielectric(cos_ih, eta);
    const REAL s = up * F * K_INV_PI
                   / k_max(ax * ay * q * q * R(2.0) * (co * si + ci * so), K_TINY);
    const REAL d = up * K_INV_PI;
    rgb_t f = { d * p[3] + s * p[6], d * p[4] + s * p[7], d * p[5] + s * p[8] };
    return f;
}

/* The per-cell table interface (grid.h). Over a cell's rotations only D's
 * q and the two Smith roots change; Fresnel (cos theta_i.h = cd), the
 * diffuse term and the colours are per cell. With a_lo <= a_hi the smaller
 * and larger of ax, ay, and w_hi the rotated component of w along the
 * rougher axis, ax^2 wx^2 + ay^2 wy^2 = a_lo^2 |w_xy|^2 + (a_hi^2 - a_lo^2) w_hi^2:
 * every term positive (no cancellation) and |w_xy|^2 rotation-invariant; the
 * cell's in-plane components come scaled by sqrt(a_hi^2 - a_lo^2). On the grid
 * q >= 1 (alpha <= 1) and co S_i + ci S_o >= 2 ci co > 0, so the reciprocal
 * needs no floor. Per rotation: 13 flops and 3 sqrt/div, the latter on the
 * FMA units (kv_sqrt_pos, kv_rcp_pos: 10 more flops and 3 estimates). */
#define KESCL_GRID 1
#define GRID_TERMS 1

typedef struct { VREAL ix, iy, ox, oy, ci, co, pi, po, st2, ct2, F; } grid_cell_t;

KINLINE grid_cell_t grid_cell(const grid_in_t* in, __global const REAL* restrict p)
{
    const REAL ax2 = p[0] * p[0], ay2 = p[1] * p[1];
    const REAL lo2 = k_min(ax2, ay2), d = K_SQRT(k_max(ax2, ay2) - lo2);
    grid_cell_t c;
    c.ix = d * in->ix; c.iy = d * in->iy; c.ox = d * in->ox; c.oy = d * in->oy;
    c.ci = in->ci; c.co = in->co;
    c.pi = in->ci * in->ci + lo2 * (in->ix * in->ix + in->iy * in->iy);
    c.po = in->co * in->co + lo2 * (in->ox * in->ox + in->oy * in->oy);
    c.st2 = in->st * in->st;
    c.ct2 = in->ct * in->ct;
    c.F = kv_fresnel_dielectric(kv_min(kv_max(in->cd, (VREAL)R(0.0)), (VREAL)R(1.0)), p[2]);
    return c;
}

KINLINE void grid_terms(VREAL* t, const grid_cell_t* c, __global const REAL* restrict u,
                        __global const REAL* restrict p)
{
    const REAL ca = u[0], sa = u[1];  /* cos, sin of the rotation (Model.grid_rotation_values) */
    const REAL iax2 = R(1.0) / (p[0] * p[0]), iay2 = R(1.0) / (p[1] * p[1]);  /* uniform: hoisted */
    const int x_lo = p[0] <= p[1];
    /* w_hi = s1 wx0 + c1 wy0: the rotated y component when ax is the smaller, else x */
    const REAL s1 = x_lo ? sa : ca, c1 = x_lo ? ca : -sa;
    const REAL Q = ca * ca * iax2 + sa * sa * iay2;          /* uniform per rotation */
    const VREAL wi = s1 * c->ix + c1 * c->iy, wo = s1 * c->ox + c1 * c->oy;
    const VREAL si = kv_sqrt_pos(wi * wi + c->pi), so = kv_sqrt_pos(wo * wo + c->po);
    const VREAL q = c->st2 * Q + c->ct2;
    t[0] = kv_rcp_pos(q * q * (c->co * si + c->ci * so));
}

KINLINE vrgb_t grid_value(const VREAL* mean, const grid_cell_t* c, __global const REAL* restrict p)
{
    const VREAL s = c->F * mean[0] * (R(0.5) * K_INV_PI / (p[0] * p[1]));
    const REAL d = K_INV_PI;
    vrgb_t f = { d * p[3] + s * p[6], d * p[4] + s * p[7], d * p[5] + s * p[8] };
    return f;
}
