"""The machine's arithmetic ceiling, measured by micro-kernels (kernels/ceiling.cl).

Lane operations per second of float32 FMA, square root and division, each in
CHAINS independent dependency chains of 16-lane vectors per work-item (so
throughput, not latency, limits), over every core PoCL uses. Run in the same
process as the kernels they bound: the machine is shared, so only ratios
from one run mean anything.
"""

from __future__ import annotations

import functools
import time

import numpy as np

CHAINS = 8  # independent chains per work-item (kernels/ceiling.cl)
LANES = 16


@functools.lru_cache(maxsize=1)
def _program():
    import pyopencl as cl

    from kescl.cl.context import get_context, kernel_source

    src = "\n".join(kernel_source(f) for f in ("common.h", "grid.h", "ceiling.cl"))
    return cl.Program(get_context(), src).build(options=["-cl-std=CL1.2"])


def measure_ceiling(work_items: int = 4096, iterations: int = 4096, repeats: int = 3) -> dict:
    """{"fma_per_s", "sqrt_per_s", "div_per_s"}: lane operations per second (best of repeats)."""
    import pyopencl as cl

    from kescl.cl.context import get_context, get_queue

    q = get_queue()
    out = cl.Buffer(get_context(), cl.mem_flags.WRITE_ONLY, work_items * LANES * 4)
    ops = work_items * LANES * CHAINS * iterations
    rates = {}
    for name in ("fma", "sqrt", "div"):
        kern = cl.Kernel(_program(), f"ceiling_{name}")
        args = (np.uint32(iterations), np.float32(0.999), np.float32(1e-3), out)
        kern(q, (work_items,), None, np.uint32(1), *args[1:])  # compile, warm
        q.finish()
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            kern(q, (work_items,), None, *args)
            q.finish()
            best = min(best, time.perf_counter() - t0)
        rates[f"{name}_per_s"] = ops / best
    return rates


# Per evaluated rotation in the rotation loop of each grid kernel (grid_terms in
# kernels/<model>.cl plus the driver's sum), counted from the source as vector
# instructions per lane: an FMA counts once (as in the ceiling), so do
# compares, selects, conversions and the AVX-512 estimates (rsqrt14, rcp14).
# k_exp's vector twin is 19 of them. "divider" counts exact square roots and
# divisions; GGX's three run on the FMA units instead (kv_sqrt_pos, kv_rcp_pos),
# so "exact_divider" says what it would need without them.
GRID_COUNTS = {
    "ggx-aniso": {"ops": 25, "divider": 0, "exact_divider": 3},
    "ward-aniso": {"ops": 25, "divider": 0, "exact_divider": 0},
    "ashikhmin-shirley": {"ops": 24, "divider": 0, "exact_divider": 0},
    # KES (the examples: no leaf term, V-cavity): four FMAs of eq. (1), the pole max,
    # kv_rcp_pos (estimate and two FMAs), the sum; the leaf term would add two
    "kes": {"ops": 9, "divider": 0, "exact_divider": 1},
    "kes-microfacet": {"ops": 9, "divider": 0, "exact_divider": 1},
}


def fraction_of_ceiling(model_name: str, evals_per_s: float, ceiling: dict) -> dict:
    """How close a grid kernel's rate comes to the FMA ceiling, and what the divider allows."""
    c = GRID_COUNTS[model_name]
    divider_rate = 2.0 / (1.0 / ceiling["sqrt_per_s"] + 1.0 / ceiling["div_per_s"])  # sqrt/div mix
    out = {"ops_per_eval": c["ops"], "divider_ops_per_eval": c["divider"],
           "ceiling_evals_per_s": round(ceiling["fma_per_s"] / c["ops"]),
           "fma_fraction": round(c["ops"] * evals_per_s / ceiling["fma_per_s"], 3)}
    if c["exact_divider"]:
        out["exact_sqrt_div_cap_evals_per_s"] = round(divider_rate / c["exact_divider"])
    return out


def raw_write_seconds(path, nbytes: int, chunk: int = 1 << 26) -> float:
    """Seconds to write nbytes of zeros to a new file in chunks and fsync it (then deleted):
    the disk's speed for the same bytes and the same end (the table writer fsyncs too)."""
    import os

    buf = bytes(chunk)
    t0 = time.perf_counter()
    try:
        with open(path, "xb") as fh:
            left = nbytes
            while left > 0:
                fh.write(buf[: min(chunk, left)])
                left -= chunk
            fh.flush()
            os.fsync(fh.fileno())
        return time.perf_counter() - t0
    finally:
        os.unlink(path)


def bench_aniso_disk(model, directory, shape=None) -> dict:
    """The full anisotropic table written by kescl against raw writes of its bytes, one run."""
    import os
    from pathlib import Path

    from kescl.io.aniso import write_aniso
    from kescl.tabulate_aniso import MOONRAY_SHAPE

    shape = tuple(shape or MOONRAY_SHAPE)
    table, raw = Path(directory) / "kescl-bench-table.bsdf", Path(directory) / "kescl-bench-raw.bin"
    t0 = time.perf_counter()
    try:
        stats = write_aniso(table, model, shape, show_progress=False)
        t_table = time.perf_counter() - t0
    finally:
        if table.exists():
            os.unlink(table)
    t_raw = raw_write_seconds(raw, stats["bytes"])
    return {"model": model.name, "shape": list(shape), "bytes": stats["bytes"],
            "cells_computed": stats["computed"], "table_s": round(t_table, 2), "raw_write_s": round(t_raw, 2),
            "table_over_raw": round(t_table / t_raw, 2), "loadavg": [round(x, 2) for x in os.getloadavg()]}


if __name__ == "__main__":  # python -m kescl.bench.ceiling DIR [MODEL]: the 6.3 GB table against the disk
    import json
    import sys

    from kescl.presets import example_model

    print(json.dumps({**measure_ceiling()}))
    print(json.dumps(bench_aniso_disk(example_model(sys.argv[2] if len(sys.argv) > 2 else "ggx-aniso"),
                                      sys.argv[1])))
