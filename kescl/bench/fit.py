"""`kescl bench fit`: run time against error of every optimizer choice, and a scipy peer.

Each choice fits the same capture with the same model, loss and start; the
objective's trace (wall seconds since the fit began, evaluations, best loss
so far) gives the time and evaluations each needed to come within
TARGET_FRACTION of the best loss any run found, and its final loss.

The peer is scipy.optimize.least_squares (trust-region reflective, 2-point
Jacobian, its default tolerances) on a float64 NumPy objective (the model's
reference implementation) over the same box coordinates, bounds, start point,
samples and loss residuals, in the same process. The summary line compares
kescl's default optimizer against it: the time each needed to reach the
loss least_squares ended with (within TARGET_FRACTION).
"""

from __future__ import annotations

import math
import time

import numpy as np

from kescl.fit import free as free_mode
from kescl.fit.fitter import prepare_fit, run_fit
from kescl.fit.space import ParameterSpace

TARGET_FRACTION = 0.01


def _first_reach(trace, target: float):
    """(seconds, evaluations) of the first trace entry at or below ``target``; (None, None) if none."""
    for t, n, loss in trace:
        if loss <= target:
            return t, n
    return None, None


def _least_squares_run(problem) -> dict:
    """scipy.optimize.least_squares on model.reference over the same box and residuals as kescl's fit."""
    from scipy.optimize import least_squares

    p = problem
    t0 = time.perf_counter()
    space = ParameterSpace(p.cls, p.params, p.free, p.per_channel)
    prepared = p.loss.prepare(p.samples.value, p.samples.wi[:, 2])
    root_m = math.sqrt(prepared.m)
    trace, state = [], {"n": 0, "best": math.inf}

    def residuals(x):
        state["n"] += 1
        r = prepared.residuals(space.model(x).reference(p.samples.wi, p.samples.wo)).ravel() / root_m
        loss = float(np.dot(r, r))
        if loss < state["best"]:
            state["best"] = loss
            trace.append((time.perf_counter() - t0, state["n"], loss))
        return r

    res = least_squares(residuals, space.encode(p.params), bounds=(0.0, 1.0), method="trf")
    wall = time.perf_counter() - t0
    return {"trace": trace, "final_loss": float(2.0 * res.cost), "evaluations": state["n"], "seconds": wall,
            "status": int(res.status), "message": res.message}


def bench_fit(captures, model_name: str, loss: str = "log", seed: int = 0, names=None,
              optimizers: list[str] | None = None, echo=None) -> list[dict]:
    """One dict per optimizer choice, one for the peer, and a summary; also passed to ``echo`` as they finish."""
    say = echo or (lambda line: None)
    choices = optimizers or free_mode.optimizer_choices()
    default = free_mode.DEFAULT_PER_MODEL.get(model_name, free_mode.DEFAULT)
    if default not in choices:
        choices = [default, *choices]
    problem = prepare_fit(captures, model_name, loss=loss, names=names)
    base = {"bench": "fit", "model": model_name, "samples": problem.samples.n, "loss_name": loss,
            "free_coordinates": sum(1 for _ in ParameterSpace(problem.cls, problem.params, problem.free,
                                                              problem.per_channel).coords)}
    # Warm-up: compile and cache the kernel, touch the reference path, so neither side pays it in a run.
    warm = prepare_fit(captures, model_name, optimizer="LN_BOBYQA", loss=loss, names=names, starts=1)
    run_fit(warm, seed, progress=False, max_time=0.2)
    problem.cls(problem.params).reference(problem.samples.wi[:8], problem.samples.wo[:8])

    runs = {}
    for spec in choices:
        prob = prepare_fit(captures, model_name, optimizer=spec, loss=loss, names=names)
        _, prov, result = run_fit(prob, seed, progress=False)
        runs[spec] = {"trace": result["trace"], "final_loss": result["loss"],
                      "evaluations": result["evaluations"], "seconds": prov["fit"]["wall_s"]}
    peer = _least_squares_run(problem)
    best = min([r["final_loss"] for r in runs.values()] + [peer["final_loss"]])
    target = best * (1.0 + TARGET_FRACTION)
    lines = []
    for spec, r in [*runs.items(), ("scipy.least_squares(trf)+numpy", peer)]:
        t, n = _first_reach(r["trace"], target)
        line = {**base, "optimizer": spec, "default": spec == default, "final_loss": r["final_loss"],
                "best_loss_all_runs": best, "seconds_to_1pct": None if t is None else round(t, 4),
                "evaluations_to_1pct": n, "seconds": round(r["seconds"], 4), "evaluations": r["evaluations"]}
        if spec.startswith("scipy"):
            line["peer"] = {"status": peer["status"], "message": peer["message"]}
        lines.append(line)
        say(line)
    ls_target = peer["final_loss"] * (1.0 + TARGET_FRACTION)
    t_kescl, n_kescl = _first_reach(runs[default]["trace"], ls_target)
    t_ls, n_ls = _first_reach(peer["trace"], ls_target)
    summary = {
        **base, "bench": "fit-summary", "default_optimizer": default,
        "least_squares_final_loss": peer["final_loss"], "target_loss": ls_target,
        "kescl_seconds_to_target": t_kescl, "kescl_evaluations_to_target": n_kescl,
        "least_squares_seconds_to_target": t_ls, "least_squares_evaluations_to_target": n_ls,
        "least_squares_seconds_total": round(peer["seconds"], 4),
        "speedup_to_target": None if not t_kescl else round(t_ls / t_kescl, 2),
        "speedup_vs_least_squares_total": None if not t_kescl else round(peer["seconds"] / t_kescl, 2),
        "kescl_default_final_loss": runs[default]["final_loss"],
    }
    lines.append(summary)
    say(summary)
    return lines


def bench_fit_command(capture: str, models: str, emit) -> None:
    """`kescl bench fit [CAPTURE]`: ``capture`` a path, or "virtual" for a fresh reduced full capture."""
    import tempfile
    from pathlib import Path

    from kescl.capture import capture_sim, read_capture

    names = [m.strip() for m in models.split(",") if m.strip()]
    if capture == "virtual":
        with tempfile.TemporaryDirectory() as tmp:
            cap = capture_sim("full", Path(tmp) / "bench.capture", seed=0, reduced=True)
        label = "virtual full-reduced capture (satin, seed 0)"
    else:
        cap, label = read_capture(capture), capture
    for name in names:
        bench_fit([cap], name, names=[label], echo=emit)
