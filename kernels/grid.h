/* The table kernels' optional per-cell interface: explicit vectors of
 * GRID_VW cells per work-item, invariants computed once per cell, a plain
 * loop over the fabric rotations that accumulates in registers.
 *
 * Why vectors: PoCL 3.0 vectorises only the innermost loop, so a rotation
 * loop inside a scalar work-item body runs scalar. With explicit vector types
 * each operation covers GRID_VW cells (float16 fills an AVX-512 register) and
 * the loop needs no vectoriser at all.
 *
 * A model opts in by defining KESCL_GRID in its kernel file and providing
 *
 *   typedef struct { ... } grid_cell_t;          per-cell invariants (VREAL fields)
 *   #define GRID_TERMS n                         rotation-dependent terms (n >= 1)
 *   KINLINE grid_cell_t grid_cell(const grid_in_t* in, __global const REAL* restrict p);
 *   KINLINE void grid_terms(VREAL* t, const grid_cell_t* c, __global const REAL* restrict u,
 *                           __global const REAL* restrict p);
 *   KINLINE vrgb_t grid_value(const VREAL* mean, const grid_cell_t* c,
 *                             __global const REAL* restrict p);
 *
 * grid_terms gives the terms at one fabric rotation, whose values u the host
 * computes once per table (Model.grid_rotation_values: by default u = (cos, sin)
 * of the rotation; a model puts there whatever depends on the rotation alone,
 * since scalar work per rotation competes with the vector work for the same
 * units); the drivers sum the terms over the rotations (the isotropic table) or
 * take one (the anisotropic table's phi_h bin) and grid_value turns their mean
 * into RGB. Models without KESCL_GRID keep the scalar kescl_brdf path.
 */
#define GRID_VW 16

#ifdef KESCL_DOUBLE
#define K_HUGE R(1.79769313486231570815e308)  /* the largest finite value */
typedef double16 VREAL;
typedef long16 VINT;
#define VINT_OF(x) convert_long16(x)
#define VREAL_OF(x) convert_double16(x)
#else
#define K_HUGE R(3.40282346638528859812e38)
typedef float16 VREAL;
typedef int16 VINT;
#define VINT_OF(x) convert_int16(x)
#define VREAL_OF(x) convert_float16(x)
#endif

/* One vector of cells as the drivers hand it to a model, in the cell's own
 * frame (rotation 0): h = (st, 0, ct), wi = (ix, iy, ci), wo = (ox, oy, co),
 * cos(theta_d) = wi.h = cd, sin(theta_d) = sd, theta_h = th, and the azimuths
 * of wi and wo modulo pi, pi and po (in [0, pi)). The rotation R_z(az) turns
 * all three vectors (adding az to their azimuths); z components, cd and th are
 * rotation-invariant. */
typedef struct { VREAL st, ct, sd, cd, ix, iy, ci, ox, oy, co, th, pi, po; } grid_in_t;

typedef struct { VREAL r, g, b; } vrgb_t;

/* The vector square root, call-free where the target's builtin is known
 * (PoCL leaves OpenCL's sqrt(float16) a call); 4 = round as the MXCSR says. */
#if defined(__AVX512F__) && !defined(KESCL_DOUBLE)
#define KV_SQRT(x) __builtin_ia32_sqrtps512((x), 4)
#elif defined(__AVX512F__)
KINLINE VREAL kv_sqrt_pd(VREAL x)
{
    return (VREAL)(__builtin_ia32_sqrtpd512(x.lo, 4), __builtin_ia32_sqrtpd512(x.hi, 4));
}
#define KV_SQRT(x) kv_sqrt_pd(x)
#else
#define KV_SQRT(x) sqrt(x)
#endif

/* Square root and reciprocal of x > 0 on the FMA units, which here have
 * about 24x the divider's throughput (BENCHMARKS.md, the machine's ceiling):
 * AVX-512's 14-bit estimates refined by one Newton step, relative error
 * <= 1.2e-7 (measured 6.3e-8; tests/test_kernel_math.py). Exact elsewhere, and in float64.
 * For hot loops whose accuracy budget allows it; x must be positive and finite. */
#if defined(__AVX512F__) && !defined(KESCL_DOUBLE)
KINLINE VREAL kv_sqrt_pos(VREAL x)
{
    const VREAL y = __builtin_ia32_rsqrt14ps512_mask(x, x, (ushort)0xffff);  /* ~ 1/sqrt(x) */
    const VREAL s = x * y;                                                    /* ~ sqrt(x) */
    return s + (R(0.5) * y) * (x - s * s);        /* Newton on s^2 = x: error squared */
}
KINLINE VREAL kv_rcp_pos(VREAL x)
{
    const VREAL y = __builtin_ia32_rcp14ps512_mask(x, x, (ushort)0xffff);    /* ~ 1/x */
    return y + y * (R(1.0) - x * y);             /* Newton on x y = 1 */
}
#else
KINLINE VREAL kv_sqrt_pos(VREAL x) { return KV_SQRT(x); }
KINLINE VREAL kv_rcp_pos(VREAL x) { return R(1.0) / x; }
#endif

/* All lanes of d run d0, d0 + step, d0 + 2 step, ...: -1 if so, else 0 (step 0: all equal). */
KINLINE int grid_run(int16 d, int step)
{
    const int16 lane = (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    const int16 m = d == (int16)d.s0 + step * lane;
    const int8 m8 = m.lo & m.hi;
    const int4 m4 = m8.lo & m8.hi;
    const int2 m2 = m4.lo & m4.hi;
    return m2.s0 & m2.s1;
}

/* Selects, not the clamp/fmax builtins: PoCL 3.0 leaves builtins as calls. */
KINLINE VREAL kv_max(VREAL a, VREAL b) { return a > b ? a : b; }
KINLINE VREAL kv_min(VREAL a, VREAL b) { return a < b ? a : b; }

/* Vector twins of common.h's k_exp and k_log: the same reductions lane by lane
 * and the same polynomial chains (K_EXP_POLY, K_LOG_POLY; tests/test_kernel_math.py
 * holds them to the scalar helpers). */
KINLINE VREAL kv_exp(VREAL x)
{
#ifdef KESCL_DOUBLE
    const VREAL xc = kv_min(kv_max(x, (VREAL)R(-700.0)), (VREAL)R(700.0));
#else
    const VREAL xc = kv_min(kv_max(x, (VREAL)R(-87.0)), (VREAL)R(88.0));
#endif
    const VREAL t = xc * K_LOG2E;
    const VINT n = VINT_OF(t + (t >= R(0.0) ? (VREAL)R(0.5) : (VREAL)R(-0.5)));
    const VREAL r = xc - VREAL_OF(n) * K_LN2;
    VREAL p;
    K_EXP_POLY(p, r);
#ifdef KESCL_DOUBLE
    return p * as_double16((n + 1023L) << 52);
#else
    return p * as_float16((n + 127) << 23);
#endif
}

KINLINE VREAL kv_log(VREAL x)
{
#ifdef KESCL_DOUBLE
    const VINT bits = as_long16(kv_max(x, (VREAL)R(1e-300)));
    VINT e = ((bits >> 52) & 0x7ffL) - 1023L;
    VREAL m = as_double16((bits & 0x000fffffffffffffL) | 0x3ff0000000000000L);
    const VINT big = m > R(1.4142135623730951);
    m = big ? m * R(0.5) : m;
    e = big ? e + 1L : e;
    const VREAL s = (m - R(1.0)) / (m + R(1.0));
    const VREAL s2 = s * s;
    VREAL p;
    K_LOG_POLY(p, s2);
    return R(2.0) * s * p + VREAL_OF(e) * K_LN2;
#else
    const VINT bits = as_int16(kv_max(x, (VREAL)R(1e-37)));
    VINT e = ((bits >> 23) & 0xff) - 127;
    VREAL m = as_float16((bits & 0x007fffff) | 0x3f800000);
    const VINT big = m > R(1.41421356);
    m = big ? m * R(0.5) : m;
    e = big ? e + 1 : e;
    const VREAL s = (m - R(1.0)) / (m + R(1.0));
    const VREAL s2 = s * s;
    VREAL p;
    K_LOG_POLY(p, s2);
    return R(2.0) * s * p + VREAL_OF(e) * K_LN2;
#endif
}

/* k_fresnel_dielectric lane by lane (the same formula, one division). */
KINLINE VREAL kv_fresnel_dielectric(VREAL c, REAL eta)
{
    const VREAL g = KV_SQRT(kv_max(eta * eta - R(1.0) + c * c, (VREAL)R(0.0)));
    const VREAL a = g - c, s = g + c;
    const VREAL N = c * s - R(1.0), M = c * a + R(1.0);
    return R(0.5) * a * a * (M * M + N * N) / kv_max(s * s * M * M, (VREAL)K_TINY);
}
