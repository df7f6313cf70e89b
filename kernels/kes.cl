/* The seed's extended-KES BRDF, eq. (6): f = rho_d/pi + rho_s rho_kes / (cos i cos o),
 * rho_kes = rho(theta_h, phi_h) cos(2 theta_h) / 2. Reference: kescl/models/kes.py. */
KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL up = (iz > R(0.0) && oz > R(0.0)) ? R(1.0) : R(0.0);
    const REAL cos2h = k_max(R(2.0) * hz * hz - R(1.0), R(0.0));
    const REAL cc = k_max(iz * oz, p[13]);
    const REAL s = up * kes_rho(hx, hy, hz, p) * R(0.5) * cos2h / cc;
    const REAL d = up * K_INV_PI;
    rgb_t f = { d * p[4] + s * p[7], d * p[5] + s * p[8], d * p[6] + s * p[9] };
    return f;
}

/* The per-cell table interface (grid.h): only the orientation weights (and the
 * leaf's |sin 4 psi|^c, both from the host) depend on the rotation; the curves, cos 2 theta_h (as
 * (ct - st)(ct + st), no cancellation at 45 degrees) and the floored cosine
 * product are per cell. */
#define KESCL_GRID 1
#define GRID_TERMS 1

typedef struct { kes_grid_t d; VREAL scale; } grid_cell_t;

KINLINE grid_cell_t grid_cell(const grid_in_t* in, __global const REAL* restrict p)
{
    grid_cell_t c;
    c.d = kes_grid_cell(in, p);
    const VREAL cos2h = kv_max((in->ct - in->st) * (in->ct + in->st), (VREAL)R(0.0));
    c.scale = R(0.5) * cos2h / kv_max(in->ci * in->co, (VREAL)p[13]);
    return c;
}

KINLINE void grid_terms(VREAL* t, const grid_cell_t* c, __global const REAL* restrict u,
                        __global const REAL* restrict p)
{
    t[0] = kes_grid_leaf(&c->d, u, kv_rcp_pos(kes_grid_inv(&c->d, u)));
}

KINLINE vrgb_t grid_value(const VREAL* mean, const grid_cell_t* c, __global const REAL* restrict p)
{
    return kes_grid_rgb(c->scale * mean[0], p);
}
