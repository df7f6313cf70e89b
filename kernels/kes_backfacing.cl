/* The Smith table B(w) = sum over the rule of max(-w.m, 0) rho(m) weight (kescl/models/kes.py
 * backfacing_area; its float64 NumPy twin is kes.py backfacing_area_reference), by prefix sums
 * over psi. For rule row r (theta_r) and table direction w, -w.m = A cos(psi - phi_w - pi)
 * - cos theta_w cos theta_r with A = sin theta_w sin theta_r, so the facets facing away from w
 * are one arc of psi around phi_w + pi: its sum is ax S_cos + ay S_sin + az S_1, with S the
 * arc's sums of weight, weight cos psi and weight sin psi, each a difference of two prefix
 * sums. The arcs (first and end index per (r, w)) depend on the theta_h rows and the table
 * alone and are found once on the host; only the weights change with the four-leaf
 * parameters. Cost per table: R x P for the prefix sums, R x W for the arcs (the direct sum
 * is R x P x W). */

/* Work-item r: the row's prefix sums Q[k][i] = sum over psi_j, j < i, of mass (1 + g h_j)
 * f_k(psi_j), f = 1, cos, sin; h = |sin 4 psi|^c, the four-leaf factor, the same for every row
 * (g = a g(theta_r) is 0 for a leafless table). Q is (R, 3, P + 1). The loop carries its sums,
 * so it runs scalar per work-item: each row's reads and writes are kept contiguous (a (P, R)
 * layout, adjacent work-items adjacent, measured 5x slower: nothing vectorises across them). */
__kernel void kes_backfacing_prefix(__global const REAL* restrict mass,   /* (R, P) */
                                    __global const REAL* restrict cp,     /* (P,) cos psi */
                                    __global const REAL* restrict sp,     /* (P,) sin psi */
                                    __global const REAL* restrict h,      /* (P,) |sin 4 psi|^c */
                                    __global const REAL* restrict g,      /* (R,) a g(theta_r) */
                                    const int P,
                                    __global REAL* restrict q)
{
    const int r = get_global_id(0);
    const REAL gr = g[r];
    __global const REAL* restrict m = mass + (size_t)r * P;
    __global REAL* restrict q1 = q + (size_t)r * 3 * (P + 1);
    __global REAL* restrict qc = q1 + (P + 1);
    __global REAL* restrict qs = qc + (P + 1);
    REAL s1 = R(0.0), sc = R(0.0), ss = R(0.0);
    q1[0] = qc[0] = qs[0] = R(0.0);
    for (int i = 0; i < P; i++) {
        const REAL v = m[i] * (R(1.0) + gr * h[i]);
        s1 += v;
        sc += v * cp[i];
        ss += v * sp[i];
        q1[i + 1] = s1;
        qc[i + 1] = sc;
        qs[i + 1] = ss;
    }
}

/* Work-item w: B[w] = sum over rows of the arc sums. arcs[r, w] = (first, end): the facets
 * facing away are psi indices first .. end - 1, wrapping past P when end < first (an arc spans
 * at most half a turn, so it never holds every point); first == end: none. A work-group is one
 * table row (one theta_w, every phi_w); a facet at theta_r faces away from a direction at
 * theta_w only if theta_r + theta_w > 90 degrees, so the rows before start[group] hold no arc
 * for any of its work-items and are skipped (a bound shared by the group keeps its work-item
 * loop vectorised: 40 % of the table's time on the satin preset, the same sums). */
__kernel void kes_backfacing_table(__global const REAL* restrict dirs,   /* (W, 3) */
                                   __global const REAL* restrict trig,   /* (R, 2): sin, cos theta_r */
                                   __global const int* restrict arcs,    /* (R, W, 2) */
                                   __global const REAL* restrict q,      /* (R, 3, P + 1) */
                                   const int R_, const int P,
                                   __global const int* restrict start,   /* (W / group size,) */
                                   __global REAL* restrict out)          /* (W,) */
{
    const int w = get_global_id(0), W = get_global_size(0);
    const REAL wx = dirs[3 * w], wy = dirs[3 * w + 1], wz = dirs[3 * w + 2];
    REAL b = R(0.0);
    for (int r = start[get_group_id(0)]; r < R_; r++) {
        const int first = arcs[2 * ((size_t)r * W + w)], end = arcs[2 * ((size_t)r * W + w) + 1];
        if (first == end)
            continue;
        __global const REAL* restrict q1 = q + (size_t)r * 3 * (P + 1);
        __global const REAL* restrict qc = q1 + (P + 1);
        __global const REAL* restrict qs = qc + (P + 1);
        REAL s1 = q1[end] - q1[first], sc = qc[end] - qc[first], ss = qs[end] - qs[first];
        if (end < first) {  /* the arc wraps past psi = 2 pi */
            s1 += q1[P];
            sc += qc[P];
            ss += qs[P];
        }
        const REAL st = trig[2 * r], ct = trig[2 * r + 1];
        b += -(wx * st) * sc - (wy * st) * ss - (wz * ct) * s1;
    }
    out[w] = b;
}
