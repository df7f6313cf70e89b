"""`kescl bench render`: the OpenCL preview renderer against its float64 NumPy twin, in one run."""

from __future__ import annotations

import time

import numpy as np

from kescl.render import Renderer, Scene, reference_radiance, render


def bench_render(model, name: str, width: int = 512, shape: str = "sphere", spp: int = 4,
                 precision: str = "float32", repeats: int = 3) -> dict:
    """One light over a width x width view (spp samples per pixel, the CLI's default preview): OpenCL
    against the float64 NumPy reference for the same samples, in one run.

    Every time is the best of ``repeats`` (the box is shared; the best run is
    the least disturbed), after a warm-up render that compiles: "render_seconds"
    a whole render() call (geometry pass, shading pass, resolve, read-back),
    "reference_render_seconds" its float64 NumPy twin (surface_samples,
    reference_radiance, resolve) for the same pixels; "seconds" the shading
    pass alone and "reference_seconds" reference_radiance alone. Errors
    compare the two pipelines' radiance on the samples both hit, above 1e-6
    of the peak.
    """
    from kescl.cl.context import get_queue

    def best(fn):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        return min(times), out

    sc = Scene(shape=shape, width=width, spp=spp, precision=precision)
    lights = sc.lights()
    render(model, shape=shape, width=width, spp=spp, precision=precision)    # warm-up: build, cache
    t_render, _ = best(lambda: render(model, shape=shape, width=width, spp=spp, precision=precision))
    renderer = Renderer(sc)
    t_cl, _ = best(lambda: (renderer._shade_on_device(model, lights, 0.0, None), get_queue().finish()))
    got = renderer.shade(model, lights)

    def reference_render():
        s = sc.samples()
        return s, s.resolve(reference_radiance(model, s, lights))

    t_ref_render, (samples, _) = best(reference_render)
    t_ref, ref = best(lambda: reference_radiance(model, samples, lights))
    both = renderer.hit & samples.hit()
    want_all, got_all = np.zeros((renderer.m, 3)), np.zeros((renderer.m, 3))
    want_all[samples.sample], got_all[renderer.sample] = ref, got
    got, want = got_all[both], want_all[both]
    floor = 1e-6 * float(want.max())
    big = want > floor
    rel = np.abs(got - want)[big] / want[big]
    return {
        "name": name, "model": getattr(model, "name", "table"), "shape": shape,
        "pixels": width * width, "spp": spp, "samples": renderer.m, "hits": int(len(renderer.sample)),
        "precision": precision,
        "render_seconds": round(t_render, 4), "reference_render_seconds": round(t_ref_render, 4),
        "render_speedup": round(t_ref_render / t_render, 1),
        "seconds": round(t_cl, 4), "reference_seconds": round(t_ref, 4), "speedup": round(t_ref / t_cl, 1),
        "hit_mismatch": int(np.sum(renderer.hit != samples.hit())),
        "max_rel_err": float(rel.max()) if rel.size else 0.0,
        "p999_rel_err": float(np.percentile(rel, 99.9)) if rel.size else 0.0,
        "floor": floor,
    }
