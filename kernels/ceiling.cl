/* Micro-kernels for the machine's arithmetic ceiling (kescl/bench_ceiling.py):
 * GRID_VW lanes per work-item in 8 independent dependency chains (named
 * variables: a private array and a loop over it stay in memory under PoCL),
 * so that throughput, not latency, limits; n iterations. Built after
 * common.h and grid.h (float32). out keeps the results live. */
#define CEILING_KERNEL(name, OP)                                                     \
__kernel void name(const uint n, const float b, const float c, __global VREAL* restrict out) \
{                                                                                    \
    const VREAL g = (VREAL)(REAL)get_global_id(0) * R(1e-6) + R(1.0);                \
    VREAL a0 = g, a1 = g + R(0.1), a2 = g + R(0.2), a3 = g + R(0.3);                 \
    VREAL a4 = g + R(0.4), a5 = g + R(0.5), a6 = g + R(0.6), a7 = g + R(0.7);         \
    for (uint r = 0; r < n; r++) {                                                   \
        a0 = OP(a0); a1 = OP(a1); a2 = OP(a2); a3 = OP(a3);                          \
        a4 = OP(a4); a5 = OP(a5); a6 = OP(a6); a7 = OP(a7);                          \
    }                                                                                \
    out[get_global_id(0)] = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7));       \
}

#define OP_FMA(x) ((x) * b + c)             /* one fused multiply-add per lane */
#define OP_SQRT(x) KV_SQRT((x) + c)         /* one square root (and an add) per lane */
#define OP_DIV(x) (b / ((x) + c))           /* one division (and an add) per lane */
CEILING_KERNEL(ceiling_fma, OP_FMA)
CEILING_KERNEL(ceiling_sqrt, OP_SQRT)
CEILING_KERNEL(ceiling_div, OP_DIV)
