/* Launch kernels shared by every model. The host concatenates
 * common.h + grid.h + <model>.cl + this file; the model file defines
 *
 *   KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz,
 *                            REAL ox, REAL oy, REAL oz,
 *                            REAL hx, REAL hy, REAL hz,
 *                            __global const REAL* restrict p);
 *
 * for unit wi, wo and their unit half vector h in the fabric frame (x weft,
 * y warp, z normal) and the model's packed parameter vector p. The drivers
 * supply h: on the table grid it is known exactly (R_z(az) R_y(theta_h) z),
 * whereas normalize(wi + wo) in float32 loses all digits of h's azimuth when
 * theta_h is tiny and theta_d near 90 degrees (wi + wo nearly cancels). The same function serves fitting
 * (eval_dirs at measured directions) and tabulation (grid directions).
 * A model that also defines KESCL_GRID (grid.h) tabulates through the
 * per-cell kernels at the end of this file instead.
 */

/* f(wi, wo) at n direction pairs; wi, wo and out are (3, n): one plane per component.
 * (Rows of three, wi[3 g + k], kept PoCL from vectorising the work-item loop: every
 * model's eval_dirs ran scalar, 2.8-5.6x slower, with the same values bit for bit.) */
__kernel void eval_dirs(__global const REAL* restrict wi,
                        __global const REAL* restrict wo,
                        __global const REAL* restrict p,
                        __global REAL* restrict out,
                        const int n)
{
    const size_t g = get_global_id(0);
    const REAL ix = wi[g], iy = wi[n + g], iz = wi[2 * n + g];
    const REAL ox = wo[g], oy = wo[n + g], oz = wo[2 * n + g];
    /* h = normalize(wi + wo), scaled by its largest component first so a sum
     * near 0 (both directions grazing at the mirror) does not underflow when squared */
    const REAL sx = ix + ox, sy = iy + oy, sz = iz + oz;
    const REAL big = k_max(k_max(k_max(sx, -sx), k_max(sy, -sy)), k_max(sz, -sz));
    const REAL inv_big = R(1.0) / k_max(big, K_TINY);
    const REAL ux = sx * inv_big, uy = sy * inv_big, uz = sz * inv_big;
    const REAL hn = R(1.0) / K_SQRT(k_max(ux * ux + uy * uy + uz * uz, K_TINY));
    rgb_t f = kescl_brdf(ix, iy, iz, ox, oy, oz, ux * hn, uy * hn, uz * hn, p);
    out[g] = f.r;
    out[n + g] = f.g;
    out[2 * n + g] = f.b;
}

/* f at one grid cell: the half vector h = R_z(az) R_y(theta_h) z (exact), and
 * wi = R_z(az) R_y(theta_h) d, wo = R_z(az) R_y(theta_h) (-dx, -dy, dz) with
 * d = (sin td cos pd, sin td sin pd, cos td), whose z components ci, co the
 * host supplies in float64 (from float32 axes they lose ~1e-8 absolute to
 * cancellation, which is 1e-4 relative near grazing). */
KINLINE rgb_t grid_brdf(REAL st, REAL ct, REAL sd, REAL cd, REAL sp, REAL cp,
                        REAL sa, REAL ca, REAL ci, REAL co, __global const REAL* restrict p)
{
    const REAL dx = sd * cp, dy = sd * sp;
    const REAL ix = ct * dx + st * cd, iy = dy;
    const REAL ox = -ct * dx + st * cd, oy = -dy;
    return kescl_brdf(ca * ix - sa * iy, sa * ix + ca * iy, ci,
                      ca * ox - sa * oy, sa * ox + ca * oy, co,
                      ca * st, sa * st, ct, p);
}

/* One fabric rotation of the isotropic MERL average: for each above-horizon
 * cell (packed theta_h | theta_d << 8 | phi_d << 16 indices) add
 * weight * f(R_z(az) wi, R_z(az) wo) to acc (n, 3); the host launches once
 * per rotation az = atan2(sin_az, cos_az). Per-axis sines and cosines come from
 * the host (the grid is separable), so no trigonometry runs per cell; so do
 * the cells' cos(theta_i) and cos(theta_o), which do not depend on the
 * rotation (see grid_brdf). The body is
 * deliberately loop-free: PoCL then vectorises the work-item loop (an inner
 * loop over rotations ran 1.6x slower, scalar or SLP-vectorised only). */
__kernel void tabulate_iso(__global const uint* restrict cells,
                           __global const REAL* restrict cos_i, __global const REAL* restrict cos_o,
                           __global const REAL* restrict sin_th, __global const REAL* restrict cos_th,
                           __global const REAL* restrict sin_td, __global const REAL* restrict cos_td,
                           __global const REAL* restrict sin_pd, __global const REAL* restrict cos_pd,
                           const REAL sin_az, const REAL cos_az, const REAL weight,
                           __global const REAL* restrict p,
                           __global REAL* restrict acc)
{
    const size_t g = get_global_id(0);
    const uint c = cells[g];
    const uint ih = c & 255u, id = (c >> 8) & 255u, ip = c >> 16;
    const rgb_t f = grid_brdf(sin_th[ih], cos_th[ih], sin_td[id], cos_td[id], sin_pd[ip], cos_pd[ip],
                              sin_az, cos_az, cos_i[g], cos_o[g], p);
    acc[3 * g] += weight * f.r;
    acc[3 * g + 1] += weight * f.g;
    acc[3 * g + 2] += weight * f.b;
}

/* One theta_h slab of the anisotropic 4D table (kescl/tabulate_aniso.py):
 * dimension 0 runs over the slab's above-horizon (theta_d, phi_d) pairs
 * (packed theta_d | phi_d << 16), dimension 1 over the fabric azimuths phi_h
 * that symmetry leaves distinct. f(wi, wo) goes straight to its place in the
 * (n_k, n_td, n_pd, 3) block out, which the host zeroes first (cells below the
 * horizon hold 0). The host pads the pair list to a multiple of the vector
 * width by repeating its last pair, which only rewrites that cell's value.
 * Per-axis sines and cosines come from the host, and so do each pair's
 * cos(theta_i), cos(theta_o) in float64 (see grid_brdf); h is passed exactly.
 * Loop-free and call-free so PoCL vectorises dimension 0. */
__kernel void tabulate_aniso(__global const uint* restrict pairs,
                             __global const REAL* restrict cos_i, __global const REAL* restrict cos_o,
                             const REAL sin_th, const REAL cos_th,
                             __global const REAL* restrict sin_ph, __global const REAL* restrict cos_ph,
                             __global const REAL* restrict sin_td, __global const REAL* restrict cos_td,
                             __global const REAL* restrict sin_pd, __global const REAL* restrict cos_pd,
                             const uint n_td, const uint n_pd,
                             __global const REAL* restrict p,
                             __global REAL* restrict out)
{
    const size_t g = get_global_id(0), k = get_global_id(1);
    const uint c = pairs[g];
    const uint id = c & 65535u, ip = c >> 16;
    const size_t o = 3 * ((k * n_td + id) * n_pd + ip);
    const rgb_t f = grid_brdf(sin_th, cos_th, sin_td[id], cos_td[id], sin_pd[ip], cos_pd[ip],
                              sin_ph[k], cos_ph[k], cos_i[g], cos_o[g], p);
    out[o] = f.r;
    out[o + 1] = f.g;
    out[o + 2] = f.b;
}

/* KESCL_NO_GRID (a host define) keeps a grid model on the scalar kernels above:
 * how the tests hold the fallback to the grid path. */
#if defined(KESCL_GRID) && !defined(KESCL_NO_GRID)
/* The per-cell interface (grid.h): GRID_VW cells per work-item. The host lays
 * the cells' rotation-invariant geometry out as 13 planes of n_pad values
 * (grid_in_t's fields in order; computed in float64, then rounded),
 * n_pad a multiple of GRID_VW, the padding repeating the last cell. */
KINLINE grid_in_t grid_load(__global const REAL* restrict geom, size_t n_pad, size_t g)
{
    __global const VREAL* v = (__global const VREAL*)(geom + g);
    const size_t s = n_pad / GRID_VW;
    grid_in_t in = { v[0], v[s], v[2 * s], v[3 * s], v[4 * s], v[5 * s], v[6 * s], v[7 * s],
                     v[8 * s], v[9 * s], v[10 * s], v[11 * s], v[12 * s] };
    return in;
}

typedef VREAL __attribute__((aligned(sizeof(REAL)))) vreal_unaligned;  /* cells are 3 REALs apart */

/* Store lane values of f at out[3 d] for the lanes' destinations d; nonzero when a lane
 * holds a NaN, an infinity or a negative value. Cells come in table order and their
 * mirrors in reverse, so the destinations of a work-item mostly run consecutively one
 * way or the other: then RGB is interleaved in registers and written as three vectors
 * (scattered lane stores cost most of a table's time); else lane by lane. */
KINLINE uint grid_store(__global REAL* restrict out, __global const uint* restrict dest, size_t g,
                        size_t base, vrgb_t f)
{
    __attribute__((aligned(sizeof(VREAL)))) REAL r[GRID_VW], gr[GRID_VW], b[GRID_VW];
    *(VREAL*)r = f.r;
    *(VREAL*)gr = f.g;
    *(VREAL*)b = f.b;
    const uint16 d = *(__global const uint16*)(dest + g);
    const int up = grid_run(as_int16(d), 1), down = up ? 0 : grid_run(as_int16(d), -1);
    if (up || down) {
        __attribute__((aligned(sizeof(VREAL)))) REAL rgb[3 * GRID_VW];
        for (int l = 0; l < GRID_VW; l++) {
            const int q = 3 * (up ? l : GRID_VW - 1 - l);
            rgb[q] = r[l]; rgb[q + 1] = gr[l]; rgb[q + 2] = b[l];
        }
        __global vreal_unaligned* o = (__global vreal_unaligned*)(out + 3 * (base + (up ? d.s0 : d.sf)));
        o[0] = *(VREAL*)rgb;
        o[1] = *(VREAL*)(rgb + GRID_VW);
        o[2] = *(VREAL*)(rgb + 2 * GRID_VW);
    } else {
        for (int l = 0; l < GRID_VW; l++) {
            const size_t o = 3 * (base + dest[g + l]);
            out[o] = r[l];
            out[o + 1] = gr[l];
            out[o + 2] = b[l];
        }
    }
    /* false for NaN: the comparisons catch NaN, infinity and negatives at once */
    const VINT ok = (f.r >= R(0.0)) & (f.r < K_HUGE) & (f.g >= R(0.0)) & (f.g < K_HUGE)
                    & (f.b >= R(0.0)) & (f.b < K_HUGE);
    const int16 m = convert_int16(ok);
    const int8 m8 = m.lo & m.hi;
    const int4 m4 = m8.lo & m8.hi;
    const int2 m2 = m4.lo & m4.hi;
    return !(m2.s0 & m2.s1);
}

/* The isotropic MERL average in one launch: each work-item takes GRID_VW
 * cells, computes their invariants once, loops over all n_az rotations
 * (rot + r * rot_stride: the model's per-rotation values, Model.grid_rotation_values)
 * summing the model's terms in registers (in blocks of
 * `block` rotations, so float32 rounding grows as 2 sqrt(n_az), not n_az),
 * and writes RGB straight into the full table (n_th, n_td, n_pd, 3) at dest
 * and, when the phi_d axis is folded, at its mirror dest2 (else dest2 = dest).
 * Cells below the horizon are never written: the host zeroes the table once.
 * Any non-finite or negative value sets *bad (no atomics: every writer writes 1),
 * so the host need not scan the table. */
__kernel void tabulate_iso_grid(__global const REAL* restrict geom, const uint n_pad,
                                __global const uint* restrict dest, __global const uint* restrict dest2,
                                __global const REAL* restrict rot, const uint rot_stride,
                                const uint n_az, const uint block,
                                __global const REAL* restrict p, __global REAL* restrict out,
                                __global uint* restrict bad)
{
    const size_t g = get_global_id(0) * GRID_VW;
    const grid_in_t in = grid_load(geom, n_pad, g);
    const grid_cell_t cell = grid_cell(&in, p);
    VREAL sum[GRID_TERMS], part[GRID_TERMS], t[GRID_TERMS];
    for (int m = 0; m < GRID_TERMS; m++) sum[m] = (VREAL)R(0.0);
    for (uint r0 = 0; r0 < n_az; r0 += block) {
        const uint r1 = r0 + block < n_az ? r0 + block : n_az;
        for (int m = 0; m < GRID_TERMS; m++) part[m] = (VREAL)R(0.0);
        for (uint r = r0; r < r1; r++) {
            grid_terms(t, &cell, rot + r * rot_stride, p);
            for (int m = 0; m < GRID_TERMS; m++) part[m] += t[m];
        }
        for (int m = 0; m < GRID_TERMS; m++) sum[m] += part[m];
    }
    const REAL w = R(1.0) / (REAL)n_az;
    for (int m = 0; m < GRID_TERMS; m++) sum[m] *= w;
    const vrgb_t f = grid_value(sum, &cell, p);
    if (grid_store(out, dest, g, 0, f)) *bad = 1u;
    grid_store(out, dest2, g, 0, f);
}

/* One theta_h slab of the anisotropic table: GRID_VW (theta_d, phi_d) pairs
 * per work-item, their invariants once, then every computed phi_h bin k (its
 * rotation values at rot + k * rot_stride) written to out[k][dest] ((n_k, n_td * n_pd, 3) block) and,
 * when `mirror`, also to out[n_k + k][dest + n_pad]: the host puts each pair's
 * mirror destination (phi_d reversed) there, so the bins that mirror symmetry
 * fills need no copy on the host. */
__kernel void tabulate_aniso_grid(__global const REAL* restrict geom, const uint n_pad,
                                  __global const uint* restrict dest,
                                  __global const REAL* restrict rot, const uint rot_stride,
                                  const uint n_k, const uint slab_cells, const uint mirror,
                                  __global const REAL* restrict p, __global REAL* restrict out)
{
    const size_t g = get_global_id(0) * GRID_VW;
    const grid_in_t in = grid_load(geom, n_pad, g);
    const grid_cell_t cell = grid_cell(&in, p);
    VREAL t[GRID_TERMS];
    for (uint k = 0; k < n_k; k++) {
        grid_terms(t, &cell, rot + k * rot_stride, p);
        const vrgb_t f = grid_value(t, &cell, p);
        grid_store(out, dest, g, (size_t)k * slab_cells, f);
        if (mirror) grid_store(out, dest + n_pad, g, (size_t)(n_k + k) * slab_cells, f);
    }
}
#endif
