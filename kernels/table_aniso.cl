/* An anisotropic 4D table (MoonRay's layout, formats/merl-aniso.md) as a
 * BRDF: kescl_brdf is MoonRay's piecewise-constant getBsdf with its index maps
 * (reference: kescl/io/aniso.py lookup). Needs table_angles.h.
 *
 * p: [0..3] n_theta_h, n_phi_h, n_theta_d, n_phi_d, [4] the phi_d span (pi
 * for a reciprocal table, 2 pi otherwise), then from p[8] RGB triples (1/sr)
 * in C order theta_h, phi_h, theta_d, phi_d (phi_d fastest). Index maps, with
 * MoonRay's shrink eps = 1e-3: i = int(sqrt(theta_h / (pi/2)) (n - eps)),
 * k = int(phi_h / 2 pi (n - eps)), j = int(theta_d / (pi/2) (n - eps)),
 * m = int(phi_d / span (n - eps)), phi_h and phi_d made positive first.
 * A half vector below h_z = FLT_EPSILON reads 0, as in MoonRay (its other black
 * case, |wi + wo|^2 <= 1e-6, needs wi and wo opposite and grazing: not checked here).
 */
#define ANISO_NODE0 8
#define ANISO_EPS R(1e-3)

KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL n_th = p[0], n_ph = p[1], n_td = p[2], n_pd = p[3], span = p[4];
    const half_diff_t a = k_half_diff(ix, iy, iz, hx, hy, hz);
    const REAL phi_h = k_atan2_positive(hy, hx);
    REAL phi_d = k_atan2_positive(a.dy, a.dx);
    phi_d = phi_d >= span ? phi_d - span : phi_d;   /* reciprocal: phi_d < 0 -> phi_d + pi */
    const REAL ui = K_SQRT(a.theta_h * (R(2.0) * K_INV_PI)) * (n_th - ANISO_EPS);
    const REAL uk = phi_h * (R(0.5) * K_INV_PI) * (n_ph - ANISO_EPS);
    const REAL uj = a.theta_d * (R(2.0) * K_INV_PI) * (n_td - ANISO_EPS);
    const REAL um = phi_d / span * (n_pd - ANISO_EPS);
    const uint i = (uint)k_clamp(ui, R(0.0), n_th - R(1.0));
    const uint k = (uint)k_clamp(uk, R(0.0), n_ph - R(1.0));
    const uint j = (uint)k_clamp(uj, R(0.0), n_td - R(1.0));
    const uint m = (uint)k_clamp(um, R(0.0), n_pd - R(1.0));
    const uint cell = ANISO_NODE0 + 3u * (m + (uint)n_pd * (j + (uint)n_td * (k + (uint)n_ph * i)));
    const REAL usable = hz >= R(1.1920929e-7) ? R(1.0) : R(0.0);   /* FLT_EPSILON */
    rgb_t f = { usable * p[cell], usable * p[cell + 1], usable * p[cell + 2] };
    return f;
}
