/* The model-independent passes of `kescl render` (the shading pass, render.cl, sits
 * between them): geometry (one work item per sub-pixel sample casts its ray at the
 * sphere, the swatch or the drape and writes the sample's frame) and the resolve
 * into pixels. The host concatenates common.h + this file.
 * Float64 NumPy twin and conventions: kescl/render/reference.py (surface_samples); the
 * formulas here follow it line for line.
 *
 * Sample s = k * pixels + pixel, pixel = row * width + col: one image-sized plane
 * per sub-pixel offset k. The geometry kernels run over a 2D range (width,
 * height * spp), so the fastest index is the column and no work item divides an
 * integer (PoCL turns a vectorised integer division into scalar code: the
 * 1D-range first version spent half the pass on it). Outputs, 9 planes of
 * m = width * height * spp values: tangent t (the weft), normal n, and the
 * direction toward the camera in (t, b = n x t, n); a miss writes zeros (the
 * shading pass then adds exactly 0) and hit[s] = 0. The shading pass runs over
 * all m samples: keeping only the hits (a compaction pass and a scatter back)
 * cost more than shading the misses for one light, mostly in first-touch page
 * faults of the extra buffers.
 *
 * cam: [0..2] right, [3..5] up, [6..8] view (toward the camera), [9] pixel
 * size, [10] camera distance (0: orthographic), [11] width, [12] height;
 * offsets: 2 spp sub-pixel offsets (x, y) in [0, 1).
 */

/* sin and cos for |x| < 1e3: x = q pi/2 + r with pi/2 in three parts (Cody-Waite, the first
 * two exact in any product with q), |r| <= pi/4, Taylor polynomials to r^17 / r^18 (double,
 * error < 1e-16) or r^9 / r^8 (float, < 3e-8). Call-free, like common.h. */
typedef struct { REAL s, c; } sincos_t;

KINLINE sincos_t k_sincos(REAL x)
{
    const REAL t = x * R(0.63661977236758134308);          /* 2 / pi */
    const int q = (int)(t + (t >= R(0.0) ? R(0.5) : R(-0.5)));
    const REAL fq = (REAL)q;
    const REAL r = ((x - fq * R(1.5703125)) - fq * R(4.837512969970703125e-4))
                   - fq * R(7.54978995489188216e-8);
    const REAL r2 = r * r;
#ifdef KESCL_DOUBLE
    REAL ps = R(1.0) / R(355687428096000.0);
    ps = ps * -r2 + R(1.0) / R(1307674368000.0);
    ps = ps * -r2 + R(1.0) / R(6227020800.0);
    ps = ps * -r2 + R(1.0) / R(39916800.0);
    ps = ps * -r2 + R(1.0) / R(362880.0);
    ps = ps * -r2 + R(1.0) / R(5040.0);
    ps = ps * -r2 + R(1.0) / R(120.0);
    ps = ps * -r2 + R(1.0) / R(6.0);
    ps = ps * -r2 + R(1.0);
    REAL pc = R(1.0) / R(6402373705728000.0);
    pc = pc * -r2 + R(1.0) / R(20922789888000.0);
    pc = pc * -r2 + R(1.0) / R(87178291200.0);
    pc = pc * -r2 + R(1.0) / R(479001600.0);
    pc = pc * -r2 + R(1.0) / R(3628800.0);
    pc = pc * -r2 + R(1.0) / R(40320.0);
    pc = pc * -r2 + R(1.0) / R(720.0);
    pc = pc * -r2 + R(1.0) / R(24.0);
    pc = pc * -r2 + R(0.5);
    pc = pc * -r2 + R(1.0);
#else
    REAL ps = R(1.0) / R(362880.0);
    ps = ps * -r2 + R(1.0) / R(5040.0);
    ps = ps * -r2 + R(1.0) / R(120.0);
    ps = ps * -r2 + R(1.0) / R(6.0);
    ps = ps * -r2 + R(1.0);
    REAL pc = R(1.0) / R(40320.0);
    pc = pc * -r2 + R(1.0) / R(720.0);
    pc = pc * -r2 + R(1.0) / R(24.0);
    pc = pc * -r2 + R(0.5);
    pc = pc * -r2 + R(1.0);
#endif
    const REAL s = r * ps, c = pc;
    const int m = q & 3;
    sincos_t out;
    out.s = m == 0 ? s : (m == 1 ? c : (m == 2 ? -s : -c));
    out.c = m == 0 ? c : (m == 1 ? -s : (m == 2 ? -c : s));
    return out;
}

typedef struct { REAL ox, oy, oz, dx, dy, dz; } ray_t;

/* This work item's sample index s and its ray (kescl/render/camera.py _rays). */
KINLINE ray_t k_ray(size_t* s, __global const REAL* restrict cam, __global const REAL* restrict offsets)
{
    const size_t col = get_global_id(0), line = get_global_id(1);   /* line = k * height + row */
    const size_t width = get_global_size(0), height = (size_t)cam[12];
    const size_t k = line / height, row = line - k * height;        /* uniform across a row */
    *s = line * width + col;
    const REAL ps = cam[9], dist = cam[10];
    const REAL X = ((REAL)col + offsets[2 * k] - R(0.5) * (REAL)width) * ps;
    const REAL Y = (R(0.5) * (REAL)height - ((REAL)row + offsets[2 * k + 1])) * ps;
    const REAL qx = X * cam[0] + Y * cam[3], qy = X * cam[1] + Y * cam[4], qz = X * cam[2] + Y * cam[5];
    const REAL vx = cam[6], vy = cam[7], vz = cam[8];
    ray_t ray;
    if (dist > R(0.0)) {
        const REAL ex = dist * vx, ey = dist * vy, ez = dist * vz;
        const REAL dx = qx - ex, dy = qy - ey, dz = qz - ez;
        const REAL inv = R(1.0) / K_SQRT(dx * dx + dy * dy + dz * dz);
        ray.ox = ex; ray.oy = ey; ray.oz = ez;
        ray.dx = dx * inv; ray.dy = dy * inv; ray.dz = dz * inv;
    } else {
        ray.ox = qx + R(10.0) * vx; ray.oy = qy + R(10.0) * vy; ray.oz = qz + R(10.0) * vz;
        ray.dx = -vx; ray.dy = -vy; ray.dz = -vz;
    }
    return ray;
}

/* Writes sample s's frame (t and n unit, t tangent) or, for a miss, zeros. */
KINLINE void k_store_frame(size_t s, size_t m, int hit, REAL tx, REAL ty, REAL tz, REAL nx, REAL ny,
                           REAL nz, ray_t ray, __global REAL* restrict frame,
                           __global uchar* restrict hits)
{
    const REAL it = R(1.0) / K_SQRT(k_max(tx * tx + ty * ty + tz * tz, K_TINY));
    tx *= it; ty *= it; tz *= it;
    const REAL bx = ny * tz - nz * ty, by = nz * tx - nx * tz, bz = nx * ty - ny * tx;
    const REAL vx = -ray.dx, vy = -ray.dy, vz = -ray.dz;
    const REAL on = hit ? R(1.0) : R(0.0);
    frame[s] = on * tx; frame[m + s] = on * ty; frame[2 * m + s] = on * tz;
    frame[3 * m + s] = on * nx; frame[4 * m + s] = on * ny; frame[5 * m + s] = on * nz;
    frame[6 * m + s] = on * (vx * tx + vy * ty + vz * tz);
    frame[7 * m + s] = on * (vx * bx + vy * by + vz * bz);
    frame[8 * m + s] = on * (vx * nx + vy * ny + vz * nz);
    hits[s] = (uchar)hit;
}

__kernel void geometry_sphere(__global const REAL* restrict cam, __global const REAL* restrict offsets,
                              __global REAL* restrict frame, __global uchar* restrict hits)
{
    size_t s;
    const ray_t ray = k_ray(&s, cam, offsets);
    const size_t m = get_global_size(0) * get_global_size(1);
    const REAL od = ray.ox * ray.dx + ray.oy * ray.dy + ray.oz * ray.dz;
    const REAL cx = ray.ox - od * ray.dx, cy = ray.oy - od * ray.dy, cz = ray.oz - od * ray.dz;
    const REAL disc = R(1.0) - (cx * cx + cy * cy + cz * cz);   /* stable at the limb */
    const REAL t = -od - K_SQRT(k_max(disc, R(0.0)));
    REAL px = ray.ox + t * ray.dx, py = ray.oy + t * ray.dy, pz = ray.oz + t * ray.dz;
    const REAL ip = R(1.0) / K_SQRT(k_max(px * px + py * py + pz * pz, K_TINY));
    const REAL nx = px * ip, ny = py * ip, nz = pz * ip;
    /* weft: world x projected onto the tangent plane; world y at n = +-x (the hairy-ball point) */
    REAL tx = R(1.0) - nx * nx, ty = -nx * ny, tz = -nx * nz;
    const int weak = tx * tx + ty * ty + tz * tz < R(1e-12);
    tx = weak ? -ny * nx : tx;
    ty = weak ? R(1.0) - ny * ny : ty;
    tz = weak ? -ny * nz : tz;
    k_store_frame(s, m, disc >= R(0.0), tx, ty, tz, nx, ny, nz, ray, frame, hits);
}

__kernel void geometry_swatch(__global const REAL* restrict cam, __global const REAL* restrict offsets,
                              __global REAL* restrict frame, __global uchar* restrict hits)
{
    size_t s;
    const ray_t ray = k_ray(&s, cam, offsets);
    const size_t m = get_global_size(0) * get_global_size(1);
    const REAL t = -ray.oz / ray.dz;
    const REAL px = ray.ox + t * ray.dx, py = ray.oy + t * ray.dy;
    const int hit = (px <= R(1.0)) && (px >= R(-1.0)) && (py <= R(1.0)) && (py >= R(-1.0));
    k_store_frame(s, m, hit, R(1.0), R(0.0), R(0.0), R(0.0), R(0.0), R(1.0), ray, frame, hits);
}

/* The drape heightfield (kescl/render/drape.py drape_height). drape: [0] number of folds F, then
 * 7 values per fold (amplitude, kx, ky, phase, wander amplitude, wander ky, wander phase),
 * then the bump (height, x0, y0, width). */
typedef struct { REAL h, hx, hy; } height_t;

KINLINE height_t k_drape(REAL x, REAL y, __global const REAL* restrict drape)
{
    height_t out = { R(0.0), R(0.0), R(0.0) };
    const int folds = (int)drape[0];
    for (int f = 0; f < folds; ++f) {
        __global const REAL* restrict c = drape + 1 + 7 * f;
        const sincos_t w = k_sincos(c[5] * y + c[6]);
        const sincos_t a = k_sincos(c[1] * x + c[2] * y + c[3] + c[4] * w.s);
        out.h += c[0] * a.s;
        out.hx += c[0] * a.c * c[1];
        out.hy += c[0] * a.c * (c[2] + c[4] * c[5] * w.c);
    }
    __global const REAL* restrict b = drape + 1 + 7 * folds;
    const REAL dx = x - b[1], dy = y - b[2], iw2 = R(1.0) / (b[3] * b[3]);
    const REAL g = b[0] * k_exp(-(dx * dx + dy * dy) * iw2);
    out.h += g;
    out.hx += g * (R(-2.0) * dx * iw2);
    out.hy += g * (R(-2.0) * dy * iw2);
    return out;
}

/* Height of the ray above the cloth at parameter t, for t on the ray's stretch over the square
 * (the clamp only absorbs rounding at the stretch's ends). */
KINLINE REAL k_drape_gap(ray_t ray, REAL t, __global const REAL* restrict drape)
{
    const REAL px = ray.ox + t * ray.dx, py = ray.oy + t * ray.dy, pz = ray.oz + t * ray.dz;
    return pz - k_drape(k_min(k_max(px, R(-1.0)), R(1.0)), k_min(k_max(py, R(-1.0)), R(1.0)), drape).h;
}

/* Clip [*enter, *leave] to where the ray is over the square along one axis (o, d: the ray's
 * origin and direction on it); a ray parallel to that axis's walls is over it always or never. */
KINLINE void k_footprint(REAL o, REAL d, REAL* enter, REAL* leave)
{
    const REAL t1 = (R(-1.0) - o) / d, t2 = (R(1.0) - o) / d;
    const int still = d == R(0.0), out = (o > R(1.0)) || (o < R(-1.0));
    const REAL huge = (REAL)INFINITY;
    *enter = k_max(*enter, still ? (out ? huge : -huge) : k_min(t1, t2));
    *leave = k_min(*leave, still ? (out ? -huge : huge) : k_max(t1, t2));
}

/* March the ray's stretch over the cloth (the slab |z| <= bound clipped to the square) in
 * `steps` equal steps, keep the first step that goes below the cloth, bisect `bisections` times
 * and finish with one linear step. The stretch ends where the ray leaves the square, so the far
 * edge is found exactly. A ray that enters the square under the cloth is a miss (the sheet's
 * underside is not shaded). Fixed trip counts, no exits. Host twin: kescl/render/reference.py
 * _drape. */
__kernel void geometry_drape(__global const REAL* restrict cam, __global const REAL* restrict offsets,
                             __global const REAL* restrict drape, const REAL bound, const uint steps,
                             const uint bisections, const REAL on_surface,
                             __global REAL* restrict frame, __global uchar* restrict hits)
{
    size_t s;
    const ray_t ray = k_ray(&s, cam, offsets);
    const size_t m = get_global_size(0) * get_global_size(1);
    REAL t_top = (bound - ray.oz) / ray.dz, t_bot = (-bound - ray.oz) / ray.dz;
    k_footprint(ray.ox, ray.dx, &t_top, &t_bot);
    k_footprint(ray.oy, ray.dy, &t_top, &t_bot);
    const int over = t_top < t_bot;
    t_top = over ? t_top : R(0.0);                 /* keep a ray that is never over the square finite */
    t_bot = over ? t_bot : R(0.0);
    const REAL dt = (t_bot - t_top) / (REAL)steps;
    REAL g_lo = k_drape_gap(ray, t_top, drape), g_hi = R(0.0);
    const int from_above = over && (g_lo > R(0.0));
    uint found = 0;
    for (uint k = 1; k <= steps; ++k) {
        const REAL g = k_drape_gap(ray, t_top + (REAL)k * dt, drape);
        const int first = (found == 0) && (g <= R(0.0));
        g_hi = first ? g : g_hi;
        found = first ? k : found;
        g_lo = found == 0 ? g : g_lo;
    }
    REAL lo = t_top + (REAL)(found > 0 ? found - 1 : 0) * dt, hi = lo + dt;
    for (uint k = 0; k < bisections; ++k) {
        const REAL mid = R(0.5) * (lo + hi);
        const REAL g = k_drape_gap(ray, mid, drape);
        const int above = g > R(0.0);
        lo = above ? mid : lo;
        g_lo = above ? g : g_lo;
        hi = above ? hi : mid;
        g_hi = above ? g_hi : g;
    }
    const REAL t = lo + (hi - lo) * g_lo / k_max(g_lo - g_hi, K_TINY);
    const REAL px = k_min(k_max(ray.ox + t * ray.dx, R(-1.0)), R(1.0));
    const REAL py = k_min(k_max(ray.oy + t * ray.dy, R(-1.0)), R(1.0));
    const REAL pz = ray.oz + t * ray.dz;
    const height_t h = k_drape(px, py, drape);
    const REAL err = pz - h.h;
    const int hit = from_above && (found > 0) && (err < on_surface) && (err > -on_surface);
    const REAL in = R(1.0) / K_SQRT(h.hx * h.hx + h.hy * h.hy + R(1.0));
    k_store_frame(s, m, hit, R(1.0), R(0.0), h.hx, -h.hx * in, -h.hy * in, in, ray, frame, hits);
}

/* Each pixel's mean radiance over its spp samples (misses count as 0) and its coverage:
 * rgb 3 planes of width * height, alpha one plane. Host twin: kescl/render/reference.py _resolve. */
__kernel void resolve_pixels(const uint spp, __global const REAL* restrict acc,
                             __global const uchar* restrict hits, __global REAL* restrict rgb,
                             __global REAL* restrict alpha)
{
    const size_t p = get_global_id(0), np_ = get_global_size(0), m = np_ * spp;
    REAL r = R(0.0), g = R(0.0), b = R(0.0), a = R(0.0);
    for (uint k = 0; k < spp; ++k) {
        const size_t s = k * np_ + p;
        r += acc[s];
        g += acc[m + s];
        b += acc[2 * m + s];
        a += (REAL)hits[s];
    }
    const REAL w = R(1.0) / (REAL)spp;
    rgb[p] = r * w;
    rgb[np_ + p] = g * w;
    rgb[2 * np_ + p] = b * w;
    alpha[p] = a * w;
}
