/* kescl kernel prelude: precision selection and call-free math.
 *
 * The host prepends "#define KESCL_DOUBLE 1" for float64 programs (fitting,
 * tests) and nothing for float32 (tables). PoCL 3.0 does not inline its math
 * builtins and one call in the work-item loop keeps the loop scalar, so every
 * transcendental here is a polynomial with a tested error bound
 * (tests/test_kernel_math.py) and sqrt is the compiler builtin.
 */
/* Every helper must inline: a call left in the work-item loop blocks vectorisation. */
#define KINLINE static inline __attribute__((always_inline))

#ifdef KESCL_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double REAL;
#define R(x) ((REAL)(x))
#define K_SQRT(x) __builtin_sqrt(x)
#define K_TINY R(1e-300)
#else
typedef float REAL;
#define R(x) ((REAL)(x##f))
#define K_SQRT(x) __builtin_sqrtf(x)
#define K_TINY R(1e-30)
#endif

#define K_PI R(3.14159265358979323846)
#define K_INV_PI R(0.31830988618379067154)
#define K_LN2 R(0.69314718055994530942)
#define K_LOG2E R(1.44269504088896340736)

KINLINE REAL k_max(REAL a, REAL b) { return a > b ? a : b; }
KINLINE REAL k_min(REAL a, REAL b) { return a < b ? a : b; }
KINLINE REAL k_clamp(REAL x, REAL lo, REAL hi) { return k_min(k_max(x, lo), hi); }

/* The polynomial chains of k_exp and k_log, written once for the scalar helpers
 * here and their vector twins in grid.h (kv_exp, kv_log): p, x of type REAL or
 * VREAL (a scalar assigned to a vector fills every lane). */
#ifdef KESCL_DOUBLE
#define K_EXP_POLY(p, x) \
    p = R(1.0) / R(479001600.0); \
    p = p * (x) + R(1.0) / R(39916800.0); \
    p = p * (x) + R(1.0) / R(3628800.0); \
    p = p * (x) + R(1.0) / R(362880.0); \
    p = p * (x) + R(1.0) / R(40320.0); \
    p = p * (x) + R(1.0) / R(5040.0); \
    p = p * (x) + R(1.0) / R(720.0); \
    p = p * (x) + R(1.0) / R(120.0); \
    p = p * (x) + R(1.0) / R(24.0); \
    p = p * (x) + R(1.0) / R(6.0); \
    p = p * (x) + R(0.5); \
    p = p * (x) + R(1.0); \
    p = p * (x) + R(1.0)
#define K_LOG_POLY(p, x) \
    p = R(1.0) / R(21.0); \
    p = p * (x) + R(1.0) / R(19.0); \
    p = p * (x) + R(1.0) / R(17.0); \
    p = p * (x) + R(1.0) / R(15.0); \
    p = p * (x) + R(1.0) / R(13.0); \
    p = p * (x) + R(1.0) / R(11.0); \
    p = p * (x) + R(1.0) / R(9.0); \
    p = p * (x) + R(1.0) / R(7.0); \
    p = p * (x) + R(1.0) / R(5.0); \
    p = p * (x) + R(1.0) / R(3.0); \
    p = p * (x) + R(1.0)
#else
#define K_EXP_POLY(p, x) \
    p = R(1.0) / R(5040.0); \
    p = p * (x) + R(1.0) / R(720.0); \
    p = p * (x) + R(1.0) / R(120.0); \
    p = p * (x) + R(1.0) / R(24.0); \
    p = p * (x) + R(1.0) / R(6.0); \
    p = p * (x) + R(0.5); \
    p = p * (x) + R(1.0); \
    p = p * (x) + R(1.0)
#define K_LOG_POLY(p, x) \
    p = R(1.0) / R(9.0); \
    p = p * (x) + R(1.0) / R(7.0); \
    p = p * (x) + R(1.0) / R(5.0); \
    p = p * (x) + R(1.0) / R(3.0); \
    p = p * (x) + R(1.0)
#endif

/* exp(x), x clamped to [-700, 700] (double) / [-87, 88] (float).
 * x = n ln2 + r, |r| <= ln2/2, e^r by Taylor-Horner (degree 12 / 7):
 * relative error <= 7e-16 + 4e-17 |x| (double), <= 1e-7 + 4e-9 |x| (float),
 * e.g. 3e-15 / 2.8e-7 at x = -80. The |x| term is the rounding of the single
 * ln2 constant in the reduction (a two-constant Cody-Waite split would remove
 * it). */
KINLINE REAL k_exp(REAL x)
{
#ifdef KESCL_DOUBLE
    REAL xc = k_clamp(x, R(-700.0), R(700.0));
#else
    REAL xc = k_clamp(x, R(-87.0), R(88.0));
#endif
    REAL t = xc * K_LOG2E;
    int n = (int)(t + (t >= R(0.0) ? R(0.5) : R(-0.5)));
    REAL r = xc - (REAL)n * K_LN2;
    REAL p;
    K_EXP_POLY(p, r);
#ifdef KESCL_DOUBLE
    REAL scale = as_double(((long)(n + 1023)) << 52);
#else
    REAL scale = as_float((n + 127) << 23);
#endif
    return p * scale;
}

/* log(x) for finite x > 0 (x <= 0 gives a large negative number, never NaN):
 * x = 2^e m, m in [sqrt(1/2), sqrt(2)), log m = 2 atanh(s), s = (m-1)/(m+1),
 * |s| <= 0.1716, odd series to s^21 (double) / s^9 (float): absolute error
 * <= 4e-16 (double) / 1.5e-7 (float) times max(1, |log x|). */
KINLINE REAL k_log(REAL x)
{
#ifdef KESCL_DOUBLE
    REAL xs = k_max(x, R(1e-300));
    long bits = as_long(xs);
    long e = ((bits >> 52) & 0x7ffL) - 1023L;
    REAL m = as_double((bits & 0x000fffffffffffffL) | 0x3ff0000000000000L);
    int big = m > R(1.4142135623730951);
    m = big ? m * R(0.5) : m;
    e = big ? e + 1L : e;
    REAL s = (m - R(1.0)) / (m + R(1.0));
    REAL s2 = s * s;
    REAL p;
    K_LOG_POLY(p, s2);
    return R(2.0) * s * p + (REAL)e * K_LN2;
#else
    REAL xs = k_max(x, R(1e-37));
    int bits = as_int(xs);
    int e = ((bits >> 23) & 0xff) - 127;
    REAL m = as_float((bits & 0x007fffff) | 0x3f800000);
    int big = m > R(1.41421356);
    m = big ? m * R(0.5) : m;
    e = big ? e + 1 : e;
    REAL s = (m - R(1.0)) / (m + R(1.0));
    REAL s2 = s * s;
    REAL p;
    K_LOG_POLY(p, s2);
    return R(2.0) * s * p + (REAL)e * K_LN2;
#endif
}

/* x^y for x >= 0 (0^y = 0 for y > 0, 1 for y == 0): relative error
 * <= 5e-16 (double) / 2.5e-7 (float) times (1 + |y ln x|), the condition number. */
KINLINE REAL k_pow(REAL x, REAL y)
{
    REAL v = k_exp(y * k_log(x));
    return x > R(0.0) ? v : (y == R(0.0) ? R(1.0) : R(0.0));
}

/* atan(x) for x in [0, 1].
 * double: two angle reductions (pi/4 about 1, pi/8 about tan(pi/8)) leave
 * |u| <= tan(pi/16) = 0.199, then the odd Taylor series to u^25: absolute
 * error <= 3e-16. float: x P(x^2) with P the degree-8 Chebyshev fit of
 * atan(x)/x in x^2 on [0, 1] (no division): the fit is good to 1.2e-8, but
 * evaluated in float32 the absolute error is <= 1.5e-7 (1.7 ulp near x = 1). */
KINLINE REAL k_atan01(REAL x)
{
#ifdef KESCL_DOUBLE
    const REAL t8 = R(0.41421356237309504880);  /* tan(pi/8) */
    int hi = x > t8;
    REAL u = hi ? (x - R(1.0)) / (x + R(1.0)) : x;   /* u in (-0.414, 0.414] */
    REAL base = hi ? K_PI * R(0.25) : R(0.0);
    REAL a = u < R(0.0) ? -u : u;
    REAL sgn = u < R(0.0) ? R(-1.0) : R(1.0);
    const REAL t16 = R(0.19891236737965800691);  /* tan(pi/16) */
    int hi2 = a > t16;
    REAL v = hi2 ? (a - t8) / (R(1.0) + a * t8) : a;
    REAL base2 = hi2 ? K_PI * R(0.125) : R(0.0);
    REAL v2 = v * v;
    REAL p = R(1.0) / R(25.0);
    p = -p * v2 + R(1.0) / R(23.0);
    p = -p * v2 + R(1.0) / R(21.0);
    p = -p * v2 + R(1.0) / R(19.0);
    p = -p * v2 + R(1.0) / R(17.0);
    p = -p * v2 + R(1.0) / R(15.0);
    p = -p * v2 + R(1.0) / R(13.0);
    p = -p * v2 + R(1.0) / R(11.0);
    p = -p * v2 + R(1.0) / R(9.0);
    p = -p * v2 + R(1.0) / R(7.0);
    p = -p * v2 + R(1.0) / R(5.0);
    p = -p * v2 + R(1.0) / R(3.0);
    p = -p * v2 + R(1.0);
    return base + sgn * (base2 + v * p);
#else
    const REAL s = x * x;
    REAL p = R(2.8340989826e-03);
    p = p * s + R(-1.6005224994e-02);
    p = p * s + R(4.2588030223e-02);
    p = p * s + R(-7.4954923508e-02);
    p = p * s + R(1.0636782951e-01);
    p = p * s + R(-1.4202580382e-01);
    p = p * s + R(1.9992485342e-01);
    p = p * s + R(-3.3333066920e-01);
    p = p * s + R(9.9999998427e-01);
    return x * p;
#endif
}

/* Angle (radians, [0, pi/2]) of a unit vector's z component from its
 * in-plane length r = sqrt(x^2 + y^2) and z >= 0: 2 atan(r / (1 + z)).
 * Absolute error <= 6e-16 (double) / 3.5e-7 (float). */
KINLINE REAL k_polar_angle(REAL r, REAL z)
{
    return R(2.0) * k_atan01(k_clamp(r / (R(1.0) + z), R(0.0), R(1.0)));
}

/* Unpolarised dielectric Fresnel reflectance for relative index eta > 1 at
 * cos(angle) c in [0, 1]: exact formula, sqrt only. Within 2e-15 (double) /
 * 7e-7 (float) of kescl.models.base.fresnel_dielectric for eta in [1.01, 3];
 * relative error up to 1e-13 / 2e-5 as eta -> 1, where g - c cancels. */
KINLINE REAL k_fresnel_dielectric(REAL c, REAL eta)
{
    /* F = 1/2 ((g-c)/(g+c))^2 (1 + (N/M)^2), N = c(g+c) - 1, M = c(g-c) + 1,
     * written with one division (divisions dominate the vector cost). */
    REAL g = K_SQRT(k_max(eta * eta - R(1.0) + c * c, R(0.0)));
    REAL a = g - c, s = g + c;
    REAL N = c * s - R(1.0), M = c * a + R(1.0);
    return R(0.5) * a * a * (M * M + N * N) / k_max(s * s * M * M, K_TINY);
}

/* The result every model function fills: linear RGB BRDF in 1/sr. */
typedef struct { REAL r, g, b; } rgb_t;
