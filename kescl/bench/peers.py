"""`kescl bench peers`: kescl's MERL table job against what a user would pick instead.

The job: the isotropic MERL table of ``examples/ggx-aniso.json`` and of
``examples/kes-satin.json`` (the paper form) (every
above-horizon cell that symmetry leaves distinct, averaged over the fabric
rotations), as a float32 (90, 90, 180, 3) array with the phi_d mirror filled
and cells below the horizon 0. Contenders, timed in one process, warm (one
untimed run each first), interleaved (round robin, best of ``repeats``):

* kescl: ``tabulate_iso`` (end to end) and its grid kernel alone;
* plain Dr.Jit (LLVM backend), the same formula (DrJitGGX, DrJitKES) written
  as its documentation teaches: inputs
  evaluated once, invariants (Fresnel of cos theta_d, squares) hoisted out of
  the rotation loop, the loop traced into one fused kernel, parameters opaque
  so one compiled kernel serves every model; end to end adds the scatter into
  the table and the transfer to NumPy;
* Mitsuba 3's ``roughconductor`` (GGX, ``llvm_ad_rgb``) ``eval`` on the same
  directions, rotated per rotation, summed in one fused kernel. Its formula
  differs: separable Smith masking G1(wi) G1(wo) instead of the
  height-correlated 1 / (1 + L(wi) + L(wo)); its own half vector
  normalize(wi + wo) in float32; no diffuse term (added as rho_d / pi); eval
  returns f cos(theta_o) (divided out). Fresnel: conductor Fresnel with k = 0,
  which is the dielectric one. Mitsuba has no KES BSDF: for kes the same GGX
  eval is timed as what a renderer would run instead, its values not compared;
* NumPy: the model's float64 reference on REFERENCE_CELLS random cells,
  scaled per evaluation (it is far too slow for the whole job).

Every contender's table is compared with kescl's over the cells above 1e-6 of
the peak. Rates count every rotation of the average; where psi and pi - psi
give the same values (tabulate.grid_rotations: kes, not ggx-aniso, whose Smith
term reads the directions' azimuths) kescl evaluates half of them, which its
line reports as ``rotations_evaluated``. Requires the optional extra ``peers`` (mitsuba, drjit); Dr.Jit's
LLVM backend needs a libLLVM it can load (DRJIT_LIBLLVM_PATH; LLVM 19 works,
LLVM 15 aborts), which is looked up when the variable is unset.
"""

from __future__ import annotations

import ctypes.util
import os
import time

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.models import Model
from kescl.tabulate import (IsoGridJob, _computed, azimuth_angles, computed_cells, grid_planes,
                            tabulate_iso, tabulate_iso_reference)

FLOOR_FRACTION = 1e-6
REFERENCE_CELLS = 4096
LLVM_NAMES = ("LLVM-19", "LLVM.so.19", "LLVM-18", "LLVM-17", "LLVM-16")


def _import_drjit():
    if not os.environ.get("DRJIT_LIBLLVM_PATH"):
        found = next((p for p in map(ctypes.util.find_library, LLVM_NAMES) if p), None)
        if found:
            os.environ["DRJIT_LIBLLVM_PATH"] = found
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as exc:
        raise KesclError(f"the peer benchmark needs Dr.Jit and Mitsuba 3 ({exc}); install them with "
                         "`pip install 'kescl[peers]'`.") from None
    return dr, mi


def max_rel_diff(got: np.ndarray, ref: np.ndarray) -> float:
    big = ref > FLOOR_FRACTION * ref.max()
    return float((np.abs(got - ref)[big] / ref[big]).max())


class _Geometry:
    """The job's cells as Dr.Jit arrays (evaluated once), and their table destinations."""

    def __init__(self, dr, model: Model, shape):
        from drjit.llvm import Float, UInt32

        # the same cells at the same sample points as kescl's grid kernel (partly-above cells too)
        i, j, k, th, td, pd = _computed(tuple(shape), model.iso_mirror_symmetric)
        planes = grid_planes(th, td, pd).astype(np.float32)
        (self.st, self.ct, self.sd, self.cd, self.ix, self.iy, self.ci, self.ox, self.oy,
         self.co, self.th) = [Float(p) for p in planes[:11]]
        n_td, n_pd = shape[1], shape[2]
        self.dest = UInt32(((i * n_td + j) * n_pd + k).astype(np.uint32))
        mirror = n_pd - 1 - k if model.iso_mirror_symmetric else k
        self.dest2 = UInt32(((i * n_td + j) * n_pd + mirror).astype(np.uint32))
        self.size = int(np.prod(shape)) * 3
        self.shape = shape
        dr.eval(self.st, self.ct, self.sd, self.cd, self.ix, self.iy, self.ci, self.ox, self.oy,
                self.co, self.dest, self.dest2)

    def table(self, dr, rgb) -> np.ndarray:
        """Scatter per-cell RGB into the zeroed table (and its mirror); to NumPy."""
        from drjit.llvm import Float, UInt32

        out = dr.zeros(Float, self.size)
        for ch, v in enumerate(rgb):
            dr.scatter(out, v, 3 * self.dest + UInt32(ch))
            dr.scatter(out, v, 3 * self.dest2 + UInt32(ch))
        return out.numpy().reshape(self.shape + (3,))


class _DrJitPeer:
    """A plain Dr.Jit model: the mean specular factor per cell (_specular_mean, one fused
    kernel), then rho_d / pi + rho_s times it per channel, scattered into the table."""

    name = "drjit"

    def kernel(self):
        v = self._specular_mean()
        self.dr.eval(v)
        self.dr.sync_thread()
        return v

    def table(self) -> np.ndarray:
        p = self.model.params
        s = self.kernel()
        rgb = [float(p["diffuse"][c]) / np.pi + s * float(p["specular"][c]) for c in range(3)]
        return self.geom.table(self.dr, rgb)


class DrJitGGX(_DrJitPeer):
    """Anisotropic GGX as an expert writes it in plain Dr.Jit (same formula as kescl's)."""

    def __init__(self, dr, mi, model: Model, n_azimuth: int, geom: _Geometry):
        self.dr, self.model, self.geom = dr, model, geom
        self.rot = [(float(np.cos(a)), float(np.sin(a))) for a in azimuth_angles(n_azimuth)]

    def _specular_mean(self):
        from drjit.llvm import Float

        dr, g, p = self.dr, self.geom, self.model.params
        ax, ay, eta = (dr.opaque(Float, float(p[n])) for n in ("alpha_x", "alpha_y", "eta"))
        c = dr.clip(g.cd, 0.0, 1.0)  # cos(wi.h) = cos theta_d: Fresnel once per cell
        gg = dr.sqrt(dr.maximum(eta * eta - 1.0 + c * c, 0.0))
        a, s = gg - c, gg + c
        N, M = c * s - 1.0, c * a + 1.0
        F = 0.5 * a * a * (M * M + N * N) / dr.maximum(s * s * M * M, 1e-30)
        ax2, ay2 = ax * ax, ay * ay
        st2, ct2, ci2, co2 = g.st * g.st, g.ct * g.ct, g.ci * g.ci, g.co * g.co
        acc = Float(0.0)
        for ca, sa in self.rot:  # traced: one fused kernel over every rotation
            wix, wiy = ca * g.ix - sa * g.iy, sa * g.ix + ca * g.iy
            wox, woy = ca * g.ox - sa * g.oy, sa * g.ox + ca * g.oy
            si = dr.sqrt(ci2 + ax2 * wix * wix + ay2 * wiy * wiy)
            so = dr.sqrt(co2 + ax2 * wox * wox + ay2 * woy * woy)
            q = st2 * (ca * ca / ax2 + sa * sa / ay2) + ct2
            acc += 1.0 / dr.maximum(q * q * (g.co * si + g.ci * so), 1e-30)
        return F * acc * (0.5 / np.pi / len(self.rot)) / (ax * ay)



class DrJitKES(_DrJitPeer):
    """The paper-form KES model (eq. 6) in plain Dr.Jit, as kes.cl's grid path computes it:
    per cell the node interpolation (gathers from the model's packed Bernstein tables),
    the four reciprocals and their exp, the mirror blend, the pole floor, cos 2 theta_h and
    the floored cosine product; per rotation only the orientation weights (Python floats:
    constants of the one fused kernel), a max and a reciprocal (and the leaf term when the
    model has one). The node count and scalars are opaque, so one kernel serves every
    curve set of the same form."""

    def __init__(self, dr, mi, model: Model, n_azimuth: int, geom: _Geometry):
        from drjit.llvm import Float

        from kescl.models.kes import N_TABLES, NODE0

        self.dr, self.model, self.geom = dr, model, geom
        self.rot = [(float(np.cos(a)), float(np.sin(a))) for a in azimuth_angles(n_azimuth)]
        self.p = model.pack()
        self.n = int(self.p[0])
        self.tables = Float(self.p[NODE0:NODE0 + N_TABLES * self.n].astype(np.float32))
        dr.eval(self.tables)

    def _specular_mean(self):
        from drjit.llvm import Float, UInt32

        dr, g, p = self.dr, self.geom, self.p
        op = lambda v: dr.opaque(Float, float(v))  # noqa: E731
        n = dr.opaque(UInt32, self.n)
        nint = op(self.n)
        u = dr.clip(g.th * op(p[1]), 0.0, nint)
        i = UInt32(dr.minimum(u, nint - 1.0))
        t = u - Float(i)
        s = 1.0 - t
        b = (s * s * s, 3.0 * s * s * t, 3.0 * s * t * t, t * t * t)

        def cubic(k):
            return sum(dr.gather(Float, self.tables, i + UInt32(4 * k + m) * n) * b[m] for m in range(4))

        e = [dr.exp(cubic(k)) for k in range(4)]
        x = dr.minimum(g.st * g.st * op(p[2]), 1.0)
        keep = x * (2.0 - x)
        ke = [keep * ek for ek in e]
        mix = 0.25 * (1.0 - keep) * ((e[0] + e[1]) + (e[2] + e[3]))
        floor = dr.minimum(dr.minimum(e[0], e[1]), dr.minimum(e[2], e[3])) * op(p[3])
        a = float(p[10])
        leaf = op(a) * keep * cubic(4) if a != 0.0 else None
        acc = Float(0.0)
        for ca, sa in self.rot:  # traced: one fused kernel over every rotation
            pp, mm = ca + sa, ca - sa
            w = (ca * ca * mm * pp, ca * sa * pp * pp, -(sa * sa * mm * pp), -(ca * sa * mm * mm))
            inv = dr.maximum(mix + w[0] * ke[0] + w[1] * ke[1] + w[2] * ke[2] + w[3] * ke[3], floor)
            r = dr.rcp(inv)
            if leaf is not None:
                r = r * (1.0 + leaf * abs(4.0 * ca * sa * mm * pp) ** float(p[11]))
            acc += r
        cos2h = dr.maximum((g.ct - g.st) * (g.ct + g.st), 0.0)
        return acc * (0.5 / len(self.rot)) * cos2h / dr.maximum(g.ci * g.co, op(p[13]))



class MitsubaGGX:
    """Mitsuba 3's roughconductor (GGX) eval at the same rotated directions."""

    name = "mitsuba3-roughconductor"

    def __init__(self, dr, mi, model: Model, n_azimuth: int, geom: _Geometry):
        from kescl.presets import example_model

        # Mitsuba 3 has no KES BSDF: for kes its GGX is timed on the same directions as the
        # eval a renderer would run instead, its values not compared (same_formula False)
        self.same_formula = model.name == "ggx-aniso"
        model = model if self.same_formula else example_model("ggx-aniso")
        p = model.params
        self.dr, self.mi, self.model, self.geom = dr, mi, model, geom
        self.bsdf = mi.load_dict({"type": "roughconductor", "distribution": "ggx",
                                  "alpha_u": float(p["alpha_x"]), "alpha_v": float(p["alpha_y"]),
                                  "eta": float(p["eta"]), "k": 0.0, "sample_visible": False})
        self.rot = [(float(np.cos(a)), float(np.sin(a))) for a in azimuth_angles(n_azimuth)]

    def kernel(self):
        dr, mi, g = self.dr, self.mi, self.geom
        ctx = mi.BSDFContext()
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(g.ix))
        acc = mi.Color3f(0.0)
        for ca, sa in self.rot:
            si.wi = mi.Vector3f(ca * g.ix - sa * g.iy, sa * g.ix + ca * g.iy, g.ci)
            wo = mi.Vector3f(ca * g.ox - sa * g.oy, sa * g.ox + ca * g.oy, g.co)
            acc += self.bsdf.eval(ctx, si, wo)
        v = acc / (g.co * len(self.rot))  # eval is f cos(theta_o)
        dr.eval(v)
        dr.sync_thread()
        return v

    def table(self) -> np.ndarray:
        p = self.model.params
        v = self.kernel()
        rgb = [float(p["diffuse"][c]) / np.pi + v[c] * float(p["specular"][c]) for c in range(3)]
        return self.geom.table(self.dr, rgb)


DRJIT_PEERS = {"ggx-aniso": DrJitGGX, "kes": DrJitKES}


class Kescl:
    name = "kescl"

    def __init__(self, model: Model, n_azimuth: int, shape):
        from kescl.cl.context import program_for

        self.model, self.n_azimuth, self.shape = model, n_azimuth, shape
        self.job = IsoGridJob(model, program_for(model, False, specialise=True), n_azimuth, np.float32, shape)
        self.rotations_evaluated = self.job.n_computed  # half where psi and pi - psi agree

    def kernel(self):
        self.job.run_kernel()  # one launch

    def table(self) -> np.ndarray:
        return tabulate_iso(self.model, self.n_azimuth, shape=self.shape, show_progress=False).rgb


def _timed(fn, repeats_done: list) -> None:
    t0 = time.perf_counter()
    fn()
    repeats_done.append(time.perf_counter() - t0)


def bench_peers(model: Model, name: str, n_azimuth: int | None = None, repeats: int = 5,
                shape=geo.MERL_SHAPE, seed: int = 0):
    """Yield one JSON-ready dict per contender, then a summary line with the ratios."""
    if model.name not in DRJIT_PEERS:
        raise KesclError(f"the peer benchmark has Dr.Jit versions of {' and '.join(DRJIT_PEERS)} only, "
                         f"not '{model.name}'.")
    dr, mi = _import_drjit()
    mi.set_variant("llvm_ad_rgb")
    shape = tuple(shape)
    n_azimuth = n_azimuth or 64
    i, j, k, _ = computed_cells(model, shape)
    evals = len(i) * n_azimuth
    geom = _Geometry(dr, model, shape)
    contenders = [Kescl(model, n_azimuth, shape), DRJIT_PEERS[model.name](dr, mi, model, n_azimuth, geom),
                  MitsubaGGX(dr, mi, model, n_azimuth, geom)]
    tables = {c.name: c.table() for c in contenders}  # warm-up: compile, cache, first touch
    for c in contenders:
        c.kernel()
    e2e = {c.name: [] for c in contenders}
    kern = {c.name: [] for c in contenders}
    for _ in range(repeats):  # interleaved, so load changes hit every contender alike
        for c in contenders:
            _timed(c.table, e2e[c.name])
            _timed(c.kernel, kern[c.name])

    rng = np.random.default_rng(seed)
    sel = rng.choice(len(i), size=min(REFERENCE_CELLS, len(i)), replace=False)
    ref_times = []
    for _ in range(max(1, repeats // 2)):
        t0 = time.perf_counter()
        ref = tabulate_iso_reference(model, i[sel], j[sel], k[sel], n_azimuth, shape)
        ref_times.append(time.perf_counter() - t0)
    numpy_rate = len(sel) * n_azimuth / min(ref_times)

    base = tables["kescl"]
    load = os.getloadavg()
    rates = {}
    for c in contenders:
        t_e, t_k = min(e2e[c.name]), min(kern[c.name])
        rates[c.name] = (evals / t_e, evals / t_k)
        same = getattr(c, "same_formula", True)
        yield {"contender": c.name, "model": name if same else c.model.name, "cells": int(len(i)),
               "azimuths": n_azimuth, "rotations_evaluated": getattr(c, "rotations_evaluated", n_azimuth),
               "evals": int(evals), "end_to_end_s": round(t_e, 4),
               "end_to_end_evals_per_s": round(evals / t_e),
               "kernel_s": round(t_k, 4), "kernel_evals_per_s": round(evals / t_k),
               "max_rel_diff_vs_reference": (max_rel_diff(tables[c.name][i[sel], j[sel], k[sel]], ref)
                                             if same else None),
               "max_rel_diff_vs_kescl": max_rel_diff(tables[c.name], base) if same else None}
    yield {"contender": "numpy-float64-reference", "model": name, "evals_per_s": round(numpy_rate),
           "note": f"model.reference on {len(sel)} random cells, rate per evaluation"}
    k_e, k_k = rates["kescl"]
    yield {"summary": name, "loadavg": [round(x, 2) for x in load], "repeats": repeats,
           "kescl_vs_drjit_end_to_end": round(k_e / rates["drjit"][0], 2),
           "kescl_vs_drjit_kernel": round(k_k / rates["drjit"][1], 2),
           "kescl_vs_mitsuba_end_to_end": round(k_e / rates["mitsuba3-roughconductor"][0], 2),
           "kescl_vs_mitsuba_kernel": round(k_k / rates["mitsuba3-roughconductor"][1], 2),
           "kescl_vs_numpy": round(k_e / numpy_rate, 1),
           "mitsuba_formula": "the same" if contenders[2].same_formula else "GGX (no KES BSDF in Mitsuba 3)"}


def grid_kernel_rates(names, n_azimuth: int = 64, repeats: int = 5, shape=geo.MERL_SHAPE):
    """Evaluations per second of each example model's grid kernel alone on the MERL job, and
    the machine's ceiling, measured in turn within each repeat (best of repeats for each), so
    that both see the same load."""
    from kescl.bench.ceiling import measure_ceiling
    from kescl.cl.context import program_for
    from kescl.presets import example_model

    jobs = {}
    for name in names:
        model = example_model(name)
        jobs[name] = IsoGridJob(model, program_for(model, False, specialise=True), n_azimuth, np.float32, tuple(shape))
        jobs[name].run_kernel()  # compile, warm
    best = {name: np.inf for name in names}
    ceiling = {}
    for _ in range(repeats):
        for k, v in measure_ceiling(repeats=1).items():
            ceiling[k] = max(ceiling.get(k, 0.0), v)
        for name, job in jobs.items():
            t0 = time.perf_counter()
            job.run_kernel()
            best[name] = min(best[name], time.perf_counter() - t0)
    # per rotation the kernel evaluates (half of n_azimuth where symmetry allows, grid_rotations)
    rates = {name: (job.plan.n_cells * job.n_computed / best[name], job.n_computed) for name, job in jobs.items()}
    return rates, ceiling


def grid_against_fallback(model: Model, n_azimuth: int = 64, repeats: int = 5, shape=geo.MERL_SHAPE) -> dict:
    """The whole table on the grid path against the kescl_brdf fallback (a launch per
    rotation, the table assembled on the host), interleaved: what the interface buys."""
    from kescl.cl.context import program_for
    from kescl.tabulate import _tabulate_iso_scalar

    prog, shape = program_for(model, False, specialise=True), tuple(shape)
    grid = lambda: tabulate_iso(model, n_azimuth, shape=shape, show_progress=False).rgb  # noqa: E731
    fallback = lambda: _tabulate_iso_scalar(model, prog, n_azimuth, np.float32, shape, None)  # noqa: E731
    a, b = grid(), fallback()
    t_grid, t_fallback = [], []
    for _ in range(repeats):
        _timed(grid, t_grid)
        _timed(fallback, t_fallback)
    evals = len(computed_cells(model, shape)[0]) * n_azimuth
    return {"table": model.name, "azimuths": n_azimuth, "grid_evals_per_s": round(evals / min(t_grid)),
            "fallback_evals_per_s": round(evals / min(t_fallback)),
            "grid_speedup": round(min(t_fallback) / min(t_grid), 2), "max_rel_diff": max_rel_diff(a, b)}


def bench_peers_command(emit, repeats: int = 5) -> None:
    """What `kescl bench peers` prints: the ceiling, the peers, each kernel against the ceiling."""
    from kescl.bench.ceiling import GRID_COUNTS, fraction_of_ceiling
    from kescl.presets import example_model

    load = lambda: [round(x, 2) for x in os.getloadavg()]  # noqa: E731
    emit({"loadavg": load()})
    for name in DRJIT_PEERS:
        for line in bench_peers(example_model(name), name, repeats=repeats):
            emit(line)
    for name in GRID_COUNTS:
        emit(grid_against_fallback(example_model(name), repeats=repeats))
    rates, ceiling = grid_kernel_rates(list(GRID_COUNTS), repeats=repeats)
    emit({"ceiling": "FMA, sqrt and division lane operations per second (kernels/ceiling.cl)",
          **{k: round(v) for k, v in ceiling.items()}, "loadavg": load()})
    for name, (rate, evaluated) in rates.items():
        emit({"kernel": name, "azimuths": 64, "rotations_evaluated": evaluated,
              "kernel_evals_per_s_evaluated": round(rate), **fraction_of_ceiling(name, rate, ceiling)})
