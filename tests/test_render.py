"""`kescl render`: the shading kernel against the float64 reference, the geometry it shades,
lights, tables against their models, the CLI.

Bounds (measured, with margin; the render section of BENCHMARKS.md repeats them):

* float64 kernel: within FLOAT64_REL relative of reference_radiance everywhere.
* float32 kernel: |kernel - reference| <= FLOAT32_REL * reference + COS_ABS * f * E,
  where the value exceeds 1e-6 of the image peak. The second term is the
  float32 rounding of the cosine itself (dot products of float32 unit
  vectors, ~1e-7 absolute), which dominates at the terminator and the limb
  where cos theta -> 0; FLOAT32_REL covers the BRDF kernels' own float32
  bound and the direction rounding the lobes amplify (largest near the KES
  mirror point, where psi = phi_h turns fast).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from kescl import geometry as geo
from kescl import render as R
from kescl.models import MODELS
from kescl.presets import example_model

pytest.importorskip("pyopencl")

FLOAT64_REL = 1e-10
FLOAT32_REL = 1e-4
COS_ABS = 1e-6
PEAK_FLOOR = 1e-6


def scene_samples(shape, width=48, spp=1, **kw):
    sc = R.Scene(shape=shape, width=width, spp=spp, **kw)
    return sc, sc.samples(), sc.lights()


def check_against_reference(model, samples, lights, orientation=0.0, tint=None):
    ref = R.reference_radiance(model, samples, lights, orientation, tint)
    shade = lambda precision: R.Renderer.from_samples(samples, precision).shade(
        model, lights, orientation, tint).astype(np.float64)
    got64, got32 = shade("float64"), shade("float32")
    big = ref > PEAK_FLOOR * ref.max()
    assert big.sum() > 0.5 * big.size, "the test scene should be mostly lit"
    assert np.max(np.abs(got64 - ref)[big] / ref[big]) < FLOAT64_REL
    # f * E with the cosine left out: the scale of the cosine's own rounding error.
    f_e = sum(np.abs(model.reference(samples.local(L.direction, orientation),
                                     samples.local_view(orientation))) * L.irradiance for L in lights)
    if tint is not None:
        f_e = f_e + np.asarray(tint) / math.pi * sum(L.irradiance for L in lights)
    excess = np.abs(got32 - ref) - (FLOAT32_REL * ref + COS_ABS * f_e)
    assert np.all(excess[big] <= 0), f"float32 beyond its bound by {excess[big].max():.3g}"
    assert np.all(np.abs(got32 - ref)[~big] <= PEAK_FLOOR * ref.max())


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("shape", R.SHAPES)
def test_kernel_radiance_is_reference_brdf_times_cosine_times_light(name, shape):
    _, samples, lights = scene_samples(shape)
    check_against_reference(example_model(name), samples, lights, orientation=0.4, tint=(0.3, 0.1, 0.05))


def test_every_registered_model_has_an_example_of_its_own_rendered_above():
    assert all(example_model(name).name == name for name in MODELS)


def test_orthographic_swatch_shows_the_brdf_at_the_scene_angles():
    """Every swatch pixel is f(wi, wo) cos(theta_i) E at the light/camera angles, rotated by -psi."""
    model = example_model("kes")
    ti, pi_, to, po, psi = map(math.radians, (35.0, 120.0, 50.0, -70.0, 30.0))
    E = np.array([0.5, 1.0, 2.0])
    res = R.render_layers(model, shape="swatch", width=24, spp=1, fov=0.0, precision="float64",
                          light_dir=R.direction(ti, pi_), view_dir=R.direction(to, po), light_rgb=E,
                          orientation=psi)
    img, alpha = res.rgb, res.alpha
    wi, wo = geo.angles_to_dirs(ti, pi_ - psi, to, po - psi)       # the fabric frame turned by psi
    expected = model.reference(wi[None], wo[None])[0] * math.cos(ti) * E
    covered = alpha == 1.0
    assert covered.sum() > 200
    np.testing.assert_allclose(img[covered], np.broadcast_to(expected, img[covered].shape), rtol=1e-12)
    assert np.all(img[alpha == 0.0] == 0.0)


def test_sphere_geometry_is_a_unit_sphere_with_weft_frames():
    _, s, _ = scene_samples("sphere", width=40, fov=math.radians(30))
    t, b, n, v = s.tangent, s.bitangent, s.normal, s.frame[6:9].T
    for a in (t, b, n):
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-12)
    assert np.max(np.abs(np.einsum("ij,ij->i", t, n))) < 1e-12
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-12)       # right-handed: weft, warp, normal
    # The weft is world x projected onto the tangent plane (away from the two points n = +-x).
    proj = np.array([1.0, 0.0, 0.0]) - n[:, :1] * n
    ok = np.linalg.norm(proj, axis=1) > 1e-3
    np.testing.assert_allclose(t[ok], proj[ok] / np.linalg.norm(proj[ok], axis=1, keepdims=True), atol=1e-9)
    assert np.all(v[:, 2] >= -1e-12)                                 # the camera sees the front
    # Frame rows 6..8 are the camera direction in (t, b, n): rebuild it in world space, it points at the eye.
    world_v = v[:, :1] * t + v[:, 1:2] * b + v[:, 2:3] * n
    np.testing.assert_allclose(s.points, n, atol=1e-12)             # on the unit sphere, n = p
    view = R.direction(*np.radians(R.DEFAULT_VIEW_DEG))
    eye = R._framing("sphere", view, math.radians(30))[1] * view
    to_eye = eye - s.points
    np.testing.assert_allclose(world_v, to_eye / np.linalg.norm(to_eye, axis=1, keepdims=True), atol=1e-9)


def test_drape_hits_are_first_crossings_and_the_weft_follows_the_folds():
    _, s, _ = scene_samples("drape", width=48, fov=math.radians(30))
    p, t, n = s.points, s.tangent, s.normal
    h, hx, hy = R.drape_height(p[:, 0], p[:, 1])
    assert np.max(np.abs(p[:, 2] - h)) < 1e-6                        # on the cloth
    np.testing.assert_allclose(n, np.stack([-hx, -hy, np.ones_like(hx)], 1)
                               / np.sqrt(1 + hx ** 2 + hy ** 2)[:, None], atol=1e-12)
    np.testing.assert_allclose(t, np.stack([np.ones_like(hx), 0 * hx, hx], 1)
                               / np.sqrt(1 + hx ** 2)[:, None], atol=1e-12)   # weft along the cloth's x
    # First crossing: nothing of the cloth lies between the camera and the hit (dense brute force).
    v = s.frame[6:9].T
    world_v = v[:, :1] * t + v[:, 1:2] * s.bitangent + v[:, 2:3] * n
    u = np.linspace(0.0, 1.0, 400)[1:, None]
    top = (R._drape_bound() - p[:, 2]) / world_v[:, 2]              # distance back up to the slab's top
    q = p[None] + (u * top[None])[..., None] * world_v[None]
    inside = (np.abs(q[..., 0]) <= 1) & (np.abs(q[..., 1]) <= 1)
    under = q[..., 2] < R.drape_height(q[..., 0], q[..., 1], slopes=False)[0] - 1e-6
    assert not np.any(under & inside)
    assert s.n > 0.4 * 48 * 48


def _far_edge_profile(alpha: np.ndarray) -> np.ndarray:
    """The drape's far silhouette per image column: covered pixels in the top half of the central
    columns (the cloth's far edge crosses them; its sides and near edge do not)."""
    h, w = alpha.shape
    return alpha[: h // 2, w // 4: 3 * w // 4].sum(axis=0)


def test_drape_far_silhouette_is_exact_per_sample_so_pixels_anti_alias_it():
    """The far edge's profile, from the device and the host twin, against a brute-force truth: each
    sample's ray sampled at 4,000 points over the slab, a hit where the first point over the
    square is above the cloth and a later one below it. Marching the whole slab (and not the
    stretch over the square) stair-stepped this edge: 0.5 px off at most here, 2.25 px at 384 px."""
    from kescl.render import camera

    width, spp = 64, 4
    height, view, extent, dist = camera._view_setup("drape", width, None, None, math.radians(30), spp)
    o, d = camera._rays(width, height, spp, view, extent, dist)
    top, bot = ((z - o[:, 2]) / d[:, 2] for z in (R._drape_bound(), -R._drape_bound()))
    u = np.linspace(0.0, 1.0, 4000)
    truth = np.zeros(len(o), bool)
    pixel = np.arange(len(o)) % (width * height)
    seen = (pixel // width < height // 2) & (np.abs(pixel % width - width / 2 + 0.5) < width / 4)
    for rows in np.array_split(np.flatnonzero(seen), 8):     # only the rays the profile counts
        s = top[rows, None] + u[None] * (bot - top)[rows, None]
        q = o[rows, None] + s[..., None] * d[rows, None]
        over = (np.abs(q[..., 0]) <= 1) & (np.abs(q[..., 1]) <= 1)
        below = q[..., 2] <= R.drape_height(q[..., 0], q[..., 1], slopes=False)[0]
        first = np.argmax(over, axis=1)
        entered_above = over.any(axis=1) & ~below[np.arange(len(rows)), first]
        truth[rows] = entered_above & np.any(over & below, axis=1)
    want = _far_edge_profile(truth.reshape(spp, height, width).mean(axis=0))
    sc = R.Scene(shape="drape", width=width, spp=spp)
    for alpha in (R.Renderer(sc).coverage(), sc.samples().coverage()):
        np.testing.assert_allclose(_far_edge_profile(alpha), want, atol=0.26)   # one sample of 4
        assert np.mean(np.abs(_far_edge_profile(alpha) - want)) < 0.02


def test_drape_highlight_moves_with_fabric_orientation():
    model = example_model("kes")
    a = R.render(model, shape="drape", width=48, spp=1, orientation=0.0)
    b = R.render(model, shape="drape", width=48, spp=1, orientation=math.pi / 2)
    c = R.render(model, shape="drape", width=48, spp=1, orientation=math.pi)   # 2-fold symmetric weave
    assert np.abs(a - b).mean() > 0.1 * a.mean()
    np.testing.assert_allclose(a, c, rtol=1e-4, atol=1e-6 * a.max())


def test_pixels_average_their_samples_and_coverage_counts_hits():
    sc, s, lights = scene_samples("sphere", width=16, spp=5, precision="float64")
    renderer = R.Renderer(sc)
    radiance = renderer.shade(example_model("ggx-aniso"), lights)
    img = renderer.image(radiance)
    at = renderer.sample % (16 * 16) == 5 * 16 + 7                               # pixel (5, 7)
    assert at.sum() == 5
    np.testing.assert_allclose(img[5, 7], radiance[at].mean(0), rtol=1e-12)
    alpha = renderer.coverage()
    np.testing.assert_array_equal(alpha, s.coverage())
    device_rgb, device_alpha = renderer.render(example_model("ggx-aniso"), lights)   # resolved on the device
    np.testing.assert_allclose(device_rgb, img, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(device_alpha, alpha, rtol=1e-12)
    assert alpha[8, 8] == 1.0 and alpha[0, 0] == 0.0
    assert np.any((alpha > 0) & (alpha < 1))                                    # silhouette pixels
    assert np.all(img[alpha == 0] == 0)                                         # misses add nothing


@pytest.mark.parametrize("shape", R.SHAPES)
def test_geometry_pass_is_its_float64_host_twin(shape):
    """The device's ray casting (kernels/render_view.cl) against surface_samples, both precisions."""
    for precision, frame_tol in (("float64", 1e-12), ("float32", 2e-5)):
        sc = R.Scene(shape=shape, width=40, height=30, spp=3, precision=precision)
        host, device = sc.samples(), R.Renderer(sc)
        assert np.mean(device.hit != host.hit()) <= 1e-3
        common = device.hit & host.hit()
        at_host = (np.cumsum(host.hit()) - 1)[common]
        at_device = (np.cumsum(device.hit) - 1)[common]
        np.testing.assert_allclose(device.frames()[:, at_device], host.frame[:, at_host], atol=frame_tol)


def test_device_render_is_the_reference_render():
    """The whole pipeline (device geometry + shading) against reference_radiance on host geometry."""
    model = example_model("kes")
    sc, s, lights = scene_samples("drape", width=48, spp=2)
    renderer = R.Renderer(sc)
    got, ref = np.zeros((renderer.m, 3)), np.zeros((renderer.m, 3))
    got[renderer.sample] = renderer.shade(model, lights, 0.7)
    ref[s.sample] = R.reference_radiance(model, s, lights, 0.7)
    both = renderer.hit & s.hit()
    rel = np.abs(got - ref)[both] / np.maximum(ref[both], 1e-6 * ref.max())
    assert np.percentile(rel, 99.9) < 1e-3 and np.median(rel) < 1e-5


def test_call_free_sincos_bound():
    """kernels/render_view.cl's k_sincos: |error| < 3e-8 (float32) and 1e-15 (float64) on |x| < 60."""
    import pyopencl as cl

    from kescl.cl.context import get_context, get_queue, program_source

    probe = """
    __kernel void t_sincos(__global const REAL* x, __global REAL* s, __global REAL* c)
    { const size_t g = get_global_id(0); const sincos_t v = k_sincos(x[g]); s[g] = v.s; c[g] = v.c; }
    """
    x64 = np.concatenate([np.linspace(-60, 60, 200_001), np.arange(-40, 41) * (np.pi / 4)])
    for double, bound in ((False, 3e-8), (True, 1e-15)):
        dt = np.float64 if double else np.float32
        x = x64.astype(dt)
        src = program_source(R.VIEW_FILES, double) + probe
        prog = cl.Program(get_context(), src).build(options=["-cl-std=CL1.2"])
        mf = cl.mem_flags
        xb = cl.Buffer(get_context(), mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=x)
        sb, cb = (cl.Buffer(get_context(), mf.WRITE_ONLY, x.nbytes) for _ in range(2))
        cl.Kernel(prog, "t_sincos")(get_queue(), (len(x),), None, xb, sb, cb)
        s, c = np.empty_like(x), np.empty_like(x)
        cl.enqueue_copy(get_queue(), s, sb)
        cl.enqueue_copy(get_queue(), c, cb)
        xf = x.astype(np.float64)                      # the helper's own error, not the input rounding
        assert np.max(np.abs(s - np.sin(xf))) < bound + np.finfo(dt).eps
        assert np.max(np.abs(c - np.cos(xf))) < bound + np.finfo(dt).eps


def test_turntable_frames_are_renders_at_each_orientation():
    model = example_model("ward-aniso")
    results, psis = R.turntable(model, 3, shape="sphere", width=24, spp=1)
    assert psis == pytest.approx([0.0, math.pi / 3, 2 * math.pi / 3])
    for res, psi in zip(results, psis):
        single = R.render(model, shape="sphere", width=24, spp=1, orientation=psi)
        np.testing.assert_array_equal(res.rgb, single)


def test_tint_adds_a_lambertian_dye():
    model = example_model("kes")
    kw = dict(shape="sphere", width=24, spp=1, precision="float64")
    base, tinted = R.render(model, **kw), R.render(model, tint=(0.6, 0.0, 0.3), **kw)
    _, s, lights = scene_samples("sphere", width=24, precision="float64")
    wi = s.local(lights[0].direction)
    lambert = s.resolve(np.where((wi[:, 2] > 0) & (s.local_view()[:, 2] > 0), wi[:, 2], 0.0)[:, None]
                        * np.array([0.6, 0.0, 0.3]) / math.pi)
    np.testing.assert_allclose(tinted - base, lambert, atol=1e-12)


# --- environment lighting ------------------------------------------------------------------

def test_median_cut_lights_carry_the_whole_environment():
    rng = np.random.default_rng(3)
    env = rng.gamma(0.5, 1.0, size=(32, 64, 3))
    env[4, 10] = 500.0                                               # a sun
    lights = R.environment_lights(env, 37)
    assert len(lights) == 37
    theta = (np.arange(32) + 0.5) * math.pi / 32
    d_omega = (math.pi / 32) * (2 * math.pi / 64) * np.sin(theta)
    total = (env * d_omega[:, None, None]).sum((0, 1))
    np.testing.assert_allclose(sum(L.irradiance for L in lights), total, rtol=1e-12)
    brightest = max(lights, key=lambda L: L.irradiance.sum())
    sun = R.direction((4 + 0.5) * math.pi / 32, (10 + 0.5) * 2 * math.pi / 64)
    assert brightest.direction @ sun > 0.99


def test_uniform_environment_lights_a_lambertian_swatch_to_albedo_times_radiance():
    """Under a uniform sky of radiance L, a Lambertian surface of albedo a has radiance a L."""
    model = MODELS["kes"](dict(example_model("kes").to_dict()["params"], specular=0.0, diffuse=0.0))
    env = np.full((32, 64, 3), 2.0)
    img = R.render(model, shape="swatch", width=16, spp=1, fov=0.0, light_rgb=0.0, env=env,
                   env_lights=256, tint=(0.5, 0.5, 0.5))
    alpha = R.render_layers(model, shape="swatch", width=16, spp=1, fov=0.0).alpha
    np.testing.assert_allclose(img[alpha == 1], 0.5 * 2.0, rtol=0.02)


def test_environment_map_is_read_from_exr(tmp_path):
    env = np.zeros((16, 32, 3), dtype=np.float32)
    env[2, 5] = [30.0, 20.0, 10.0]
    R.save_exr(env, tmp_path / "sky.exr")
    np.testing.assert_array_equal(R.read_exr_rgb(tmp_path / "sky.exr"), env)
    img = R.render(example_model("ggx-aniso"), width=24, spp=1, light_rgb=0.0, env=tmp_path / "sky.exr",
                   env_lights=4)
    assert img.max() > 0


# --- tables -----------------------------------------------------------------------------------

def _eval_table_kernel(source, wi, wo, precision):
    """The table's kescl_brdf through drivers.cl's eval_dirs (the same program the render pass uses)."""
    import pyopencl as cl

    from kescl.cl.context import get_context, get_queue, program_for

    dt = np.float64 if precision == "float64" else np.float32
    ctx, q = get_context(), get_queue()
    mf = cl.mem_flags
    buf = lambda a: cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a, dt))
    out = np.empty((3, len(wi)), dt)  # eval_dirs reads and writes (3, n) planes
    obuf = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    prog = program_for(type(source), precision == "float64", specialise=False, extra=("render.cl",))
    cl.Kernel(prog, "eval_dirs")(q, (len(wi),), None, buf(np.asarray(wi).T), buf(np.asarray(wo).T),
                                 buf(source.pack()), obuf, np.int32(len(wi)))
    cl.enqueue_copy(q, out, obuf)
    return out.T.astype(np.float64)


@pytest.fixture(scope="module")
def satin_merl():
    from kescl.tabulate import tabulate_iso
    return tabulate_iso(example_model("kes"), show_progress=False)


@pytest.fixture(scope="module")
def small_aniso():
    from kescl.tabulate_aniso import tabulate_aniso
    # centres: the renderer's table lookup is MoonRay's constant (nearest-bin) one
    return tabulate_aniso(example_model("kes"), shape=(32, 48, 32, 24), show_progress=False,
                          sampling="centre")


def test_merl_lookup_kernel_matches_the_canonical_reader(satin_merl, dir_pairs):
    from kescl.io.merl import lookup

    src = R.MerlTableBRDF(satin_merl)
    wi, wo = dir_pairs
    ref = src.reference(wi, wo)
    th_i, ph_i = geo.vec_to_sph(wi)
    th_o, ph_o = geo.vec_to_sph(wo)
    canonical = lookup(satin_merl, th_i, ph_i, th_o, ph_o)
    np.testing.assert_array_equal(ref, np.maximum(canonical, 0.0))
    for precision, share in (("float64", 0.9999), ("float32", 0.999)):
        got = _eval_table_kernel(src, wi, wo, precision)
        same = np.all(np.abs(got - ref) <= 1e-6 * np.abs(ref), axis=1)
        assert same.mean() >= share, f"{precision}: {same.mean():.5f} of pairs in the same bin"


@pytest.fixture(scope="module")
def small_aniso_lower_edge():
    from kescl.tabulate_aniso import tabulate_aniso
    # lower edges, `kescl tabulate`'s default for .bsdf: the renderer reads it quadrilinearly
    return tabulate_aniso(example_model("kes"), shape=(32, 48, 32, 24), show_progress=False)


def test_lower_edge_table_kernel_is_moonrays_quadrilinear_lookup(small_aniso_lower_edge, dir_pairs):
    from kescl.io.aniso import lookup

    src = R.AnisoTableBRDF(small_aniso_lower_edge)
    wi, wo = dir_pairs
    ref = lookup(small_aniso_lower_edge, wi, wo, "quadrilinear")
    np.testing.assert_array_equal(src.reference(wi, wo), ref)
    peak = ref.max()
    err64 = np.abs(_eval_table_kernel(src, wi, wo, "float64") - ref)
    assert np.all(err64 <= 1e-12 * np.maximum(ref, 1e-6 * peak))
    err32 = np.abs(_eval_table_kernel(src, wi, wo, "float32") - ref)
    assert np.all(err32 <= 2e-5 * peak), err32.max() / peak
    # not the constant lookup: the two differ wherever the pair is off the sample point
    constant = lookup(small_aniso_lower_edge, wi, wo)
    assert np.mean(np.any(np.abs(ref - constant) > 1e-3 * ref, axis=1)) > 0.3


def test_aniso_lookup_kernel_matches_moonrays_lookup(small_aniso, dir_pairs):
    src = R.AnisoTableBRDF(small_aniso)
    wi, wo = dir_pairs
    ref = src.reference(wi, wo)
    for precision, share in (("float64", 0.9999), ("float32", 0.999)):
        got = _eval_table_kernel(src, wi, wo, precision)
        same = np.all(np.abs(got - ref) <= 1e-6 * np.abs(ref), axis=1)
        assert same.mean() >= share, f"{precision}: {same.mean():.5f} of pairs in the same bin"


def _relative_image_error(a, b, alpha):
    """(mean |a - b| / mean b, 99th percentile of per-pixel |a - b| / max b) over covered pixels."""
    m = alpha == 1.0
    diff = np.abs(a - b)[m]
    return diff.mean() / b[m].mean(), np.percentile(diff.max(axis=1), 99) / b[m].max()


# The tables' nearest-bin interpolation error, measured on these 64 x 64 renders of the satin
# preset (BENCHMARKS.md, "Rendering"): mean absolute error over the mean radiance, and the
# 99th-percentile pixel error over the image peak. Measured: MERL 90x90x180 on the sphere
# 0.019 / 0.017; anisotropic 32x48x32x24 on the drape 0.061 / 0.057.
# The same anisotropic table sampled at lower edges and read quadrilinearly: 0.0093 / 0.0064.
MERL_MEAN_ERR, MERL_P99_ERR = 0.025, 0.025
ANISO_MEAN_ERR, ANISO_P99_ERR = 0.075, 0.075
QUADRILINEAR_MEAN_ERR, QUADRILINEAR_P99_ERR = 0.013, 0.01


def test_merl_table_renders_like_its_model_averaged_over_rotation(satin_merl):
    """A MERL table holds the rotation average of the anisotropic model, so its render matches the mean
    of the model's renders over the tabulation's fabric rotations, within the table's binning error."""
    from kescl.tabulate import DEFAULT_AZIMUTHS, azimuth_angles

    model = example_model("kes")
    sc, s, lights = scene_samples("sphere", width=64, spp=1)
    renderer = R.Renderer.from_samples(s)
    shade = lambda src, psi=0.0: renderer.shade(src, lights, psi).astype(np.float64)
    model_avg = np.mean([shade(model, psi) for psi in azimuth_angles(DEFAULT_AZIMUTHS)], 0)
    table = shade(R.MerlTableBRDF(satin_merl))
    # The table render against its own float64 reference lookup: same bins almost everywhere.
    ref = R.reference_radiance(R.MerlTableBRDF(satin_merl), s, lights)
    assert np.mean(np.all(np.abs(table - ref) <= 1e-4 * ref + 1e-9, axis=1)) > 0.995
    mean_err, p99 = _relative_image_error(s.resolve(table), s.resolve(model_avg), s.coverage())
    assert mean_err < MERL_MEAN_ERR and p99 < MERL_P99_ERR, (mean_err, p99)


def test_aniso_table_renders_like_its_model(small_aniso):
    model = example_model("kes")
    sc, s, lights = scene_samples("drape", width=64, spp=1)
    renderer = R.Renderer(sc)
    image = lambda src: renderer.image(renderer.shade(src, lights))
    want = image(model)
    mean_err, p99 = _relative_image_error(image(R.AnisoTableBRDF(small_aniso)), want, renderer.coverage())
    assert mean_err < ANISO_MEAN_ERR and p99 < ANISO_P99_ERR, (mean_err, p99)
    # It is the binning: a table of half the resolution on every axis is about twice as far off
    # (nearest-bin lookup converges at first order).
    from kescl.tabulate_aniso import tabulate_aniso
    coarse = tabulate_aniso(model, shape=(16, 24, 16, 12), show_progress=False, sampling="centre")
    coarse_err, _ = _relative_image_error(image(R.AnisoTableBRDF(coarse)), want, renderer.coverage())
    assert 1.6 < coarse_err / mean_err < 2.6, (coarse_err, mean_err)


def test_lower_edge_aniso_table_renders_like_its_model(small_aniso_lower_edge, small_aniso):
    from kescl.tables import AnisoTable
    from kescl.tabulate_aniso import tabulate_aniso

    model = example_model("kes")
    sc, s, lights = scene_samples("drape", width=64, spp=1)
    renderer = R.Renderer(sc)
    image = lambda src: renderer.image(renderer.shade(src, lights))
    error = lambda table: _relative_image_error(image(R.AnisoTableBRDF(table)), want, renderer.coverage())
    want = image(model)
    mean_err, p99 = error(small_aniso_lower_edge)
    assert mean_err < QUADRILINEAR_MEAN_ERR and p99 < QUADRILINEAR_P99_ERR, (mean_err, p99)
    # at least as accurate as the centre table's nearest bin, and far better than reading the
    # lower-edge samples as if they sat at the centres (the half-bin offset of a constant lookup)
    assert mean_err < error(small_aniso)[0]
    offset = AnisoTable(rgb=small_aniso_lower_edge.rgb, reciprocal=True, meta={}, sampling="centre")
    assert 5 * mean_err < error(offset)[0]
    # faster than first-order convergence: half the resolution is more than twice as far off
    coarse = tabulate_aniso(model, shape=(16, 24, 16, 12), show_progress=False)
    assert error(coarse)[0] / mean_err > 2.4


def test_tables_load_from_every_format_kescl_writes(tmp_path, satin_merl, small_aniso):
    from kescl.io.aniso import write_aniso_table
    from kescl.io.exr import write_exr_table
    from kescl.io.merl import write_merl

    write_merl(tmp_path / "t.binary", satin_merl)
    write_aniso_table(tmp_path / "t.aniso", small_aniso)
    write_exr_table(tmp_path / "t-iso.exr", satin_merl)
    write_exr_table(tmp_path / "t-aniso.exr", small_aniso)
    kw = dict(shape="sphere", width=20, spp=1)
    merl = R.render(satin_merl, **kw)
    aniso = R.render(small_aniso, **kw)
    np.testing.assert_allclose(R.render(tmp_path / "t.binary", **kw), merl, rtol=1e-5)
    np.testing.assert_allclose(R.render(tmp_path / "t-iso.exr", **kw), merl, rtol=1e-5)
    np.testing.assert_allclose(R.render(tmp_path / "t.aniso", **kw), aniso, rtol=1e-5)
    np.testing.assert_allclose(R.render(tmp_path / "t-aniso.exr", **kw), aniso, rtol=1e-5)


def test_unreadable_sources_are_one_sentence(tmp_path):
    from kescl.errors import KesclError

    junk = tmp_path / "junk.dat"
    junk.write_bytes(b"\x01\x02\x03" * 10)
    with pytest.raises(KesclError, match="neither a model file"):
        R.load_source(junk)
    with pytest.raises(KesclError, match="no such model or table"):
        R.load_source(tmp_path / "missing.json")
    from kescl.info import describe
    from kescl.io.merl import write_merl
    from kescl.tabulate import tabulate_iso

    whole = tmp_path / "whole.binary"
    write_merl(whole, tabulate_iso(example_model("ggx-aniso"), 4, show_progress=False))
    trunc = tmp_path / "trunc.binary"
    trunc.write_bytes(whole.read_bytes()[:1_000_000])
    with pytest.raises(KesclError, match="truncated") as info_says:
        describe(trunc)
    with pytest.raises(KesclError) as render_says:
        R.load_source(trunc)
    assert str(render_says.value) == str(info_says.value)            # one diagnosis for both commands
    with pytest.raises(KesclError, match="unknown shape"):
        R.render(example_model("kes"), shape="torus")
    with pytest.raises(KesclError, match="look down"):
        R.render(example_model("kes"), shape="swatch", view_dir=R.direction(math.radians(95), 0.0))


# --- images and the CLI --------------------------------------------------------------------------

def test_tone_map_is_srgb_of_the_aces_curve():
    rgb = np.array([[[0.0, 0.18, 1.0]]])
    out = R.tone_map(rgb, exposure=0.0)
    x = np.array([0.0, 0.18, 1.0])
    y = x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14)
    srgb = np.where(y <= 0.0031308, 12.92 * y, 1.055 * y ** (1 / 2.4) - 0.055)
    np.testing.assert_array_equal(out[0, 0], np.round(srgb * 255).astype(np.uint8))
    bg = R.tone_map(np.zeros((1, 1, 3)), alpha=np.zeros((1, 1)), background=(1.0, 0.0, 0.0))
    assert bg[0, 0].tolist() == [255, 0, 0]


def test_auto_exposure_is_keyed_on_the_light_so_a_diffuse_albedo_reads_as_itself():
    """A Lambertian swatch facing the light, after the render's own exposure, is its albedo (a white
    card reads CARD_WHITE); a surface brighter than that card is exposed down to MEDIAN_MAX."""
    card = MODELS["ward-aniso"]({"alpha_x": 0.2, "alpha_y": 0.2, "diffuse": [0.6, 0.3, 0.1],
                                 "specular": [0.0, 0.0, 0.0]})
    for light_rgb in ((1.0, 1.0, 1.0), (3.0, 3.0, 3.0)):
        res = R.render_layers(card, shape="swatch", width=16, spp=1, fov=0.0, light_rgb=light_rgb,
                              light_dir=np.array([0.0, 0.0, 1.0]), view_dir=R.direction(0.5, 0.3))
        lit = res.rgb[res.alpha == 1.0] * 2.0 ** res.exposure
        np.testing.assert_allclose(lit, np.broadcast_to([0.6, 0.3, 0.1], lit.shape), rtol=1e-5)
    bright = example_model("kes")                       # the satin at its grazing sheen: above the card
    res = R.render_layers(bright, shape="swatch", width=32)
    lum = (res.rgb @ R.LUMINANCE)[res.alpha > 0]
    assert res.exposure < math.log2(math.pi)
    assert np.median(lum) * 2.0 ** res.exposure == pytest.approx(R.image.MEDIAN_MAX)


def test_the_dyed_drape_reads_as_red_cloth_and_a_black_fabric_stays_black():
    """Keyed on the highlights (-1.35 EV), the dyed satin drape's darker half came out dark maroon
    (median sRGB 82, 33, 35); keyed on the light, its dye shows there, and a black fabric stays black."""
    res = R.render_layers(example_model("kes"), shape="drape", width=96, tint=R.SEED_DYE)
    covered = res.alpha == 1.0
    lum = (res.rgb @ R.LUMINANCE)[covered]
    img = R.tone_map(res.rgb, res.alpha, res.exposure)[covered].astype(int)
    r, g, b = np.median(img[lum <= np.median(lum)], axis=0)       # the darker half: the dye shows there
    assert r >= 180 and r >= 1.3 * g and r >= 1.3 * b
    black = example_model("kes")
    black = type(black)({**black.params, "diffuse": [0.0, 0.0, 0.0]})
    res = R.render_layers(black, shape="sphere", width=96)
    img = R.tone_map(res.rgb, res.alpha, res.exposure)[res.alpha == 1.0]
    assert np.median(img.max(axis=1)) < 60            # black cloth with a sheen, not grey


def test_cli_render_png_exr_and_turntable(tmp_path):
    from click.testing import CliRunner
    from PIL import Image

    from kescl.cli import main

    from kescl.presets import example_text
    model = tmp_path / "satin.json"
    model.write_text(example_text(MODELS["kes"].example_file))
    runner = CliRunner()
    res = runner.invoke(main, ["render", str(model), "-o", str(tmp_path / "p.png"), "--width", "40",
                               "--height", "30", "--exr", str(tmp_path / "p.exr"), "--spp", "2",
                               "--tint", "0.5", "0.1", "0.1", "--shape", "drape"])
    assert res.exit_code == 0, res.output
    with Image.open(tmp_path / "p.png") as im:
        assert im.size == (40, 30) and im.mode == "RGB"
        assert np.asarray(im).std() > 5
    rgb = R.read_exr_rgb(tmp_path / "p.exr")
    assert rgb.shape == (30, 40, 3) and rgb.max() > 0
    res = runner.invoke(main, ["render", str(model), "-o", str(tmp_path / "t.png"), "--width", "32",
                               "--turntable", "4", "--frames", "--spp", "1"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "t-003.png").exists()
    with Image.open(tmp_path / "t.png") as im:
        assert im.size[0] > 4 * 32
    res = runner.invoke(main, ["render", str(tmp_path / "nope.json"), "-o", str(tmp_path / "x.png")])
    assert res.exit_code == 1 and "no such model or table file" in res.output
    assert not (tmp_path / "x.png").exists()
