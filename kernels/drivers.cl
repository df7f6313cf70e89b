/* Launch kernels shared by every model. The host concatenates
 * common.h + <model>.cl + this file; the model file defines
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
 */

/* f(wi, wo) at n direction pairs; wi, wo and out are (n, 3) row-major. */
__kernel void eval_dirs(__global const REAL* restrict wi,
                        __global const REAL* restrict wo,
                        __global const REAL* restrict p,
                        __global REAL* restrict out)
{
    const size_t g = get_global_id(0);
    const REAL ix = wi[3 * g], iy = wi[3 * g + 1], iz = wi[3 * g + 2];
    const REAL ox = wo[3 * g], oy = wo[3 * g + 1], oz = wo[3 * g + 2];
    /* h = normalize(wi + wo), scaled by its largest component first so a sum
     * near 0 (both directions grazing at the mirror) does not underflow when squared */
    const REAL sx = ix + ox, sy = iy + oy, sz = iz + oz;
    const REAL big = k_max(k_max(k_max(sx, -sx), k_max(sy, -sy)), k_max(sz, -sz));
    const REAL inv_big = R(1.0) / k_max(big, K_TINY);
    const REAL ux = sx * inv_big, uy = sy * inv_big, uz = sz * inv_big;
    const REAL hn = R(1.0) / K_SQRT(k_max(ux * ux + uy * uy + uz * uz, K_TINY));
    rgb_t f = kescl_brdf(ix, iy, iz, ox, oy, oz, ux * hn, uy * hn, uz * hn, p);
    out[3 * g] = f.r;
    out[3 * g + 1] = f.g;
    out[3 * g + 2] = f.b;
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
