"""Error bounds of the call-free polynomials in kernels/common.h, float64 and float32.

Each helper runs in a tiny test kernel (common.h + the kernels below) and is
compared with NumPy in float64. float32 inputs are rounded to float32 before
NumPy sees them, so the bounds measure the helper, not the input rounding.
The bounds are the measured maxima with a small margin; common.h states them.
"""

from __future__ import annotations

import numpy as np
import pytest

from kescl.models.base import fresnel_dielectric

pytest.importorskip("pyopencl")

TEST_KERNELS = r"""
__kernel void t_exp(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); out[g] = k_exp(x[g]); }
__kernel void t_log(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); out[g] = k_log(x[g]); }
__kernel void t_pow(__global const REAL* x, __global const REAL* y, __global REAL* out)
{ const size_t g = get_global_id(0); out[g] = k_pow(x[g], y[g]); }
__kernel void t_atan01(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); out[g] = k_atan01(x[g]); }
__kernel void t_polar_angle(__global const REAL* r, __global const REAL* z, __global REAL* out)
{ const size_t g = get_global_id(0); out[g] = k_polar_angle(r[g], z[g]); }
__kernel void t_fresnel(__global const REAL* c, __global const REAL* eta, __global REAL* out)
{ const size_t g = get_global_id(0); out[g] = k_fresnel_dielectric(c[g], eta[g]); }
/* grid.h's vector twins, GRID_VW lanes per work-item */
__kernel void t_vexp(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); ((__global VREAL*)out)[g] = kv_exp(((__global const VREAL*)x)[g]); }
__kernel void t_vlog(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); ((__global VREAL*)out)[g] = kv_log(((__global const VREAL*)x)[g]); }
__kernel void t_vfresnel(__global const REAL* c, __global const REAL* eta, __global REAL* out)
{ const size_t g = get_global_id(0);
  ((__global VREAL*)out)[g] = kv_fresnel_dielectric(((__global const VREAL*)c)[g], eta[0]); }
__kernel void t_vsqrt_pos(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); ((__global VREAL*)out)[g] = kv_sqrt_pos(((__global const VREAL*)x)[g]); }
__kernel void t_vrcp_pos(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); ((__global VREAL*)out)[g] = kv_rcp_pos(((__global const VREAL*)x)[g]); }
__kernel void t_vsqrt(__global const REAL* x, __global REAL* out)
{ const size_t g = get_global_id(0); ((__global VREAL*)out)[g] = KV_SQRT(((__global const VREAL*)x)[g]); }
"""
VW = 16  # GRID_VW

N = 200_000


class MathKernels:
    """Runs one common.h helper element-wise at one precision."""

    def __init__(self, precision: str):
        import pyopencl as cl

        from kescl.cl.context import device_supports_double, get_context, kernel_source

        self.double = precision == "float64"
        if self.double and not device_supports_double():
            pytest.skip("the OpenCL device has no float64")
        self.dtype = np.float64 if self.double else np.float32
        src = (("#define KESCL_DOUBLE 1\n" if self.double else "") + kernel_source("common.h")
               + kernel_source("grid.h") + TEST_KERNELS)
        self.program = cl.Program(get_context(), src).build(options=["-cl-std=CL1.2"])

    def exact_input(self, a) -> np.ndarray:
        """a rounded to the kernel's precision, as float64 (what the helper really receives)."""
        return np.asarray(a, dtype=self.dtype).astype(np.float64)

    def __call__(self, name: str, *args) -> np.ndarray:
        import pyopencl as cl

        from kescl.cl.context import get_context, get_queue

        ctx, q = get_context(), get_queue()
        mf = cl.mem_flags
        bufs = [cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,
                          hostbuf=np.ascontiguousarray(a, dtype=self.dtype)) for a in args]
        out = np.empty(len(args[0]), dtype=self.dtype)
        obuf = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
        lanes = VW if name.startswith("t_v") else 1
        cl.Kernel(self.program, name)(q, (len(out) // lanes,), None, *bufs, obuf)
        cl.enqueue_copy(q, out, obuf)
        return out.astype(np.float64)


@pytest.fixture(scope="module", params=["float64", "float32"])
def km(request):
    return MathKernels(request.param)


def bound(km, double, single):
    return double if km.double else single


@pytest.fixture
def seeded_rng():
    return np.random.default_rng(20240601)


def test_exp_relative_error(km, seeded_rng):
    # The reduction r = x - n ln2 uses one rounded ln2, so the error grows
    # with |x| (~n times ln2's rounding); the constant is the polynomial's.
    a, b = bound(km, (7e-16, 4e-17), (1e-7, 4e-9))
    for lo, hi in ((-80.0, 0.0), (0.0, 40.0)):
        x = km.exact_input(seeded_rng.uniform(lo, hi, N))
        x[:2] = lo, hi
        rel = np.abs(km("t_exp", x) / np.exp(x) - 1.0)
        assert np.all(rel <= a + b * np.abs(x)), f"[{lo}, {hi}]: max rel {rel.max():.3g}"
    assert km("t_exp", np.array([0.0]))[0] == 1.0


def test_exp_clamps_instead_of_overflowing(km):
    out = km("t_exp", np.array([-1e4, -1e3, 1e3, 1e4]))
    assert np.all(np.isfinite(out)) and np.all(out > 0)


def test_log_absolute_error(km, seeded_rng):
    x = km.exact_input(10.0 ** seeded_rng.uniform(-30.0, 30.0, N))
    x[:4] = 1e-30, 1e30, 1.0, 2.0
    err = np.abs(km("t_log", x) - np.log(x)) / np.maximum(1.0, np.abs(np.log(x)))
    assert err.max() <= bound(km, 4e-16, 1.5e-7), f"max {err.max():.3g}"
    assert km("t_log", np.array([1.0]))[0] == 0.0


def test_log_of_nonpositive_is_finite(km):
    out = km("t_log", np.array([0.0, -1.0]))
    assert np.all(np.isfinite(out)) and np.all(out < -80.0)


def test_pow_relative_error(km, seeded_rng):
    x = km.exact_input(10.0 ** seeded_rng.uniform(-3.0, 3.0, N))
    y = km.exact_input(seeded_rng.uniform(-10.0, 10.0, N))
    rel = np.abs(km("t_pow", x, y) / np.power(x, y) - 1.0)
    # x^y is conditioned by |y ln x| (an error in ln x is multiplied by y).
    scaled = rel / (1.0 + np.abs(y * np.log(x)))
    assert scaled.max() <= bound(km, 5e-16, 2.5e-7), f"max {scaled.max():.3g}"


def test_pow_special_values(km):
    out = km("t_pow", np.array([0.0, 0.0, 3.0, 1.0]), np.array([2.5, 0.0, 0.0, 7.0]))
    assert out.tolist() == [0.0, 1.0, 1.0, 1.0]


def test_atan01_absolute_error(km, seeded_rng):
    x = km.exact_input(seeded_rng.uniform(0.0, 1.0, N))
    x[:3] = 0.0, 1.0, np.sqrt(2.0) - 1.0  # ends and the first reduction's switch point
    err = np.abs(km("t_atan01", x) - np.arctan(x))
    assert err.max() <= bound(km, 3e-16, 1.5e-7), f"max {err.max():.3g}"
    assert km("t_atan01", np.array([0.0]))[0] == 0.0


def test_polar_angle_absolute_error(km, seeded_rng):
    theta = seeded_rng.uniform(0.0, np.pi / 2, N)
    theta[:2] = 0.0, np.pi / 2
    r, z = km.exact_input(np.sin(theta)), km.exact_input(np.cos(theta))
    err = np.abs(km("t_polar_angle", r, z) - np.arctan2(r, z))
    assert err.max() <= bound(km, 6e-16, 3.5e-7), f"max {err.max():.3g}"


def test_fresnel_matches_numpy_reference(km, seeded_rng):
    c = km.exact_input(seeded_rng.uniform(0.0, 1.0, N))
    eta = km.exact_input(seeded_rng.uniform(1.01, 3.0, N))
    c[:2] = 0.0, 1.0
    got, ref = km("t_fresnel", c, eta), fresnel_dielectric(c, eta)
    err = np.abs(got - ref)
    assert err.max() <= bound(km, 2e-15, 7e-7), f"max abs {err.max():.3g}"
    # Relative error is worst for eta -> 1, where g - c cancels (in both codes).
    rel = err / ref
    assert rel.max() <= bound(km, 1e-13, 2e-5), f"max rel {rel.max():.3g}"
    assert np.all(got <= 1.0) and np.all(got >= 0.0)


def test_vector_twins_equal_the_scalar_helpers(km, seeded_rng):
    """kv_exp, kv_log, kv_fresnel_dielectric and KV_SQRT (grid.h) lane by lane against
    common.h's helpers: the same operations, so within an ulp (FMA contraction may differ)."""
    x = km.exact_input(seeded_rng.uniform(-80.0, 40.0, N))
    tol = 2.0 * np.finfo(km.dtype).eps
    np.testing.assert_allclose(km("t_vexp", x), km("t_exp", x), rtol=tol, atol=0)
    y = km.exact_input(10.0 ** seeded_rng.uniform(-30.0, 30.0, N))
    np.testing.assert_allclose(km("t_vlog", y), km("t_log", y), rtol=tol, atol=tol)
    np.testing.assert_array_equal(km("t_vsqrt", y), km.exact_input(np.sqrt(y)))  # correctly rounded
    c = km.exact_input(seeded_rng.uniform(0.0, 1.0, N))
    eta = np.full(N, km.exact_input(1.57))
    np.testing.assert_allclose(km("t_vfresnel", c, eta), km("t_fresnel", c, eta), rtol=4 * tol, atol=0)


def test_sqrt_and_reciprocal_on_the_fma_units(km, seeded_rng):
    """kv_sqrt_pos, kv_rcp_pos (an estimate and one Newton step in float32) over 60 decades."""
    x = km.exact_input(10.0 ** seeded_rng.uniform(-30.0, 30.0, N))
    x[:3] = 1.0, 4.0, 0.25
    for name, ref in (("t_vsqrt_pos", np.sqrt(x)), ("t_vrcp_pos", 1.0 / x)):
        rel = np.abs(km(name, x) / ref - 1.0)
        assert rel.max() <= bound(km, 2.3e-16, 1.2e-7), f"{name}: max rel {rel.max():.3g}"
