"""The OpenCL renderer: geometry pass, shading pass and resolve on the device, and its buffer pool."""

from __future__ import annotations

import functools
import math
import time
import weakref
from dataclasses import dataclass

import numpy as np

from kescl.errors import KesclError
from kescl.render.camera import _camera_basis, _drape_march, _subpixel_offsets, _view_setup
from kescl.render.drape import DRAPE_BISECTIONS, DRAPE_BUMP, DRAPE_FOLDS, DRAPE_ON_SURFACE, _drape_bound
from kescl.render.image import auto_exposure
from kescl.render.lights import card_irradiance
from kescl.render.reference import SurfaceSamples, _coverage, _dye, _hit_mask, _resolve
from kescl.render.scene import Scene
from kescl.render.sources import load_source


VIEW_FILES = ("render_view.cl",)      # the geometry passes and resolve_pixels: no model in them


class _BufferPool:
    """Device buffers handed back by finished renderers, reused by the next of the same size.

    A fresh buffer's first touch page-faults (about 10 ms per 36 MB here, as long
    as the sphere's whole geometry pass), so a turntable, a report's renders or a
    benchmark's repeats reuse them. A buffer is never shared: take() removes it
    from the pool, and only a renderer that has been freed gives its buffers back.
    """

    KEEP = 8                                # at most this many idle buffers are kept

    def __init__(self):
        self._free: list = []

    def take(self, nbytes: int):
        import pyopencl as cl

        from kescl.cl.context import get_context

        for k, buf in enumerate(self._free):
            if buf.size == nbytes:
                return self._free.pop(k)
        return cl.Buffer(get_context(), cl.mem_flags.READ_WRITE, nbytes)

    def give(self, buffers) -> None:
        self._free = (list(buffers) + self._free)[: self.KEEP]


_POOL = _BufferPool()


class Renderer:
    """One view's m = width * height * spp samples on the OpenCL device; render() and shade() light them.

    Renderer(scene) runs the geometry pass (kernels/render_view.cl) on the
    device; Renderer.from_samples(samples) uploads host geometry instead (its
    float64 twin, for tests and references). Either way the device holds the
    9 frame planes and the hit byte of every sample, zeros where the ray missed.
    """

    def __init__(self, scene, precision: str | None = None):
        import pyopencl as cl

        from kescl.cl.context import build_program, get_context, get_queue

        if isinstance(scene, SurfaceSamples):
            raise TypeError("use Renderer.from_samples for host geometry")
        sc = scene if isinstance(scene, Scene) else Scene(**scene)
        height, view, extent, dist = _view_setup(sc.shape, sc.width, sc.height, sc.view_dir, sc.fov, sc.spp)
        self._setup(sc.shape, height, sc.width, sc.spp, precision or sc.precision)
        right, up = _camera_basis(view)
        cam = np.zeros(16)
        cam[0:3], cam[3:6], cam[6:9] = right, up, view
        cam[9] = 2.0 * extent / min(self.width, self.height)
        cam[10] = 0.0 if math.isinf(dist) else dist
        cam[11], cam[12] = self.width, self.height
        ctx, q = get_context(), get_queue()
        to_dev = lambda a: cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                                     hostbuf=np.ascontiguousarray(a, dtype=self.dtype))
        args = [to_dev(cam), to_dev(_subpixel_offsets(self.spp))]
        if sc.shape == "drape":
            table = np.concatenate([[len(DRAPE_FOLDS)], np.ravel(DRAPE_FOLDS), DRAPE_BUMP])
            args += [to_dev(table), self.dtype(_drape_bound()),
                     np.uint32(_drape_march(view, extent, dist, self.width, self.height)),
                     np.uint32(DRAPE_BISECTIONS), self.dtype(DRAPE_ON_SURFACE)]
        cl.Kernel(build_program(VIEW_FILES, self.double), f"geometry_{sc.shape}")(
            q, (self.width, self.height * self.spp), None, *args, self._frame, self._hits)

    @classmethod
    def from_samples(cls, samples: SurfaceSamples, precision: str = "float32") -> "Renderer":
        import pyopencl as cl

        from kescl.cl.context import get_queue

        self = cls.__new__(cls)
        self._setup(samples.shape, samples.height, samples.width, samples.spp, precision)
        frame = np.zeros((9, self.m), dtype=self.dtype)
        frame[:, samples.sample] = samples.frame
        q = get_queue()
        cl.enqueue_copy(q, self._frame, frame)
        cl.enqueue_copy(q, self._hits, samples.hit().astype(np.uint8))
        return self

    def _setup(self, shape, height, width, spp, precision):
        self.shape, self.width, self.height, self.spp = shape, width, height, spp
        self.m = width * height * spp
        self.double = precision == "float64"
        self.dtype = np.float64 if self.double else np.float32
        size = np.dtype(self.dtype).itemsize
        self._frame, self._hits, self._acc = (_POOL.take(9 * self.m * size), _POOL.take(self.m),
                                              _POOL.take(3 * self.m * size))
        weakref.finalize(self, _POOL.give, (self._frame, self._hits, self._acc))
        self._params = (None, None)              # (source, device buffer): one-entry cache
        self._kernels = {}

    @functools.cached_property
    def sample(self) -> np.ndarray:
        """Indices of the samples that hit the surface (as SurfaceSamples.sample)."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        hit = np.empty(self.m, dtype=np.uint8)
        cl.enqueue_copy(get_queue(), hit, self._hits)
        return np.flatnonzero(hit)

    @property
    def hit(self) -> np.ndarray:
        """(m,) bool: which samples hit the surface."""
        return _hit_mask(self.sample, self.m)

    def frames(self) -> np.ndarray:
        """The 9 frame planes of the hit samples, (9, n), as the device holds them."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        out = np.empty((9, self.m), dtype=self.dtype)
        cl.enqueue_copy(get_queue(), out, self._frame)
        return out[:, self.sample]

    def _param_buffer(self, source):
        import pyopencl as cl

        from kescl.cl.context import get_context

        if self._params[0] is not source:
            p = np.ascontiguousarray(source.pack(), dtype=self.dtype)
            limit = get_context().devices[0].max_mem_alloc_size
            if p.nbytes > limit:
                raise KesclError(f"{getattr(source, 'source', 'the table')}: {p.nbytes / 2**30:.1f} GiB "
                                 f"in {np.dtype(self.dtype).name} exceeds the OpenCL device's "
                                 f"{limit / 2**30:.1f} GiB buffer limit; render a smaller table.")
            buf = cl.Buffer(get_context(), cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=p)
            self._params = (source, buf)
        return self._params[1]

    def _kernel(self, source):
        import pyopencl as cl

        from kescl.cl.context import program_for

        # One parameter set per render: the program specialised for it (its terms at zero left out).
        key = (type(source), tuple(getattr(source, "kernel_defines", ())))
        if key not in self._kernels:
            self._kernels[key] = cl.Kernel(program_for(source, self.double, specialise=True,
                                                       extra=("render.cl",)), "render_light")
        return self._kernels[key]

    def _shade_on_device(self, source, lights, orientation, tint) -> None:
        """Run the shading pass, one launch per light, into the device's acc planes."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        source = load_source(source)
        q = get_queue()
        kernel, pbuf, dt = self._kernel(source), self._param_buffer(source), self.dtype
        cl.enqueue_fill_buffer(q, self._acc, dt(0), 0, 3 * self.m * np.dtype(dt).itemsize)
        c, s = math.cos(orientation), math.sin(orientation)
        dye = _dye(tint)
        for light in lights:
            kernel(q, (self.m,), None, self._frame, np.uint32(self.m), *map(dt, light.direction),
                   *map(dt, light.irradiance), dt(c), dt(s), *map(dt, dye), pbuf, self._acc)

    def shade(self, source, lights, orientation: float = 0.0, tint=None) -> np.ndarray:
        """Radiance of the hit samples, (n, 3), in the order of ``sample``."""
        import pyopencl as cl

        from kescl.cl.context import get_queue

        self._shade_on_device(source, lights, orientation, tint)
        out = np.empty((3, self.m), dtype=self.dtype)
        cl.enqueue_copy(get_queue(), out, self._acc)
        return out[:, self.sample].T

    def render(self, source, lights, orientation: float = 0.0, tint=None) -> tuple[np.ndarray, np.ndarray]:
        """(rgb (height, width, 3), alpha (height, width)), float64, resolved on the device."""
        import pyopencl as cl

        from kescl.cl.context import build_program, get_context, get_queue

        self._shade_on_device(source, lights, orientation, tint)
        ctx, q, dt, mf = get_context(), get_queue(), self.dtype, cl.mem_flags
        pixels = self.width * self.height
        size = np.dtype(dt).itemsize
        rgb_buf = cl.Buffer(ctx, mf.WRITE_ONLY, 3 * pixels * size)
        alpha_buf = cl.Buffer(ctx, mf.WRITE_ONLY, pixels * size)
        cl.Kernel(build_program(VIEW_FILES, self.double), "resolve_pixels")(
            q, (pixels,), None, np.uint32(self.spp), self._acc, self._hits, rgb_buf, alpha_buf)
        rgb, alpha = np.empty((3, pixels), dtype=dt), np.empty(pixels, dtype=dt)
        cl.enqueue_copy(q, rgb, rgb_buf)
        cl.enqueue_copy(q, alpha, alpha_buf)
        return (rgb.T.reshape(self.height, self.width, 3).astype(np.float64),
                alpha.reshape(self.height, self.width).astype(np.float64))

    def image(self, radiance: np.ndarray) -> np.ndarray:
        """Per-hit radiance (n, 3) -> (height, width, 3) float64 on the host (render() does it on
        the device): each pixel's mean over its samples."""
        return _resolve(self.sample, radiance, self.width, self.height, self.spp)

    def coverage(self) -> np.ndarray:
        """Fraction of each pixel's samples that hit the surface: (height, width)."""
        return _coverage(self.sample, self.width, self.height, self.spp)


@dataclass
class RenderResult:
    """Linear RGB radiance (H, W, 3) and coverage alpha (H, W) of one image, and its exposure:
    auto_exposure keyed on the scene's lights (pass it to tone_map or save_png)."""

    rgb: np.ndarray
    alpha: np.ndarray
    seconds: float
    exposure: float = 0.0


def render_layers(source, **scene) -> RenderResult:
    """Render and return radiance and alpha; the keywords are :class:`Scene`'s."""
    t0 = time.perf_counter()
    sc = Scene(**scene)
    source = load_source(source)
    renderer = Renderer(sc)                   # checks the view first (an unknown shape has no light)
    lights = sc.lights()
    rgb, alpha = renderer.render(source, lights, sc.orientation, sc.tint)
    return RenderResult(rgb, alpha, time.perf_counter() - t0,
                        auto_exposure(rgb, alpha, card_irradiance(lights)))


def render(source, **scene) -> np.ndarray:
    """Linear RGB radiance (H, W, 3) of a fabric preview (background 0).

    source: a Model, a table, or a path to either; keywords: :class:`Scene`
    (shape, width, height, view_dir, light_dir, fov, spp, light_rgb, env,
    env_lights, env_scale, orientation, tint, precision).
    """
    return render_layers(source, **scene).rgb


# --- turntable ----------------------------------------------------------------------------------

def turntable(source, frames: int = 8, **scene):
    """Renders over fabric orientation psi = k 180/frames degrees, k = 0..frames-1 (a woven fabric
    repeats after 180): (list of RenderResult, list of psi in radians). One geometry serves all;
    the keywords are :class:`Scene`'s (its orientation is replaced)."""
    if frames < 1:
        raise KesclError(f"--turntable needs at least 1 frame, got {frames}.")
    sc = Scene(**scene)
    source = load_source(source)
    lights, renderer = sc.lights(), Renderer(sc)
    psis = [k * math.pi / frames for k in range(frames)]
    results = []
    for psi in psis:
        t0 = time.perf_counter()
        rgb, alpha = renderer.render(source, lights, psi, sc.tint)
        results.append(RenderResult(rgb, alpha, time.perf_counter() - t0,
                                    auto_exposure(rgb, alpha, card_irradiance(lights))))
    return results, psis
