/* An anisotropic 4D table (MoonRay's layout, formats/merl-aniso.md) as a
 * BRDF: kescl_brdf is MoonRay's getBsdf with its index maps, constant or
 * quadrilinear (reference: kescl/io/aniso.py lookup). Needs table_angles.h.
 *
 * p: [0..3] n_theta_h, n_phi_h, n_theta_d, n_phi_d, [4] the phi_d span (pi
 * for a reciprocal table, 2 pi otherwise), [5] 1 for the quadrilinear lookup
 * (a lower-edge table), 0 for the constant one (a centre table), then from
 * p[8] RGB triples (1/sr) in C order theta_h, phi_h, theta_d, phi_d (phi_d
 * fastest). Index maps, with MoonRay's shrink eps = 1e-3:
 * u_th = sqrt(theta_h / (pi/2)) (n - eps), u_ph = phi_h / 2 pi (n - eps),
 * u_td = theta_d / (pi/2) (n - eps), u_pd = phi_d / span (n - eps), phi_h and
 * phi_d made positive first; constant reads bin int(u), quadrilinear blends
 * int(u) and the next bin by u - int(u) on every axis, the next theta bins
 * clamped to the last, the next phi bins wrapping to 0.
 * A half vector below h_z = FLT_EPSILON reads 0, as in MoonRay (its other black
 * case, |wi + wo|^2 <= 1e-6, needs wi and wo opposite and grazing: not checked here).
 */
#define ANISO_NODE0 8
#define ANISO_EPS R(1e-3)

KINLINE uint aniso_cell(uint i, uint k, uint j, uint m, uint n_ph, uint n_td, uint n_pd)
{
    return ANISO_NODE0 + 3u * (m + n_pd * (j + n_td * (k + n_ph * i)));
}

KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL n_th = p[0], n_ph = p[1], n_td = p[2], n_pd = p[3], span = p[4];
    const half_diff_t a = k_half_diff(ix, iy, iz, hx, hy, hz);
    const REAL phi_h = k_atan2_positive(hy, hx);
    REAL phi_d = k_atan2_positive(a.dy, a.dx);
    phi_d = phi_d >= span ? phi_d - span : phi_d;   /* reciprocal: phi_d < 0 -> phi_d + pi */
    const REAL ui = k_clamp(K_SQRT(a.theta_h * (R(2.0) * K_INV_PI)) * (n_th - ANISO_EPS), R(0.0), n_th - ANISO_EPS);
    const REAL uk = k_clamp(phi_h * (R(0.5) * K_INV_PI) * (n_ph - ANISO_EPS), R(0.0), n_ph - ANISO_EPS);
    const REAL uj = k_clamp(a.theta_d * (R(2.0) * K_INV_PI) * (n_td - ANISO_EPS), R(0.0), n_td - ANISO_EPS);
    const REAL um = k_clamp(phi_d / span * (n_pd - ANISO_EPS), R(0.0), n_pd - ANISO_EPS);
    const uint Nph = (uint)n_ph, Ntd = (uint)n_td, Npd = (uint)n_pd;
    const uint i = (uint)ui, k = (uint)uk, j = (uint)uj, m = (uint)um;
    const REAL usable = hz >= R(1.1920929e-7) ? R(1.0) : R(0.0);   /* FLT_EPSILON */
    if (p[5] == R(0.0)) {
        const uint cell = aniso_cell(i, k, j, m, Nph, Ntd, Npd);
        rgb_t f = { usable * p[cell], usable * p[cell + 1], usable * p[cell + 2] };
        return f;
    }
    const uint ii[2] = { i, min(i + 1u, (uint)n_th - 1u) }, kk[2] = { k, k + 1u == Nph ? 0u : k + 1u };
    const uint jj[2] = { j, min(j + 1u, Ntd - 1u) },        mm[2] = { m, m + 1u == Npd ? 0u : m + 1u };
    const REAL fi = ui - (REAL)i, fk = uk - (REAL)k, fj = uj - (REAL)j, fm = um - (REAL)m;
    const REAL wi_[2] = { R(1.0) - fi, fi }, wk[2] = { R(1.0) - fk, fk };
    const REAL wj[2] = { R(1.0) - fj, fj }, wm[2] = { R(1.0) - fm, fm };
    rgb_t f = { R(0.0), R(0.0), R(0.0) };
    for (int a0 = 0; a0 < 2; ++a0)
        for (int a1 = 0; a1 < 2; ++a1)
            for (int a2 = 0; a2 < 2; ++a2)
                for (int a3 = 0; a3 < 2; ++a3) {
                    const REAL w = usable * wi_[a0] * wk[a1] * wj[a2] * wm[a3];
                    const uint cell = aniso_cell(ii[a0], kk[a1], jj[a2], mm[a3], Nph, Ntd, Npd);
                    f.r += w * p[cell];
                    f.g += w * p[cell + 1];
                    f.b += w * p[cell + 2];
                }
    return f;
}
