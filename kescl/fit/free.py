"""Bounded nonlinear fitting with nlopt: a global stage polished by a local one, multi-start.

Stages (all in the unit box of :mod:`kescl.fit.space`):

1. Global (GN_CRS2_LM, G_MLSL_LDS or GN_DIRECT_L) over the parameters with RGB
   ones achromatic (one grey coordinate each: a third of the dimensions) and
   KES curve nodes held, on an even stride of at most GLOBAL_SAMPLES samples
   (finding the basin needs the shape of the data, not every sample).
2. Local (LN_BOBYQA, LN_SBPLX, or LD_LBFGS with forward-difference gradients)
   over every free coordinate, per channel, on an even stride of at most
   LOCAL_SAMPLES samples, from the best global point, the fit's starting point
   and the next best global points, each at least START_SEPARATION from the
   others (multi-start).
3. On captures larger than LOCAL_SAMPLES, a polish on all samples, with the
   local algorithm starting with small steps, of the best start's result on the
   stride and of any within POLISH_MARGIN of it, in float32 (POLISH_FLOAT32);
   then the best of them polished once more in float64, so the fit's loss and
   parameters are float64's (a caller comparing several fits asks for none,
   ``final_polish=False``, and polishes the one it keeps: :func:`polish`).
   Coarse to fine keeps most evaluations cheap.
   A misfitting model's optimum on a stride depends on
   the stride: for GGX on the 33,424-sample satin capture it lay 3-6 % of loss
   above the full optimum with 4096 samples and 0.3-0.5 % with 8192
   (measured), hence 8192, and the polish.

Stop criteria are explicit: each stage has maxeval (GLOBAL_EVALS_PER_DIM,
LOCAL_EVALS_PER_DIM per dimension), the local one ftol_rel and xtol_rel (a
local run that stops on maxeval while it leads is continued from its best
point, at most LOCAL_CONTINUATIONS times, so the cap does not end a fit that
is still descending a valley), and
a wall-clock budget ends the whole fit with a forced stop. RoundoffLimited
and forced stops return the best point seen, as does every other stop
(nlopt's generic FAILURE included).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import nlopt
import numpy as np

from kescl.errors import KesclError
from kescl.fit.losses import Loss
from kescl.fit.objective import Objective
from kescl.fit.samples import Samples
from kescl.fit.space import ParameterSpace

GLOBAL = {"GN_CRS2_LM": nlopt.GN_CRS2_LM, "G_MLSL_LDS": nlopt.G_MLSL_LDS, "GN_DIRECT_L": nlopt.GN_DIRECT_L}
LOCAL = {"LN_BOBYQA": nlopt.LN_BOBYQA, "LN_SBPLX": nlopt.LN_SBPLX, "LD_LBFGS": nlopt.LD_LBFGS}
ALIASES = {"crs2": "GN_CRS2_LM", "mlsl": "G_MLSL_LDS", "direct": "GN_DIRECT_L",
           "bobyqa": "LN_BOBYQA", "sbplx": "LN_SBPLX", "lbfgs": "LD_LBFGS"}
DEFAULT = "GN_CRS2_LM+LN_BOBYQA"
# Per-model defaults where a measurement favours another choice; none so far. In `kescl bench
# fit` on a 33,424-sample satin capture (BENCHMARKS.md) the default was the quickest to 1 % of
# the best loss for ggx-aniso and second of nine for ward-aniso (MLSL + BOBYQA led), every
# choice ended within 1e-6 (relative) of the same loss, and the SBPLX pairings were slow.
DEFAULT_PER_MODEL: dict[str, str] = {}

GLOBAL_SAMPLES = 1024      # samples the global stage sees (an even stride of the capture)
LOCAL_SAMPLES = 8192       # samples the multi-start local stage sees; a final polish sees all
POLISH_INITIAL_STEP = 0.01  # box units: the polish starts next to the local stage's optimum
COARSE_FTOL_REL = 1e-4     # local stage on a stride: its optimum lies a few % of loss off the fit's
# The polishes on all samples but the last evaluate in float32: twice the SIMD width on this CPU
# (kes-microfacet's kernel on 33,540 samples: 1.2 ms against 2.4), within 1e-5 of float64 per
# value. They stop at a relative change of POLISH_FLOAT32_FTOL_REL (rounding alone moves a float32
# loss by ~1e-8-1e-7: LOCAL_FTOL_REL would chase it), and the last polish, float64 from their best
# point, stops as every local run does. On the satin and dyed captures every model's final loss lay
# within 2e-5 (relative, above or below) of polishing in float64 throughout, the spread float64
# fits show themselves when sums are reordered at 1e-16 (BENCHMARKS.md).
POLISH_FLOAT32 = True
POLISH_FLOAT32_FTOL_REL = 1e-7
POLISH_MARGIN = 0.01       # starts within this (relative) of the best on the stride are polished too
GLOBAL_EVALS_PER_DIM = 40
LOCAL_EVALS_PER_DIM = 100
LOCAL_FTOL_REL = 1e-9
LOCAL_XTOL_REL = 1e-7
MLSL_INNER_FTOL_REL = 1e-4
DEFAULT_STARTS = 3
# A local run that ends on maxeval in the best basin so far is restarted from its best point (a
# fresh trust region), at most this many times. Long flat valleys (GGX's eta against specular:
# Fresnel nearly rescales the lobe) need 1,500+ BOBYQA evaluations on 9 coordinates; a far start
# stopped by the 100-per-dimension cap 0.2 % of loss above the truth, 2.3 % off in specular.
LOCAL_CONTINUATIONS = 3
START_SEPARATION = 0.1   # box units (max norm) between two local starts
RESULTS = {1: "SUCCESS", 2: "STOPVAL_REACHED", 3: "FTOL_REACHED", 4: "XTOL_REACHED",
           5: "MAXEVAL_REACHED", 6: "MAXTIME_REACHED", -4: "ROUNDOFF_LIMITED", -5: "FORCED_STOP"}


@dataclass(frozen=True)
class Optimizer:
    global_alg: str | None
    local_alg: str
    starts: int = DEFAULT_STARTS

    @property
    def name(self) -> str:
        return f"{self.global_alg}+{self.local_alg}" if self.global_alg else self.local_alg


def parse_optimizer(spec: str | None, model_name: str, starts: int | None = None) -> Optimizer:
    """'GLOBAL+LOCAL' or 'LOCAL' (nlopt names or the short aliases); None: the model's default."""
    spec = spec or DEFAULT_PER_MODEL.get(model_name, DEFAULT)
    parts = [ALIASES.get(p.strip().lower(), p.strip().upper()) for p in spec.split("+")]
    choices = (f"GLOBAL+LOCAL or LOCAL with GLOBAL one of {', '.join(GLOBAL)} and LOCAL one of "
               f"{', '.join(LOCAL)}")
    if len(parts) == 1 and parts[0] in LOCAL:
        g, loc = None, parts[0]
    elif len(parts) == 2 and parts[0] in GLOBAL and parts[1] in LOCAL:
        g, loc = parts
    else:
        raise KesclError(f"--optimizer '{spec}' is not {choices}.")
    n = DEFAULT_STARTS if starts is None else int(starts)
    if n < 1:
        raise KesclError("--starts must be at least 1.")
    return Optimizer(g, loc, n)


def optimizer_choices() -> list[str]:
    """Every GLOBAL+LOCAL pairing --optimizer accepts (a LOCAL alone is accepted too)."""
    return [f"{g}+{loc}" for g in GLOBAL for loc in LOCAL]


def _run(opt, objective, x0, stage: dict, deadline: float | None, running: list):
    """opt.optimize with every stop mapped to 'best point seen'; records the stage's outcome."""
    running.append(opt)
    objective.start_run()
    before = objective.evaluations
    if deadline is not None:
        opt.set_maxtime(max(deadline - time.perf_counter(), 1e-3))
    try:
        opt.optimize(np.clip(x0, 0.0, 1.0))
        stage["result"] = RESULTS.get(opt.last_optimize_result(), str(opt.last_optimize_result()))
    except nlopt.RoundoffLimited:
        stage["result"] = "ROUNDOFF_LIMITED"
    except nlopt.ForcedStop:
        stage["result"] = "FORCED_STOP"
    except nlopt.runtime_error:  # NLOPT_FAILURE, e.g. L-BFGS inside MLSL on a flat direction
        stage["result"] = "FAILURE"
    finally:
        running.pop()
    stage["evaluations"] = objective.evaluations - before
    stage["loss"] = objective.run_best_loss  # on this stage's samples


def _run_local(make_opt, objective, x0, stage: dict, deadline, running: list, promising) -> None:
    """A local run, continued from its best point while it stops on maxeval and ``promising(loss)``."""
    _run(make_opt(), objective, x0, stage, deadline, running)
    evaluations, continued = stage["evaluations"], 0
    while (stage["result"] == "MAXEVAL_REACHED" and continued < LOCAL_CONTINUATIONS
           and objective.run_best_x is not None and promising(objective.run_best_loss)
           and not (deadline is not None and time.perf_counter() > deadline)):
        continued += 1
        _run(make_opt(), objective, objective.run_best_x, stage, deadline, running)
        evaluations += stage["evaluations"]
    stage["evaluations"] = evaluations
    if continued:
        stage["continued"] = continued


def _stride(n: int, most: int) -> np.ndarray:
    return np.arange(n) if n <= most else np.linspace(0, n - 1, most).round().astype(np.int64)


def _distinct(points: list[np.ndarray], count: int) -> list[np.ndarray]:
    """The first ``count`` points (in order) at least START_SEPARATION from every earlier pick."""
    picked: list[np.ndarray] = []
    for x in points:
        if all(np.max(np.abs(x - p)) >= START_SEPARATION for p in picked):
            picked.append(x)
            if len(picked) == count:
                break
    return picked


def _local_opt(alg: str, k: int, objective, initial_step: float | None = None, ftol_rel: float | None = None):
    opt = nlopt.opt(LOCAL[alg], k)
    opt.set_lower_bounds(np.zeros(k))
    opt.set_upper_bounds(np.ones(k))
    opt.set_min_objective(objective)
    opt.set_maxeval(LOCAL_EVALS_PER_DIM * (k + 1))
    opt.set_ftol_rel(LOCAL_FTOL_REL if ftol_rel is None else ftol_rel)
    opt.set_xtol_rel(LOCAL_XTOL_REL)
    if initial_step is not None and alg != "LD_LBFGS":
        opt.set_initial_step(np.full(k, initial_step))
    return opt


class _Run:
    """One call's clock, budget and evaluation count, shared by its objectives."""

    def __init__(self, max_time: float | None, on_eval, t0: float | None):
        self.t0 = time.perf_counter() if t0 is None else t0
        self.deadline = None if max_time is None else self.t0 + max_time
        self.total = {"evaluations": 0}
        self.running: list = []  # the nlopt.opt now optimising
        self.on_eval = on_eval

    def past_deadline(self) -> bool:
        return self.deadline is not None and time.perf_counter() > self.deadline

    def watch(self, obj):
        self.total["evaluations"] += 1
        if self.on_eval is not None:
            self.on_eval(self.total["evaluations"])
        # Past the budget: ask nlopt to stop (raising from the objective is not safe in every
        # algorithm: CRS2 keeps calling with the exception pending).
        if self.running and self.past_deadline():
            self.running[-1].force_stop()
        return self.total["evaluations"]


def _final_polish(run: _Run, space, full: Objective, x0, optimizer: Optimizer, stages: list, rgb: str,
                  n_samples: int) -> None:
    full.value(x0)  # the float32 polishes' best in float64, whatever budget is left
    if run.past_deadline():
        return
    stage = {"stage": "final polish", "algorithm": optimizer.local_alg, "dimensions": space.k,
             "samples": n_samples, "rgb": rgb, "precision": full.precision}
    make = lambda: _local_opt(optimizer.local_alg, space.k, full, POLISH_INITIAL_STEP)  # noqa: E731
    _run_local(make, full, x0, stage, run.deadline, run.running, lambda loss: loss <= full.best_loss)
    stages.append(stage)


def _global_free(space: ParameterSpace) -> list[str]:
    """The parameters the global stage searches: every free one but the curve nodes."""
    return [n for n in dict.fromkeys(c.name for c in space.coords if not c.local_only)]


def _global_stage(run: _Run, model_cls, start: dict, gfree: list[str], samples: Samples, loss: Loss,
                  optimizer: Optimizer, stages: list, traces: list, objectives: list) -> list[np.ndarray]:
    """Stage 1, achromatic, curves held, on a stride of the samples: every point it evaluated (in
    its own box, :func:`_global_free` achromatic), best first."""
    gspace = ParameterSpace(model_cls, start, gfree, rgb_per_channel=False)
    index = _stride(samples.n, GLOBAL_SAMPLES)
    gobj = Objective(gspace, samples.subset(index), loss, clock=run.t0, on_eval=run.watch)
    objectives.append(gobj)
    history: list[tuple[float, np.ndarray]] = []

    def recorded(x, grad):  # every global point, for choosing distinct local starts
        fx = gobj(x, grad)
        history.append((fx, np.array(x)))
        return fx

    k = gspace.k
    opt = nlopt.opt(GLOBAL[optimizer.global_alg], k)
    opt.set_lower_bounds(np.zeros(k))
    opt.set_upper_bounds(np.ones(k))
    opt.set_min_objective(recorded)
    opt.set_maxeval(GLOBAL_EVALS_PER_DIM * (k + 1))
    if optimizer.global_alg == "G_MLSL_LDS":
        inner = nlopt.opt(LOCAL[optimizer.local_alg], k)
        inner.set_ftol_rel(MLSL_INNER_FTOL_REL)
        inner.set_maxeval(LOCAL_EVALS_PER_DIM * (k + 1) // 4)
        opt.set_local_optimizer(inner)
    stage = {"stage": "global", "algorithm": optimizer.global_alg, "dimensions": k,
             "samples": int(index.size), "rgb": "achromatic", "precision": gobj.precision}
    _run(opt, gobj, gspace.encode(start), stage, run.deadline, run.running)
    stages.append(stage)
    if index.size == samples.n:  # the global stage saw every sample: its losses are the fit's
        traces.append(gobj.trace)
    return [x for _, x in sorted(history, key=lambda t: t[0])]


def global_search(model_cls, start: dict, free: list[str], samples: Samples, loss: Loss, optimizer: Optimizer,
                  seed: int = 0, max_time: float | None = None, on_eval=None, t0: float | None = None) -> dict:
    """Stage 1 alone, for several fits to share (:func:`optimise`'s ``global_ranked``): fits of one
    model that differ only in a choice (kes-microfacet's masking) take their local starts from one
    basin search instead of one each. Returns ``ranked`` (the points, best first), its stage record
    and its evaluation and refusal counts."""
    run = _Run(max_time, on_eval, t0)
    nlopt.srand(seed)
    stages: list = []
    objectives: list = []
    gfree = _global_free(ParameterSpace(model_cls, start, free, rgb_per_channel=False))
    ranked = (_global_stage(run, model_cls, start, gfree, samples, loss, optimizer, stages, [], objectives)
              if optimizer.global_alg and gfree else [])
    return {"ranked": ranked, "stages": stages, "evaluations": run.total["evaluations"],
            "refused": sum(o.refused for o in objectives)}


def optimise(model_cls, start: dict, free: list[str], samples: Samples, loss: Loss, optimizer: Optimizer,
             seed: int = 0, rgb_per_channel: bool = True, max_time: float | None = None,
             on_eval=None, t0: float | None = None, final_polish: bool = True,
             global_ranked: list[np.ndarray] | None = None) -> dict:
    """Minimise ``loss`` over the ``free`` parameters from ``start``; returns the best parameters and a record.

    ``t0`` (a time.perf_counter() value) is the clock of the trace, by default now.
    ``final_polish=False`` leaves out stage 3's float64 polish: the result is the float32 polishes'
    best point with its float64 loss, and ``pending_polish`` says a float64 polish
    (:func:`polish`) would follow, for a caller that compares several fits and polishes the one
    it keeps. ``global_ranked``: a shared global stage's points (:func:`global_search`, over the
    same free parameters), which take the place of this fit's own.
    """
    run = _Run(max_time, on_eval, t0)
    t0, deadline, running, total = run.t0, run.deadline, run.running, run.total
    past_deadline, watch = run.past_deadline, run.watch
    rng = np.random.default_rng(seed)
    nlopt.srand(seed)
    stages = []

    space = ParameterSpace(model_cls, start, free, rgb_per_channel)
    full = Objective(space, samples, loss, clock=t0, on_eval=watch)
    if space.k == 0:
        full.value(np.zeros(0))
        return _result(space, full, stages, total, t0, "nothing is free")
    traces = [full.trace]
    objectives = [full]
    rgb = "per channel" if rgb_per_channel else "achromatic"

    # 1. Global stage: achromatic, curves held, on a stride of the samples (or a shared one's points).
    starts: list[np.ndarray] = []
    gfree = _global_free(space)
    ranked = global_ranked
    if ranked is None and optimizer.global_alg and gfree:
        ranked = _global_stage(run, model_cls, start, gfree, samples, loss, optimizer, stages, traces, objectives)
    if ranked:
        gspace = ParameterSpace(model_cls, start, gfree, rgb_per_channel=False)
        # Best global point first, then the fit's own starting point (defaults, --init: on the
        # KES correction's rugged exponents it led to a better basin than the global stage's
        # cluster for some seeds), then the next best global points.
        starts = [space.encode(gspace.decode(x)) for x in
                  _distinct(ranked[:1] + [gspace.encode(start)] + ranked[1:], optimizer.starts)]
    if not starts:
        starts = [space.encode(start)]
    while len(starts) < optimizer.starts:
        starts.append(rng.random(space.k))
    full.value(starts[0])  # the fit's loss at its first start, whatever budget is left

    # 2. Multi-start local stage, per channel, on a larger stride (all samples in small captures),
    # 3. the best starts' results polished on every sample when the stride is not all of them
    #    (see below).
    index = _stride(samples.n, LOCAL_SAMPLES)
    coarse = index.size < samples.n
    lobj = Objective(space, samples.subset(index), loss, clock=t0, on_eval=watch) if coarse else full
    # the polishes' objective: all samples, in float32 where a float64 polish follows
    pobj = Objective(space, samples, loss, clock=t0, on_eval=watch, double=False) \
        if coarse and POLISH_FLOAT32 else full
    if coarse:
        objectives.append(lobj)
    if pobj is not full:
        objectives.append(pobj)
    def polish_start(i: int, x: np.ndarray) -> None:
        stage = {"stage": f"polish {i + 1}", "algorithm": optimizer.local_alg, "dimensions": space.k,
                 "samples": samples.n, "rgb": rgb, "precision": pobj.precision}
        ftol = POLISH_FLOAT32_FTOL_REL if pobj is not full else None
        make = lambda: _local_opt(optimizer.local_alg, space.k, pobj, POLISH_INITIAL_STEP, ftol)  # noqa: E731
        _run_local(make, pobj, x, stage, deadline, running, lambda loss: loss <= pobj.best_loss)
        stages.append(stage)

    best_local = float("inf")
    coarse_results: list[tuple[float, int, np.ndarray]] = []   # each start's best on the stride
    for i, x0 in enumerate(starts):
        if past_deadline():
            break
        stage = {"stage": f"local {i + 1}", "algorithm": optimizer.local_alg, "dimensions": space.k,
                 "samples": int(index.size), "rgb": rgb, "precision": lobj.precision}
        # on a stride the optimum is only near the fit's: no need to pin it down
        make = lambda: _local_opt(optimizer.local_alg, space.k, lobj,  # noqa: E731
                                  ftol_rel=COARSE_FTOL_REL if coarse else None)
        _run_local(make, lobj, x0, stage, deadline, running, lambda loss: loss <= best_local)
        best_local = min(best_local, stage["loss"])
        stages.append(stage)
        if coarse and lobj.run_best_x is not None:
            coarse_results.append((lobj.run_best_loss, i, lobj.run_best_x))
    # Polished on all samples: the best start on the stride, and any other within POLISH_MARGIN of
    # it there (a stride's optimum lies a fraction of a percent of loss off the full one, which may
    # reorder close starts); farther ones are left (polishing every start that improved on the
    # earlier ones cost the default kes-microfacet fit of a 33,540-sample capture half of its
    # evaluations, for the same losses).
    coarse_results.sort(key=lambda t: t[0])
    for loss_i, i, x in coarse_results:
        if loss_i > coarse_results[0][0] * (1.0 + POLISH_MARGIN) or past_deadline():
            break
        polish_start(i, x)
    if coarse_results and pobj.best_x is None:   # the budget left no polish: the best start as it is
        full.value(coarse_results[0][2])
    pending = False
    if pobj is not full and pobj.best_x is not None:
        if final_polish:
            _final_polish(run, space, full, pobj.best_x, optimizer, stages, rgb, samples.n)
        else:
            full.value(pobj.best_x)  # its float64 loss, the result's
            pending = not past_deadline()
    result = _result(space, full, stages, total, t0, None, traces, objectives)
    result["pending_polish"] = pending
    return result


def polish(model_cls, start: dict, free: list[str], samples: Samples, loss: Loss, optimizer: Optimizer,
           rgb_per_channel: bool = True, max_time: float | None = None, on_eval=None,
           t0: float | None = None) -> dict:
    """Stage 3's float64 polish alone, on every sample from ``start`` (a result :func:`optimise` left
    with ``pending_polish``); the same record as optimise's."""
    run = _Run(max_time, on_eval, t0)
    space = ParameterSpace(model_cls, start, free, rgb_per_channel)
    full = Objective(space, samples, loss, clock=run.t0, on_eval=run.watch)
    stages: list = []
    if space.k == 0:
        full.value(np.zeros(0))
    else:
        _final_polish(run, space, full, space.encode(start), optimizer, stages,
                      "per channel" if rgb_per_channel else "achromatic", samples.n)
    return _result(space, full, stages, run.total, run.t0, None)


def _best_so_far(traces) -> list[tuple[float, int, float]]:
    merged, best = [], float("inf")
    for t, n, loss in sorted(e for tr in traces for e in tr):
        if loss < best:
            best = loss
            merged.append((t, n, loss))
    return merged


def _result(space, full: Objective, stages, total, t0, note, traces=(), objectives=()) -> dict:
    """The best point and the run's record; ``refused`` counts points the model would not accept."""
    if full.best_x is None:
        raise KesclError("the fit found no point where the model could be evaluated; check the "
                         "capture's values and the model's bounds.")
    return {
        "params": space.decode(full.best_x),
        "loss": full.best_loss,
        "evaluations": total["evaluations"],
        "refused": sum(o.refused for o in (objectives or [full])),
        "wall_s": time.perf_counter() - t0,
        "stages": stages,
        "trace": _best_so_far(traces or [full.trace]),  # (seconds, evaluations so far, best loss)
        "free": space.labels,
        "note": note,
    }
