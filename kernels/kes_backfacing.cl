/* The Smith table's leafless sums (kescl/models/kes.py _backfacing_split; its float64
 * NumPy twin is kes.py backfacing_sums_reference). For table direction w (unit, as stored)
 * and rule row r (theta_h), per class j of psi points (those where |sin 4 psi| takes one
 * value, contiguous in the order the host gives):
 *   out[r, w, j] = sum over psi in class j of max(-w.m(theta_r, psi), 0) mass[r, psi],
 * m = (sin theta_r cos psi, sin theta_r sin psi, cos theta_r). One launch per block of
 * rows that start at the same table index lo (the rows reach no direction before it):
 * work-item (w - lo, k) sums row rows[k]; out holds the block as (k, w - lo, j). The
 * psi loop is uniform across work-items (adjacent w), so PoCL vectorises over w. */
__kernel void kes_backfacing_sums(__global const REAL* restrict dirs,    /* (W, 3) */
                                  __global const REAL* restrict trig,    /* (R, 2): sin, cos theta_r */
                                  __global const REAL* restrict cp,      /* (P,) cos psi, class order */
                                  __global const REAL* restrict sp,      /* (P,) sin psi */
                                  __global const REAL* restrict mass,    /* (R, P), class order */
                                  __global const int* restrict starts,   /* (J + 1) class bounds */
                                  __global const int* restrict rows,     /* the block's rows */
                                  const int lo, const int P, const int J,
                                  __global REAL* restrict out)
{
    const int wl = get_global_id(0), k = get_global_id(1);
    const int w = lo + wl, r = rows[k];
    const REAL st = trig[2 * r], ct = trig[2 * r + 1];
    const REAL ax = -dirs[3 * w] * st, ay = -dirs[3 * w + 1] * st, az = -dirs[3 * w + 2] * ct;
    __global const REAL* restrict m = mass + (size_t)r * P;
    __global REAL* restrict o = out + ((size_t)k * get_global_size(0) + wl) * J;
    for (int j = 0; j < J; j++) {
        REAL s = R(0.0);
        for (int q = starts[j]; q < starts[j + 1]; q++) {
            const REAL v = ax * cp[q] + ay * sp[q] + az;
            s += k_max(v, R(0.0)) * m[q];
        }
        o[j] = s;
    }
}
