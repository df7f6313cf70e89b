/* Shading pass of `kescl render` (host side: kescl/render/device.py).
 *
 * The host concatenates common.h + <model>.cl (or table_merl.cl) + drivers.cl
 * + this file, so kescl_brdf is whichever BRDF is being previewed. Geometry
 * (ray hits, normals, tangent frames that follow the weave) is computed on
 * the host once per image; each launch adds ONE directional light to acc, so
 * the body stays loop- and call-free and PoCL vectorises the work-item loop.
 * An environment map arrives as many launches (its median-cut lights).
 *
 * frame: 9 planes of n values (structure of arrays; written by the geometry pass,
 * render_view.cl, or uploaded from the host): the world-space tangent
 * t (the weft at fabric orientation 0) and normal n of each surface sample,
 * then the direction toward the camera in (t, b, n) coordinates, b = n x t
 * (the warp; recomputed here, as loads cost more than the six products).
 * The view varies per sample under a perspective camera. The fabric's weft
 * sits at angle psi from t in the tangent plane, so a turntable changes two
 * scalars, not the geometry.
 * acc: 3 planes of n values, linear RGB radiance.
 *
 *   L += (f(wi, wo) + up * dye / pi) * max(wi.z, 0) * E
 *
 * with wi, wo the light and view directions in the fabric frame and E the
 * light's irradiance at normal incidence (RGB).
 */
__kernel void render_light(__global const REAL* restrict frame, const uint n,
                           const REAL lx, const REAL ly, const REAL lz,
                           const REAL er, const REAL eg, const REAL eb,
                           const REAL cos_psi, const REAL sin_psi,
                           const REAL dye_r, const REAL dye_g, const REAL dye_b,
                           __global const REAL* restrict p,
                           __global REAL* restrict acc)
{
    const size_t g = get_global_id(0);
    const REAL tx = frame[g], ty = frame[n + g], tz = frame[2 * n + g];
    const REAL nx = frame[3 * n + g], ny = frame[4 * n + g], nz = frame[5 * n + g];
    const REAL bx = ny * tz - nz * ty, by = nz * tx - nx * tz, bz = nx * ty - ny * tx;
    /* World -> geometric tangent frame -> fabric frame (rotated by psi about n). */
    const REAL lt = tx * lx + ty * ly + tz * lz, lb = bx * lx + by * ly + bz * lz;
    const REAL vt = frame[6 * n + g], vb = frame[7 * n + g], vn = frame[8 * n + g];
    const REAL ix = cos_psi * lt + sin_psi * lb, iy = cos_psi * lb - sin_psi * lt;
    const REAL iz = nx * lx + ny * ly + nz * lz;
    const REAL ox = cos_psi * vt + sin_psi * vb, oy = cos_psi * vb - sin_psi * vt;
    const REAL oz = vn;
    const REAL sx = ix + ox, sy = iy + oy, sz = iz + oz;
    const REAL hn = R(1.0) / K_SQRT(k_max(sx * sx + sy * sy + sz * sz, K_TINY));
    const rgb_t f = kescl_brdf(ix, iy, iz, ox, oy, oz, sx * hn, sy * hn, sz * hn, p);
    const REAL up = (iz > R(0.0) && oz > R(0.0)) ? R(1.0) : R(0.0);
    const REAL w = up * iz;                      /* cosine at the light, 0 below either horizon */
    const REAL d = up * K_INV_PI;
    /* Selected, not multiplied, away: a miss (all-zero frame) or a BRDF's 0/0 below the horizon
     * must add exactly 0, never NaN. */
    acc[g] += up > R(0.0) ? (f.r + d * dye_r) * w * er : R(0.0);
    acc[n + g] += up > R(0.0) ? (f.g + d * dye_g) * w * eg : R(0.0);
    acc[2 * n + g] += up > R(0.0) ? (f.b + d * dye_b) * w * eb : R(0.0);
}
