/* A MERL isotropic table as a BRDF: kescl_brdf looks up the nearest bin with
 * the canonical reader's index maps (kescl/geometry.py; reference:
 * MerlTableBRDF in kescl/render/sources.py over kescl/geometry.merl_flat_index), so
 * a table renders exactly as BRDFRead.cpp samples it. Needs table_angles.h.
 *
 * p: the 90 x 90 x 180 table as RGB triples (1/sr) in the reader's flat
 * order (phi_d fastest, then theta_d, then theta_h); cells below the horizon
 * hold 0 (the render pass masks the horizon itself).
 */
#define MERL_TH 90
#define MERL_TD 90
#define MERL_PD 180

KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const half_diff_t a = k_half_diff(ix, iy, iz, hx, hy, hz);
    /* phi_d folded to [0, pi] by reciprocity: (dx, dy) -> (-dx, -dy) when dy < 0. */
    const REAL phi_d = a.dy < R(0.0) ? k_atan2_upper(-a.dy, -a.dx) : k_atan2_upper(a.dy, a.dx);
    /* The reader's maps: theta_h index floor(sqrt(theta_h / (pi/2) * 90 * 90)), the others linear. */
    const REAL deg = a.theta_h * (R(2.0) * K_INV_PI) * (REAL)MERL_TH;
    const int jh = (int)k_clamp(K_SQRT(deg * (REAL)MERL_TH), R(0.0), (REAL)(MERL_TH - 1));
    const int jd = (int)k_clamp(a.theta_d * (R(2.0) * K_INV_PI) * (REAL)MERL_TD, R(0.0), (REAL)(MERL_TD - 1));
    const int jp = (int)k_clamp(phi_d * K_INV_PI * (REAL)MERL_PD, R(0.0), (REAL)(MERL_PD - 1));
    const int cell = 3 * (jp + MERL_PD * (jd + MERL_TD * jh));
    rgb_t f = { p[cell], p[cell + 1], p[cell + 2] };
    return f;
}
