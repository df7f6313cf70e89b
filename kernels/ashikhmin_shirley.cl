/* Ashikhmin-Shirley anisotropic Phong BRDF; reference: kescl/models/ashikhmin.py.
 * p = [nu, nv, specular Rs r g b, diffuse Rd r g b].
 *
 * Written for accuracy without extra divisions (three per evaluation):
 * - h_z^e = exp(e log(h_z^2) / 2), log(h_z^2) from whichever of hz, sin^2 theta_h
 *   = hx^2 + hy^2 is not a cancellation: log(hz^2) for grazing h, else
 *   log1p(-sin^2): 1 - sin^2 is rounded and its rounding error (exact by
 *   Fast2Sum) added back to first order, so e up to 1e5 keeps full precision
 *   near h = n (a rounded hz would cost e * 1e-16 there); one k_log either way;
 * - k = cos(theta_d) = |wi + wo| / 2 and 1 - k = sin^2(theta_d) / (1 + k) with
 *   sin^2(theta_d) = |wi - wo|^2 / 4: no cancellation at theta_d -> 90 or 0 deg;
 * - 1 / (k max(cos i, cos o)) and 1 / (1 + k) share one division;
 * - exp(x) is applied as (c exp(x/2)) exp(x/2), which underflows gradually
 *   instead of stopping at k_exp's clamp. */

/* k_exp clamps its argument here; a half exponent below it is flushed to zero. */
#ifdef KESCL_DOUBLE
#define AS_HALF_EXP_MIN R(-700.0)
#else
#define AS_HALF_EXP_MIN R(-87.0)
#endif

/* 1 - (1 - x)^5 expanded, so that it keeps its relative accuracy as x -> 0 (grazing). */
KINLINE REAL as_one_minus_pow5(REAL x)
{
    return x * (R(5.0) + x * (R(-10.0) + x * (R(10.0) + x * (R(-5.0) + x))));
}

KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL nu = p[0], nv = p[1];
    const REAL norm = K_SQRT((nu + R(1.0)) * (nv + R(1.0))) * (R(0.125) * K_INV_PI);  /* uniform */
    const REAL diffuse_norm = R(28.0) / R(23.0) * K_INV_PI;
    const REAL up = (iz > R(0.0) && oz > R(0.0)) ? R(1.0) : R(0.0);
    const REAL ci = k_max(iz, R(0.0)), co = k_max(oz, R(0.0));
    const REAL mx = k_max(ci, co);

    const REAL sx = ix + ox, sy = iy + oy, sz = iz + oz;
    const REAL dx = ix - ox, dy = iy - oy, dz = iz - oz;
    const REAL k = R(0.5) * K_SQRT(sx * sx + sy * sy + sz * sz);
    const REAL sin2_d = R(0.25) * (dx * dx + dy * dy + dz * dz);

    /* Exponent e = (nu hx^2 + nv hy^2) / sin^2(theta_h); at h = n, where it is
     * 0/0 and h_z^e = 1 for any e, the mean exponent stands in. */
    const REAL hx2 = hx * hx, hy2 = hy * hy, sin2_h = hx2 + hy2;
    const REAL e = sin2_h > K_TINY ? (nu * hx2 + nv * hy2) / k_max(sin2_h, K_TINY)
                                   : R(0.5) * (nu + nv);
    const REAL y = R(1.0) - sin2_h;
    const REAL y_err = -sin2_h - (y - R(1.0));            /* 1 - sin2_h = y + y_err exactly */
    const int near_normal = sin2_h < R(0.5);
    /* + y_err / y, with 2 - y standing in for 1/y (y in (0.5, 1]: error < eps/4). */
    const REAL log_hz2 = k_log(near_normal ? y : hz * hz)
                         + (near_normal ? y_err * (R(2.0) - y) : R(0.0));
    const REAL half_exp = R(0.25) * e * log_hz2;

    const REAL inv = R(1.0) / k_max(k * mx * (R(1.0) + k), K_TINY);
    const REAL lobe_scale = norm * (R(1.0) + k) * inv;   /* norm / (k max(cos i, cos o)) */
    const REAL half_pow = half_exp > AS_HALF_EXP_MIN ? k_exp(half_exp) : R(0.0);
    const REAL lobe = up * (lobe_scale * half_pow) * half_pow;

    const REAL one_minus_k = k_min(sin2_d * (k * mx * inv), R(1.0));  /* sin^2 / (1 + k) */
    const REAL omk2 = one_minus_k * one_minus_k;
    const REAL lobe_w5 = lobe * omk2 * omk2 * one_minus_k;
    const REAL diff = up * diffuse_norm * as_one_minus_pow5(R(0.5) * ci) * as_one_minus_pow5(R(0.5) * co);

    /* Per channel: lobe F + f_d = lobe Rs + (1 - Rs)(lobe (1 - k)^5 + diff Rd). */
    rgb_t f = { lobe * p[2] + (R(1.0) - p[2]) * (lobe_w5 + diff * p[5]),
                lobe * p[3] + (R(1.0) - p[3]) * (lobe_w5 + diff * p[6]),
                lobe * p[4] + (R(1.0) - p[4]) * (lobe_w5 + diff * p[7]) };
    return f;
}

/* The per-cell table interface (grid.h). On the grid sin^2(theta_h) = st^2,
 * so the exponent e = nu cos^2(az) + nv sin^2(az) is uniform per rotation and
 * log(h_z^2) per cell: one exponential per rotation. The lobe's scale, the
 * Fresnel weight (1 - k)^5 (k = cos theta_d) and the diffuse term are per cell. */
#define KESCL_GRID 1
#define GRID_TERMS 1

typedef struct { VREAL quarter_log_hz2, lobe_scale, w5, diff; } grid_cell_t;

/* 1 - (1 - x)^5 without cancellation (as_one_minus_pow5, lane by lane) */
KINLINE VREAL asv_one_minus_pow5(VREAL x)
{
    return x * (R(5.0) + x * (R(-10.0) + x * (R(10.0) + x * (R(-5.0) + x))));
}

KINLINE grid_cell_t grid_cell(const grid_in_t* in, __global const REAL* restrict p)
{
    const REAL nu = p[0], nv = p[1];
    const REAL norm = K_SQRT((nu + R(1.0)) * (nv + R(1.0))) * (R(0.125) * K_INV_PI);
    const VREAL sin2_h = in->st * in->st;
    const VREAL y = R(1.0) - sin2_h;
    const VREAL y_err = -sin2_h - (y - R(1.0));         /* see kescl_brdf */
    const VINT near_normal = sin2_h < R(0.5);
    const VREAL log_hz2 = near_normal ? kv_log(y) + y_err * (R(2.0) - y) : kv_log(in->ct * in->ct);
    const VREAL k = in->cd, mx = kv_max(in->ci, in->co);
    const VREAL one_minus_k = kv_min(in->sd * in->sd / (R(1.0) + k), (VREAL)R(1.0));
    const VREAL omk2 = one_minus_k * one_minus_k;
    grid_cell_t c;
    c.quarter_log_hz2 = R(0.25) * log_hz2;
    c.lobe_scale = norm / kv_max(k * mx, (VREAL)K_TINY);
    c.w5 = omk2 * omk2 * one_minus_k;
    c.diff = (R(28.0) / R(23.0) * K_INV_PI) * asv_one_minus_pow5(R(0.5) * in->ci)
             * asv_one_minus_pow5(R(0.5) * in->co);
    return c;
}

KINLINE void grid_terms(VREAL* t, const grid_cell_t* c, __global const REAL* restrict u,
                        __global const REAL* restrict p)
{
    const REAL ca = u[0], sa = u[1];  /* cos, sin of the rotation (Model.grid_rotation_values) */
    const REAL e = p[0] * ca * ca + p[1] * sa * sa;          /* uniform per rotation */
    const VREAL half_exp = c->quarter_log_hz2 * e;
    const VREAL h = half_exp > AS_HALF_EXP_MIN ? kv_exp(half_exp) : (VREAL)R(0.0);
    t[0] = h * h;
}

KINLINE vrgb_t grid_value(const VREAL* mean, const grid_cell_t* c, __global const REAL* restrict p)
{
    const VREAL lobe = c->lobe_scale * mean[0];
    const VREAL lw5 = lobe * c->w5;
    vrgb_t f = { lobe * p[2] + (R(1.0) - p[2]) * (lw5 + c->diff * p[5]),
                 lobe * p[3] + (R(1.0) - p[3]) * (lw5 + c->diff * p[6]),
                 lobe * p[4] + (R(1.0) - p[4]) * (lw5 + c->diff * p[7]) };
    return f;
}
