/* The extended-KES distribution rho(theta_h, psi = phi_h) shared by kes.cl and
 * kes_microfacet.cl; reference and rules: kescl/models/kes.py (KesCurves.rho_at).
 *
 * Packed p: [0] n_int, the number of theta_h intervals (tail included),
 * [1] 1/step (1/rad), [2] 1/sin^2(theta_b) (mirror blend), [3] 1/pole_cap,
 * [4..6] diffuse rgb, [7..9] specular rgb, [10] correction a, [11] correction c,
 * [12] eta, [13] cos floor, then from p[16] twenty tables of n_int values
 * each (structure of arrays): for each curve k = 0, 45, 90, 135 the four
 * Bernstein coefficients of ln(1/rho_k) (ln Z added for the microfacet form),
 * then the four of the leaf contrast u^b. (An array-of-structs layout let the
 * SLP vectoriser pack each interval's loads, which then stopped PoCL from
 * vectorising the work-item loop: 5x slower.)
 * h is the unit half vector. */
#define KES_NODE0 16
#ifdef KESCL_DOUBLE
#define KES_R_MIN R(1e-150)  /* above sqrt of the smallest normal double */
#else
#define KES_R_MIN R(1e-18)   /* above sqrt of the smallest normal float */
#endif

KINLINE REAL kes_rho(REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL r2 = hx * hx + hy * hy;
    const REAL r = K_SQRT(r2);
    const REAL theta = k_polar_angle(r, k_max(hz, R(0.0)));
    const REAL nint = p[0];
    const REAL u = k_clamp(theta * p[1], R(0.0), nint);
    const int i = (int)k_min(u, nint - R(1.0));
    const REAL t = u - (REAL)i, s = R(1.0) - t;
    /* Bernstein basis: nonnegative products, so each cubic is a sum of
     * same-signed terms times its coefficients (no cancellation). */
    const REAL b0 = s * s * s, b1 = R(3.0) * s * s * t, b2 = R(3.0) * s * t * t, b3 = t * t * t;
    const int n = (int)nint;
    __global const REAL* restrict q = p + KES_NODE0 + i;
#define KES_CUBIC(k) (q[(4 * (k)) * n] * b0 + q[(4 * (k) + 1) * n] * b1 \
                      + q[(4 * (k) + 2) * n] * b2 + q[(4 * (k) + 3) * n] * b3)
    /* Four same-shaped exp chains would be paired by the SLP vectoriser, which
     * stops the work-item loop from vectorising; "+ 0 * previous" (kept: no
     * fast-math, and every e is finite) makes each chain wait for the last. */
#define KES_AFTER(x, dep) ((x) + R(0.0) * (dep))
    const REAL e0 = k_exp(KES_CUBIC(0));
    const REAL e45 = k_exp(KES_AFTER(KES_CUBIC(1), e0));
    const REAL e90 = k_exp(KES_AFTER(KES_CUBIC(2), e45));
    const REAL e135 = k_exp(KES_AFTER(KES_CUBIC(3), e90));
    /* cos/sin of psi = phi_h. Below KES_R_MIN, r2 may have underflowed; there
     * |hx|, |hy| < KES_R_MIN too, so c, sn stay within [-1, 1] and the blend
     * weight keep is 0. (A clamp here was paired by the SLP vectoriser.) */
    const REAL ir = R(1.0) / k_max(r, KES_R_MIN);
    const REAL c = hx * ir, sn = hy * ir;
    const REAL pp = c + sn, mm = c - sn;
    /* Mirror blend: weights -> their psi-average 1/4 as theta_h -> 0,
     * 1 - beta = x (2 - x), x = min(sin^2 theta_h / sin^2 theta_b, 1). */
    const REAL x = k_min(r2 * p[2], R(1.0));
    const REAL keep = x * (R(2.0) - x);
    const REAL mix = R(0.25) * (R(1.0) - keep);
    REAL inv = (keep * (c * c * mm * pp) + mix) * e0 + (keep * (c * sn * pp * pp) + mix) * e45
             + (mix - keep * (sn * sn * mm * pp)) * e90 + (mix - keep * (c * sn * mm * mm)) * e135;  /* eq. (1) */
    const REAL emin = k_min(k_min(e0, e45), k_min(e90, e135));
    inv = k_max(inv, emin * p[3]);                                             /* pole rule */
#ifdef KES_NO_CORRECTION
#undef KES_CUBIC
    return R(1.0) / inv;  /* a = 0: the host built this variant (kes.py kernel_defines) */
#else
    /* A runtime "if (a != 0)" here, though uniform, kept the loop scalar. */
    const REAL ub = KES_CUBIC(4);
#undef KES_CUBIC
    const REAL sin4 = R(4.0) * c * sn * mm * pp;                               /* sin 4 psi */
    const REAL leaf = keep * ub * k_pow(KES_AFTER(sin4 < R(0.0) ? -sin4 : sin4, e135), p[11]);
    return (R(1.0) + p[10] * leaf) / inv;                                      /* eq. (3) */
#endif
#undef KES_AFTER
}

/* The distribution on the table grid (grid.h). theta_h is per cell (the host's
 * th plane), so the node interpolation (20 gathers), the four reciprocals, the
 * blend weight, the pole floor and the leaf's contrast are per cell; psi = phi_h
 * is the fabric rotation az itself (h = R_z(az) (st, 0, ct)), so the orientation
 * weights and |sin 4 psi|^c depend on the rotation alone: the host computes them
 * once per table (kes.py grid_rotation_values: u = w_0, w_45, w_90, w_135,
 * |sin 4 psi|^c, psi mod pi in Smith-table columns). Per rotation and cell:
 * 4 multiply-adds, a max and (with the leaf) one more. */
#ifdef KES_NO_CORRECTION
#define KES_GRID_TABLES 16
#else
#define KES_GRID_TABLES 20
#endif

typedef struct {
    VREAL e0, e45, e90, e135;  /* keep * e_k: the reciprocals times the blend's 1 - beta */
    VREAL mix;                 /* beta / 4 * sum_k e_k: the blended-out part, psi-independent */
    VREAL floor;               /* min_k e_k / pole_cap (pole rule) */
#ifndef KES_NO_CORRECTION
    VREAL leaf;                /* a keep v(theta_h): the four-leaf term's per-cell factor */
#endif
} kes_grid_t;

KINLINE kes_grid_t kes_grid_cell(const grid_in_t* in, __global const REAL* restrict p)
{
    const REAL nint = p[0];
    const VREAL u = kv_min(kv_max(in->th * p[1], (VREAL)R(0.0)), (VREAL)nint);
    const VINT iv = VINT_OF(kv_min(u, (VREAL)(nint - R(1.0))));  /* u >= 0: truncation is floor */
    const VREAL t = u - VREAL_OF(iv), s = R(1.0) - t;
    const VREAL b0 = s * s * s, b1 = R(3.0) * s * s * t, b2 = R(3.0) * s * t * t, b3 = t * t * t;
    /* The coefficients of each lane's interval: cells come in theta_h order, so a
     * work-item's lanes mostly share one interval (20 loads, broadcast); else
     * gathered lane by lane (320 loads: no vector gather in OpenCL C). */
    const int n = (int)nint;
    __attribute__((aligned(sizeof(VREAL)))) REAL cf[KES_GRID_TABLES][GRID_VW];
    const int16 i16 = convert_int16(iv);
    if (grid_run(i16, 0)) {
        __global const REAL* restrict q = p + KES_NODE0 + i16.s0;
        for (int m = 0; m < KES_GRID_TABLES; m++) *(VREAL*)cf[m] = (VREAL)q[m * n];
    } else {
        __attribute__((aligned(sizeof(int16)))) int il[GRID_VW];
        *(int16*)il = i16;
        for (int l = 0; l < GRID_VW; l++) {
            __global const REAL* restrict q = p + KES_NODE0 + il[l];
            for (int m = 0; m < KES_GRID_TABLES; m++) cf[m][l] = q[m * n];
        }
    }
#define KES_VCUBIC(k) (*(VREAL*)cf[4 * (k)] * b0 + *(VREAL*)cf[4 * (k) + 1] * b1 \
                       + *(VREAL*)cf[4 * (k) + 2] * b2 + *(VREAL*)cf[4 * (k) + 3] * b3)
    const VREAL e0 = kv_exp(KES_VCUBIC(0)), e45 = kv_exp(KES_VCUBIC(1));
    const VREAL e90 = kv_exp(KES_VCUBIC(2)), e135 = kv_exp(KES_VCUBIC(3));
    /* the mirror blend as in kes_rho, sin^2 theta_h = st^2 */
    const VREAL x = kv_min(in->st * in->st * p[2], (VREAL)R(1.0));
    const VREAL keep = x * (R(2.0) - x);
    kes_grid_t g;
    g.e0 = keep * e0; g.e45 = keep * e45; g.e90 = keep * e90; g.e135 = keep * e135;
    g.mix = R(0.25) * (R(1.0) - keep) * ((e0 + e45) + (e90 + e135));
    g.floor = kv_min(kv_min(e0, e45), kv_min(e90, e135)) * p[3];
#ifndef KES_NO_CORRECTION
    g.leaf = p[10] * keep * KES_VCUBIC(4);
#endif
#undef KES_VCUBIC
    return g;
}

/* 1 / rho without the leaf at the rotation with values u: eq. (1), floored */
KINLINE VREAL kes_grid_inv(const kes_grid_t* g, __global const REAL* restrict u)
{
    const VREAL inv = g->mix + u[0] * g->e0 + u[1] * g->e45 + u[2] * g->e90 + u[3] * g->e135;  /* eq. (1) */
    return kv_max(inv, g->floor);                                                         /* pole rule */
}

/* x times the leaf factor 1 + a keep v |sin 4 psi|^c (eq. 3), where the program has it */
KINLINE VREAL kes_grid_leaf(const kes_grid_t* g, __global const REAL* restrict u, VREAL x)
{
#ifdef KES_NO_CORRECTION
    return x;
#else
    return (R(1.0) + g->leaf * u[4]) * x;
#endif
}

/* Both forms' RGB from the specular factor s: rho_d / pi + rho_s s */
KINLINE vrgb_t kes_grid_rgb(VREAL s, __global const REAL* restrict p)
{
    const REAL d = K_INV_PI;
    vrgb_t f = { d * p[4] + s * p[7], d * p[5] + s * p[8], d * p[6] + s * p[9] };
    return f;
}
