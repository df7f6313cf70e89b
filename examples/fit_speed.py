"""Every model's fit time on one capture set, for two code trees side by side (BENCHMARKS.md, "Fit speed").

    python examples/fit_speed.py spec.capture full.capture --before OLD_TREE [--budget 300]

OLD_TREE is a checkout of the earlier code (e.g. `git archive <commit> | tar -x -C OLD_TREE`);
the other tree is the one this script belongs to. Each fit runs with the default options
(seed mode for the KES forms) in a fresh process per tree, the two trees alternating model by
model so both see the same load on a shared machine; kes-microfacet runs as `kescl fit` runs it
(masking "default": where the samples' theta_d spreads the fit tries every masking and keeps the
lowest loss) and once per masking held (fit_model's fix={"masking": ...}, in a tree whose
fits try the maskings; an older one gets it as the class default).
Every fit gets a wall-clock budget (--budget): a fit stopped by it says so ("stopped": true),
and its time is then a lower bound. One JSON line per fit, then one per model and masking
with the before/after ratio and each tree's time as a multiple of its own ggx-aniso fit.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
CASES = [("ggx-aniso", None), ("ward-aniso", None), ("ashikhmin-shirley", None), ("kes", None),
         ("kes-microfacet", "default"), ("kes-microfacet", "v-cavity"), ("kes-microfacet", "smith")]

# Run in the tree under test. A held masking is fixed (fix=) in a tree whose fitter tries the
# maskings (_choices_to_try), else set as the class's default (an older tree); the kernels (both
# precisions) are built before the clock starts.
CHILD = r"""
import dataclasses, json, sys, time
# kernels/ and examples/ from the tree under test: an editable install's finder would map the
# kescl.kernels package to the installed checkout's whichever tree PYTHONPATH names
sys.meta_path[:] = [f for f in sys.meta_path
                    if not str(getattr(f, "__module__", "")).startswith("__editable__")]
from kescl.capture import read_capture
from kescl.cl.evaluate import evaluate
from kescl.fit.fitter import fit_model
from kescl.models import get_model_class
from kescl.presets import example_model
paths, name, masking, budget = json.loads(sys.argv[1])
caps = [read_capture(p) for p in paths]
import kescl.fit.fitter as fitter
cls = get_model_class(name)
fix = None
if masking not in (None, "default"):
    cls.choices = tuple(dataclasses.replace(p, default=masking) if p.name == "masking" else p
                        for p in cls.choices)
    if hasattr(fitter, "_choices_to_try"):
        fix = {"masking": masking}
wi, wo = caps[-1].directions()
for precision in ("float64", "float32"):  # a tree's polishes may evaluate in float32
    evaluate(example_model(name), wi[:64], wo[:64], precision)
t0 = time.perf_counter()
model, prov = fit_model(caps, name, progress=False, max_time=budget, **({"fix": fix} if fix else {}))
wall = time.perf_counter() - t0
fit = prov["fit"]
stopped = any(s.get("result") in ("FORCED_STOP", "MAXTIME_REACHED") for s in fit["stages"])
print(json.dumps({"wall_s": round(wall, 2), "evaluations": fit["evaluations"], "samples": fit["samples"],
                  "loss": fit["loss"]["value"], "masking": model.params.get("masking"), "stopped": stopped,
                  "choices": fit.get("choices")}))
"""


def run(tree: Path, captures: list[str], name: str, masking: str | None, budget: float) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps([captures, name, masking, budget])],
                         env=env, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("captures", nargs="+")
    ap.add_argument("--before", required=True, type=Path, help="checkout of the earlier code")
    ap.add_argument("--budget", type=float, default=300.0, help="wall-clock budget of each fit, seconds")
    args = ap.parse_args()
    captures = [str(Path(c).resolve()) for c in args.captures]
    trees = {"before": args.before.resolve(), "after": HERE}
    results: dict[tuple, dict] = {}
    for name, masking in CASES:
        for label, tree in trees.items():
            r = run(tree, captures, name, masking, args.budget)
            # (the optimiser's global and local stages see strides of 1,024 and 8,192 samples, the
            # polish all of them: evaluations per second are the fit's, not one sample count's)
            r = {"bench": "fit-speed", "tree": label, "model": name, **r,
                 "evaluations_per_s": round(r["evaluations"] / r["wall_s"], 1)}
            results[(name, masking, label)] = r
            print(json.dumps(r), flush=True)
    for name, masking in CASES:
        b, a = results[(name, masking, "before")], results[(name, masking, "after")]
        print(json.dumps({
            "bench": "fit-speed-summary", "model": name, "masking": masking, "samples": a["samples"],
            "before_s": b["wall_s"], "after_s": a["wall_s"], "before_stopped": b["stopped"],
            "speedup": round(b["wall_s"] / a["wall_s"], 2),
            "before_x_ggx": round(b["wall_s"] / results[("ggx-aniso", None, "before")]["wall_s"], 2),
            "after_x_ggx": round(a["wall_s"] / results[("ggx-aniso", None, "after")]["wall_s"], 2),
            "after_evaluations_per_s": a["evaluations_per_s"]}), flush=True)


if __name__ == "__main__":
    main()
