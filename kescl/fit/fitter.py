"""`fit_model`: any registry model fitted to one or more captures, seed or free mode."""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from kescl import __version__
from kescl.capture.file import utc_now
from kescl.errors import KesclError
from kescl.fit import free as free_mode
from kescl.fit.losses import DEFAULT_LOSS, get_loss
from kescl.fit.samples import pool
from kescl.fit.score import score_samples
from kescl.fit.seed import SpecularSeed, sample_angles
from kescl.models import MODELS, Model, get_model_class

MODES = ("auto", "seed", "free")
RGB_MODES = ("auto", "per-channel", "achromatic")
FRESNEL_MIN_THETA_D_SPAN_DEG = 5.0   # below this the Fresnel index only rescales (degenerate with specular)
LEAF_MIN_SIN4 = 0.1                  # samples must reach |sin 4 psi| >= this to inform the four-leaf correction
# The leaf's sharpness c (|sin 4 psi|^c, Model.leaf_shape_param) is shaped only by samples between
# the leaf's zeros and its peaks: at |sin 4 psi| = 1 the factor is 1 for every c, near 0 it is 0.
# Where fewer than LEAF_SHAPE_MIN_SHARE of the tilted samples lie in LEAF_SHAPE_BAND, c is held at
# its start. The specular-plus plan has 11 of its 188 tilted samples there (its D-optimal design,
# made at c = 50, put the leaf's poses on its peaks: 49 at |sin 4 psi| >= 0.99), and fitted free c
# went to its bound 64 on the satin, a spike that switched the correction on at those poses alone
# (loss 0.0575; held at 2, 0.0582) and left the held-out RMS decades at the 116-sample fit's
# (0.270; held at 2, 0.252). The reduced full plan has 60 % of its tilted samples in the band.
LEAF_SHAPE_BAND = (0.1, 0.9)
LEAF_SHAPE_MIN_SHARE = 0.25
# Seed mode takes the diffuse out of the curves by alternation: fit with the curves built at a
# diffuse d, rebuild them at the next d, refit (local, from the last result) until the fitted
# channel-mean diffuse g(d) and d agree within SEED_DIFFUSE_TOL. The first d is the largest the
# specular plane allows (SpecularSeed.max_diffuse), not 0: at d = 0 the curves carry the floor,
# the fit needs no diffuse and g(0) = 0 is a fixed point it never leaves (every seed-mode fit of
# kes-microfacet on specular-plus ended with diffuse 0). From above, g(d) < d and the rounds step
# down to the largest fixed point, by secant steps kept inside the bracket the rounds have found
# (plain iteration d <- g(d) closed the gap by only ~0.4x a round; the secant needs 3-5).
# Rebuilding the curves inside every evaluation (the same fixed point, one optimisation) cost a
# new normalisation of kes-microfacet's distribution per evaluation: 0.7 s -> 140 s for 116
# samples on the loaded 2-core machine.
SEED_DIFFUSE_ROUNDS = 8
SEED_DIFFUSE_TOL = 1e-4
# A model's choice (kes-microfacet's masking) is picked by the loss on samples its fit has not
# seen where the capture is small: the lowest training loss picks the value that bends furthest
# toward the samples (on dyed's 200-sample specular-plus capture, smith at training loss 0.0570
# against v-cavity's 0.0603, cross-validated 0.0797 against 0.0758; the full capture's fit is
# v-cavity). Up to CV_MAX_SAMPLES
# samples each value's fit is refitted CV_FOLDS times, each time without one fold, locally from its
# fit on all samples, and scored on that fold. Above, the training loss decides: the fit's dozen
# coordinates over thousands of samples leave its optimism far below the gaps between the values
# (plain's 5,508-sample fit: 0.0189 against 0.0230), and CV_FOLDS refits of a 33k-sample capture
# would cost more than the fit.
# On satin's specular-plus capture the folds keep smith (0.132 against v-cavity's 0.178) where the
# full capture's fit is v-cavity. That is what those poses say, not a bias a weighting undoes: 66
# of the 84 off the plane have theta_i or theta_o at 80 degrees, where smith fits the fabric
# better, and weighting each fold sample by the share of the reduced full plan's poses nearest to
# it (or of uniform direction pairs) still keeps smith (0.055 against 0.073): the plan has 5 poses
# with the larger angle at 40-60 degrees, where v-cavity fits better, and those 5 favour smith too.
CV_MAX_SAMPLES = 2000
CV_FOLDS = 5
# Where the samples' theta_d does not spread, the Fresnel index is held at its start (it only
# rescales the specular term), unless the energy budget then caps the specular below what the
# samples need: on dyed's 116 specular-plane samples, eta held at 1.57 put diffuse + specular at
# 1 in every channel and left the red peak 0.2 decades low (training loss 0.095). There the fit
# is redone with the index free, and the index then set to the smallest value at which the
# specular fits the budget (the loss does not change along that line: on the plane Fresnel and
# specular are one factor). BUDGET_BINDS: how close to the budget a channel counts as capped.
BUDGET_BINDS = 1e-6


def _next_diffuse(rounds: list[dict], top: float) -> float | None:
    """The next d toward the largest root of g(d) - d: a secant step inside the bracket so far.

    None where the first round, at the top, already fits at least that diffuse: the data want all
    the diffuse the plane allows, and the curves can give no more.
    """
    ds = [r["curves_built_at_diffuse"] for r in rounds]
    hs = [r["fitted_diffuse"] - r["curves_built_at_diffuse"] for r in rounds]
    if (rounds[-1].get("at_top") or ds[-1] >= top) and hs[-1] >= 0.0:
        return None
    hi = min([d for d, h in zip(ds, hs) if h < 0], default=max(ds))      # g(d) < d: the root lies below
    lo = max([d for d, h in zip(ds, hs) if h >= 0 and d < hi], default=0.0)  # g(0) >= 0 always
    d1, h1 = ds[-1], hs[-1]
    step = d1 + h1                                   # plain iteration after the first round
    if len(rounds) >= 2 and hs[-2] != h1 and ds[-2] != d1:
        step = d1 - h1 * (d1 - ds[-2]) / (h1 - hs[-2])
    return float(step) if math.isfinite(step) and lo < step < hi else 0.5 * (lo + hi)


def seeded_models() -> list[str]:
    """The registry models whose curves seed mode builds (Model.seed_curves)."""
    return [name for name, cls in MODELS.items() if cls.seed_curves]


def _held_by_data(cls, samples, free: list[str]) -> dict:
    """Free parameters the samples cannot determine, with the reason (they stay at their start value)."""
    ang = sample_angles(samples.wi, samples.wo)
    held = {}
    if np.ptp(ang["theta_d"]) < FRESNEL_MIN_THETA_D_SPAN_DEG:
        for name in cls.fresnel_params:
            if name in free:
                held[name] = (f"the samples' theta_d span less than {FRESNEL_MIN_THETA_D_SPAN_DEG:g} degrees "
                              f"(all near {np.median(ang['theta_d']):.0f}), where Fresnel only rescales the "
                              f"specular term")
    if any(c in free for c in cls.leaf_params):
        tilted = ang["theta_h"] > 1.0
        sin4 = np.abs(np.sin(np.radians(4.0 * ang["psi"][tilted])))
        if sin4.size == 0 or sin4.max() < LEAF_MIN_SIN4:
            for c in cls.leaf_params:
                if c in free:
                    held[c] = ("every sample lies on the four measured orientations, where the "
                               "four-leaf correction vanishes")
        elif cls.leaf_shape_param in free:
            lo, hi = LEAF_SHAPE_BAND
            share = float(np.mean((sin4 >= lo) & (sin4 <= hi)))
            if share < LEAF_SHAPE_MIN_SHARE:
                held[cls.leaf_shape_param] = (
                    f"{share:.0%} of the tilted samples have |sin 4 psi| between {lo:g} and {hi:g}, "
                    f"fewer than {LEAF_SHAPE_MIN_SHARE:.0%}: at the leaf's peaks its sharpness changes "
                    f"nothing, so the samples there cannot shape it")
    return held


def _choices_to_try(cls, samples, fix: dict, start: dict) -> tuple[dict, dict]:
    """The model's choices (masking) the fit tries, each value in turn, and those held with why.

    A choice changes the lobe's theta_d dependence (masking, like Fresnel, is a function of the
    angles to the half vector), so it is tried where the Fresnel index is fitted: where the
    samples' theta_d spreads. On the specular plane alone the start's value holds, and the
    provenance says so. A fixed choice is neither tried nor held.
    """
    open_ = [c for c in cls.choices if c.name not in fix]
    if not open_:
        return {}, {}
    if np.ptp(sample_angles(samples.wi, samples.wo)["theta_d"]) >= FRESNEL_MIN_THETA_D_SPAN_DEG:
        return {c.name: c.choices for c in open_}, {}
    return {}, {c.name: (f"'{start.get(c.name, c.default)}' (the samples' theta_d span less than "
                         f"{FRESNEL_MIN_THETA_D_SPAN_DEG:g} degrees cannot tell the choices apart)")
                for c in open_}


def _top_diffuse(cls, seed: SpecularSeed) -> float:
    """The largest channel-mean diffuse the specular plane allows, within the schema and the budget."""
    top = min(seed.max_diffuse(), {p.name: p for p in cls.schema}[cls.diffuse_param].hi)
    if cls.energy_budget and cls.energy_budget[1] == cls.diffuse_param:
        top = min(top, 0.5 * cls.energy_budget[2])  # leave the specular part room in the budget
    return top


def _start_at_top_diffuse(cls, params: dict, seed: SpecularSeed, fix: dict) -> None:
    """Start seed mode's alternation at the largest diffuse the specular plane allows."""
    top = _top_diffuse(cls, seed)
    if cls.energy_budget and cls.energy_budget[1] == cls.diffuse_param:
        name, _, total = cls.energy_budget
        if name not in fix:
            params[name] = np.minimum(np.asarray(params[name], dtype=np.float64), total - top).tolist()
    params[cls.diffuse_param] = [top] * 3


def _start_params(cls, init: Model | None, fix: dict) -> dict:
    params = {p.name: p.default for p in cls.schema}
    if init is not None:
        if init.name != cls.name:
            raise KesclError(f"--init holds a '{init.name}' model, not '{cls.name}'; start from a model "
                             f"file of the model being fitted.")
        params.update(init.to_dict()["params"])
    unknown = sorted(set(fix) - set(params) - {c.name for c in cls.choices})  # a choice can be fixed
    if unknown:
        raise KesclError(f"--fix names unknown parameter(s) {', '.join(unknown)} of model '{cls.name}'; "
                         f"known: {', '.join(sorted(params))}.")
    params.update(fix)
    return params


@dataclass
class FitProblem:
    """Everything a fit needs, settled before the optimiser starts (shared by fit_model and the benchmarks)."""

    cls: type[Model]
    mode: str
    samples: object
    params: dict             # the starting point, every parameter
    free: list[str]
    held: dict
    fix: dict
    per_channel: bool
    loss_name: str
    loss: object
    optimizer: free_mode.Optimizer
    seed_report: dict | None
    seed: SpecularSeed | None = None     # seed mode: the curves follow the fitted diffuse
    choose: dict | None = None           # choice name -> the values the fit tries (_cross_validated keeps one)
    choices_held: dict | None = None     # choice name -> the value that holds and why
    curve_seed: SpecularSeed | None = None   # seed mode: what builds the curves, alternating or not
    from_top: bool = False               # seed mode's alternation starts at the plane's largest diffuse


def prepare_fit(captures, model_name: str, mode: str = "auto", optimizer: str | None = None,
                loss: str = DEFAULT_LOSS, *, names=None, smooth: int = 0, init: Model | None = None,
                fix: dict | None = None, free: tuple[str, ...] = (), free_curves: bool = False,
                rgb: str = "auto", starts: int | None = None) -> FitProblem:
    """Validate the inputs and settle the start point and the free parameters (see :func:`fit_model`)."""
    cls = get_model_class(model_name, "fit")
    if mode not in MODES:
        raise KesclError(f"unknown fit mode '{mode}'; choose one of {', '.join(MODES)}.")
    if rgb not in RGB_MODES:
        raise KesclError(f"unknown RGB mode '{rgb}'; choose one of {', '.join(RGB_MODES)}.")
    seeded = bool(cls.seed_curves)
    if mode == "auto":
        mode = "seed" if seeded else "free"
    if mode == "seed" and not seeded:
        raise KesclError(f"seed mode builds the KES curves and applies to {' and '.join(seeded_models())} "
                         f"only; fit '{model_name}' with --mode free.")
    if free_curves and not (seeded and mode == "free"):
        raise KesclError(f"--free-curves applies to {' and '.join(seeded_models())} in --mode free only.")
    loss_fn = get_loss(loss)
    opt = free_mode.parse_optimizer(optimizer, model_name, starts)
    fix = dict(fix or {})
    samples = pool(captures, names)
    params = _start_params(cls, init, fix)

    seed_report = seed = curve_seed = None
    from_top = False
    curve_names = tuple(cls.seed_curves)
    if seeded and (mode == "seed" or params[curve_names[0]] is None):
        try:
            seed = SpecularSeed(samples, cls, smooth, {c.name: params[c.name] for c in cls.choices
                                                       if c.name in params})
        except KesclError as exc:
            if mode == "seed":
                raise
            raise KesclError(f"free mode for {model_name} starts from curves it could not build ({exc}) "
                             f"Give a specular capture, or --init a model file.") from None
        alternate = mode == "seed" and cls.diffuse_param and cls.diffuse_param not in fix
        from_top = bool(alternate and init is None)      # from the top (see SEED_DIFFUSE_ROUNDS)
        if from_top:
            _start_at_top_diffuse(cls, params, seed, fix)
        diffuse0 = float(np.mean(params[cls.diffuse_param])) if cls.diffuse_param else 0.0
        params.update(seed.curves(diffuse0, params))
        seed_report = seed.report(diffuse0)
        curve_seed = seed if mode == "seed" else None
        if not alternate:
            seed = None                                 # curves stay as built (free mode, or a fixed diffuse)
    params = cls(params, source="the fit's starting point").to_dict()["params"]

    schema = {p.name: p for p in cls.schema}
    structural = ((cls.curve_step_param,) if cls.curve_step_param else ()) + (curve_names if mode == "seed" else ())
    extra = [n for n in free if n not in schema]
    if extra:
        raise KesclError(f"--free names unknown parameter(s) {', '.join(extra)} of model '{model_name}'.")
    asked = [n for n in free if n in structural]
    if asked:
        raise KesclError(f"{', '.join(asked)} cannot be fitted in {mode} mode (the seed curves and their "
                         f"theta_h nodes come from the specular capture); use --mode free --free-curves.")
    wanted = [p.name for p in cls.schema if p.fit or p.name in free
              or (free_curves and p.name in curve_names)]
    wanted = [n for n in wanted if n not in fix and n not in structural]
    held = {k: v for k, v in _held_by_data(cls, samples, wanted).items() if k not in free}
    free_names = [n for n in wanted if n not in held]

    per_channel = rgb == "per-channel" or (rgb == "auto" and not samples.achromatic)
    coords = sum((3 if schema[n].size == 3 and per_channel else
                  len(params[n]) if schema[n].size == 0 else 1) for n in free_names)
    if 3 * samples.n <= coords:
        raise KesclError(f"{samples.n} sample(s) cannot determine {coords} free coordinates of "
                         f"'{model_name}'; give more samples or --fix some parameters.")
    choose, choices_held = _choices_to_try(cls, samples, fix, params)
    return FitProblem(cls, mode, samples, params, free_names, held, fix, per_channel, loss, loss_fn, opt,
                      seed_report, seed, choose, choices_held, curve_seed, from_top)


def _trial_start(p: FitProblem, choice: dict) -> tuple[dict, SpecularSeed | None]:
    """The start and the alternation's seed for one value of the choices (their own factor)."""
    start = {**p.params, **choice}
    cs = p.curve_seed
    built_for = {c.name: cs.choices.get(c.name, c.default) for c in p.cls.choices} if cs is not None else {}
    if cs is None or all(built_for[k] == v for k, v in choice.items()):
        return start, p.seed
    cs = SpecularSeed(p.samples, p.cls, cs.smooth, {**cs.choices, **choice})
    if p.from_top:  # this choice's own factor sets its own largest diffuse
        _start_at_top_diffuse(p.cls, start, cs, p.fix)
    start.update(cs.curves(float(np.mean(start[p.cls.diffuse_param])), start))
    return start, (cs if p.seed is not None else None)


def _loss_at(p: FitProblem, params: dict, samples) -> float:
    """The fit's loss of ``params`` on ``samples`` (a fold the parameters were not fitted on)."""
    from kescl.fit.objective import Objective
    from kescl.fit.space import ParameterSpace

    return Objective(ParameterSpace(p.cls, params, [], p.per_channel), samples, p.loss).value(np.zeros(0))


def _cross_validated(p: FitProblem, tried: list, seed: int, bar, max_time, t0) -> tuple[list | None, str, int]:
    """Each tried choice's CV_FOLDS-fold cross-validated loss, or None where the training loss decides;
    with the rule applied, in words, and the refits' evaluations.

    The folds take every CV_FOLDS-th sample, in capture order, of those the curves are not built
    from (seed mode builds them from the specular plane, so those samples stay in every fold's
    training set; a fold without them would be a different set of curves, not a refit).
    """
    n = p.samples.n
    training = "the lowest training loss"
    if n > CV_MAX_SAMPLES:
        return None, f"{training} ({n} samples, more than the {CV_MAX_SAMPLES} cross-validation applies to)", 0
    spec = p.curve_seed
    pool_ = np.flatnonzero(~spec.used) if spec is not None else np.arange(n)
    where = "off the specular plane (the curves' samples stay in every fold)" if spec is not None else ""
    if pool_.size < 2 * CV_FOLDS:
        return None, (f"{training} (only {pool_.size} samples {where or 'in all'}, too few for "
                      f"{CV_FOLDS} folds)"), 0
    if max_time is not None and time.perf_counter() - t0 > max_time:
        return None, f"{training} (the fit's --max-time was spent before cross-validation)", 0
    fold = np.arange(pool_.size) % CV_FOLDS
    local = free_mode.Optimizer(None, p.optimizer.local_alg, 1)
    losses, evaluations = [], 0
    for _, run, _ in tried:
        fitted, total = run["result"]["params"], 0.0
        for j in range(CV_FOLDS):
            out = pool_[fold == j]
            keep = np.ones(n, dtype=bool)
            keep[out] = False
            res = free_mode.optimise(p.cls, fitted, p.free, p.samples.subset(keep), p.loss, local, seed=seed,
                                     rgb_per_channel=p.per_channel, max_time=max_time,
                                     on_eval=lambda k: bar.update(1), t0=t0)
            evaluations += res["evaluations"] + 1
            total += _loss_at(p, res["params"], p.samples.subset(out)) * out.size
        losses.append(total / pool_.size)
    return losses, (f"the lowest {CV_FOLDS}-fold cross-validated loss over the {pool_.size} samples "
                    f"{where or 'of the capture'}"), evaluations


def _budget_capped(cls, params: dict) -> bool:
    """True where the energy budget caps the specular in some channel (diffuse + specular at the total)."""
    if not cls.energy_budget:
        return False
    spec_name, diff_name, total = cls.energy_budget
    used = np.asarray(params[spec_name], dtype=np.float64) + np.asarray(params[diff_name], dtype=np.float64)
    return bool(np.any(used >= total * (1.0 - BUDGET_BINDS)))


def _fresnel_lifted(p: FitProblem) -> list[str]:
    """The Fresnel parameters held because theta_d does not spread, which a capped specular frees."""
    spec_name = p.cls.energy_budget[0] if p.cls.energy_budget else None
    if spec_name is None or spec_name not in p.free:
        return []
    return [n for n in p.cls.fresnel_params if n in p.held]


def _smallest_fresnel(p: FitProblem, params: dict, name: str, start: float) -> dict:
    """``params`` with ``name`` lowered toward ``start`` as far as the budget lets the specular follow.

    The samples share one theta_d (why the index was held), so the specular term at index x is the
    fitted one times S(fitted) / S(x), S the specular term's mean at the samples with unit specular
    and no diffuse; the smallest x whose rescaled specular fits the budget, by bisection (S grows
    with the index).
    """
    cls = p.cls
    spec_name, diff_name, total = cls.energy_budget
    from kescl.cl.evaluate import DirectionEvaluator

    ev = DirectionEvaluator(cls, p.samples.wi, p.samples.wo, double=True)
    unit = {**params, spec_name: [1.0] * 3, diff_name: [0.0] * 3}
    size = {q.name: q.size for q in cls.schema}[name]
    as_param = lambda x: [x] * 3 if size == 3 else x  # noqa: E731

    def strength(x: float) -> float:
        return float(np.mean(ev(cls({**unit, name: as_param(x)}, source="the fit").pack())))

    fitted = float(np.mean(params[name]))
    spec = np.asarray(params[spec_name], dtype=np.float64)
    room = total - np.asarray(params[diff_name], dtype=np.float64)
    s_fit = strength(fitted)
    fits = lambda x: bool(np.all(spec * (s_fit / strength(x)) <= room))  # noqa: E731
    if fitted <= start or not fits(fitted):
        return params
    lo, hi = start, fitted                        # fits(hi); the bisection keeps it so
    if not fits(lo):
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    x = lo if fits(lo) else hi
    rescaled = np.minimum(spec * (s_fit / strength(x)), room)
    return {**params, name: as_param(x), spec_name: rescaled.tolist()}


def _optimise_rounds(p: FitProblem, params: dict, seed: int, bar, max_time, t0,
                     spec: SpecularSeed | None, global_ranked=None) -> dict:
    """One optimisation from ``params``; in seed mode, rounds until the curves' diffuse is the fitted one.

    Without the final float64 polish (``pending_polish`` in the result: :func:`_polish_kept`): the
    rounds and the choices compare float32-polished fits by their float64 loss, and only the fit
    kept is polished in float64 (each was polished once per round and per choice: a third to half
    of a default kes-microfacet fit's time on a 33,540-sample capture went to polishes not kept).
    ``global_ranked``: the first round's local starts from a global stage the choices share
    (free_mode.global_search) instead of its own.
    """
    opt, rounds, evaluations, refused, stages = p.optimizer, [], 0, 0, []
    built_at = float(np.mean(params[p.cls.diffuse_param])) if spec is not None else None
    free = p.free
    for r in range(SEED_DIFFUSE_ROUNDS if spec is not None else 1):
        result = free_mode.optimise(p.cls, params, p.free, p.samples, p.loss, opt, seed=seed,
                                    rgb_per_channel=p.per_channel, max_time=max_time,  # since t0
                                    on_eval=lambda n: bar.update(1), t0=t0, final_polish=False,
                                    global_ranked=global_ranked if r == 0 else None)
        evaluations += result["evaluations"]
        refused += result["refused"]
        stages += [{**st, "round": r + 1} for st in result["stages"]] if spec is not None else result["stages"]
        if spec is None:
            break
        fitted = float(np.mean(result["params"][p.cls.diffuse_param]))
        rounds.append({"curves_built_at_diffuse": built_at, "fitted_diffuse": fitted,
                       "loss": result["loss"]})
        if r == 0 and p.from_top:
            # Started at the top: said so, not re-derived (the top read again after this round
            # comes from another fixed point of Smith's factor, equal to ~1e-6, and which side
            # of it the start fell decided the branch: a 3.7x different loss on the satin)
            rounds[-1]["at_top"] = True
        if (abs(fitted - built_at) <= SEED_DIFFUSE_TOL or r + 1 == SEED_DIFFUSE_ROUNDS
                or (max_time is not None and time.perf_counter() - t0 > max_time)):
            break                                   # the result's curves are those built at built_at
        next_at = _next_diffuse(rounds, _top_diffuse(p.cls, spec))
        rest = [n for n in p.free if n != p.cls.diffuse_param]
        if next_at is None and rest:
            # the fit wants more diffuse than the curves give up: hold its colour at the curves'
            # channel mean and refit the rest, so the plane is not counted twice (diffuse + curves)
            d = np.asarray(result["params"][p.cls.diffuse_param], dtype=np.float64)
            held = {**result["params"], p.cls.diffuse_param: (d * (built_at / max(fitted, 1e-300))).tolist()}
            result = free_mode.optimise(p.cls, held, rest, p.samples, p.loss,
                                        free_mode.Optimizer(None, opt.local_alg, 1), seed=seed,
                                        rgb_per_channel=p.per_channel, max_time=max_time,
                                        on_eval=lambda n: bar.update(1), t0=t0, final_polish=False)
            free = rest
            evaluations += result["evaluations"]
            refused += result["refused"]
            stages += [{**st, "round": r + 1, "diffuse_held": True} for st in result["stages"]]
            rounds.append({"curves_built_at_diffuse": built_at, "fitted_diffuse": built_at,
                           "loss": result["loss"], "diffuse_held": True})
            break
        if next_at is None:                          # nothing else is free: the fit stands as it is
            break
        built_at = next_at
        params = {**result["params"], **spec.curves(built_at, result["params"])}
        opt = free_mode.Optimizer(None, opt.local_alg, 1)   # the basin is found: polish from there
    return {"result": result, "rounds": rounds, "built_at": built_at, "evaluations": evaluations,
            "refused": refused, "stages": stages, "free": free}


def _shared_search(p: FitProblem, trials: list, seed: int, bar, max_time, t0) -> dict | None:
    """One global stage for every value of the choices a fit tries (None where it tries one, or
    the optimiser has no global stage): the basin search on a stride finds the starts, and each
    value's fit then descends from them to its own optimum (local stages, polishes, seed rounds),
    so the values are compared at optima of their own, from the same starts. It evaluates in the
    model's ``shared_search_choices`` (else the first value tried), at that value's start."""
    if len(trials) < 2 or not p.optimizer.global_alg:
        return None
    want = p.cls.shared_search_choices
    choice, start, _ = next((t for t in trials if all(t[0].get(k, v) == v for k, v in want.items())),
                            trials[0])
    found = free_mode.global_search(p.cls, start, p.free, p.samples, p.loss, p.optimizer, seed=seed,
                                    max_time=max_time, on_eval=lambda n: bar.update(1), t0=t0)
    stages = [{**st, "shared": True, **({"round": 1} if p.seed is not None else {})} for st in found["stages"]]
    return {**found, "choice": choice, "stages": stages}


def _polish_kept(p: FitProblem, run: dict, bar, max_time, t0) -> None:
    """The float64 polish :func:`_optimise_rounds` left out, of the fit kept (in place)."""
    result = run["result"]
    if not result.get("pending_polish"):
        return
    last = run["stages"][-1] if run["stages"] else {}
    label = {k: last[k] for k in ("round", "diffuse_held") if k in last}
    polished = free_mode.polish(p.cls, result["params"], run["free"], p.samples, p.loss, p.optimizer,
                                rgb_per_channel=p.per_channel, max_time=max_time,
                                on_eval=lambda n: bar.update(1), t0=t0)
    run["evaluations"] += polished["evaluations"]
    run["refused"] += polished["refused"]
    run["stages"] += [{**st, **label} for st in polished["stages"]]
    if polished["loss"] <= result["loss"]:
        run["result"] = {**result, "params": polished["params"], "loss": polished["loss"]}
    if run["rounds"]:
        run["rounds"][-1]["loss"] = run["result"]["loss"]


def run_fit(problem: FitProblem, seed: int = 0, progress: bool = True, max_time: float | None = None,
            t0: float | None = None) -> tuple[Model, dict, dict]:
    """Optimise a prepared problem; returns the model, its provenance and the optimiser's record."""
    from kescl.progress import progress as progress_bar

    t0 = time.perf_counter() if t0 is None else t0
    p = problem
    bar = progress_bar(None, desc=f"fit {p.cls.name}", unit="eval", enabled=progress)
    names = list(p.choose or {})
    tried = []
    try:
        choices = [dict(zip(names, values)) for values in itertools.product(*(p.choose[n] for n in names))]
        trials = [(choice, *_trial_start(p, choice)) for choice in choices]
        shared = _shared_search(p, trials, seed, bar, max_time, t0)
        for choice, start, spec in trials:
            run = _optimise_rounds(p, start, seed, bar, max_time, t0, spec,
                                   shared["ranked"] if shared else None)
            tried.append((choice, run, spec))
        cv, rule, cv_evaluations = (_cross_validated(p, tried, seed, bar, max_time, t0) if len(tried) > 1
                                    else (None, "", 0))
        rank = cv if cv is not None else [r["result"]["loss"] for _, r, _ in tried]
        best = tried[int(np.argmin(rank))]         # the first of equals: the order the values are tried
        _polish_kept(p, best[1], bar, max_time, t0)
    finally:
        bar.close()
    run, spec = best[1], best[2]
    lifted, lift_note, raised, extra = _fresnel_lifted(p), {}, {}, []   # extra: the refit, index freed
    if len(lifted) == 1 and _budget_capped(p.cls, run["result"]["params"]):
        name = lifted[0]
        freed = replace(p, free=p.free + lifted, held={k: v for k, v in p.held.items() if k != name})
        start, spec_l = _trial_start(freed, best[0])
        bar = progress_bar(None, desc=f"fit {p.cls.name} ({name} freed)", unit="eval", enabled=progress)
        try:
            redo = _optimise_rounds(freed, start, seed, bar, max_time, t0, spec_l)
            _polish_kept(freed, redo, bar, max_time, t0)
        finally:
            bar.close()
        if redo["result"]["loss"] < run["result"]["loss"]:
            held_at = float(np.mean(p.params[name]))
            params = _smallest_fresnel(p, redo["result"]["params"], name, held_at)
            loss = _loss_at(p, params, p.samples)
            value = float(np.mean(params[name]))
            lift_note = {name: (f"raised from {held_at:g} to {value:.6g}, the smallest value at which the "
                                f"specular fits the energy budget (at {held_at:g} the budget capped it, loss "
                                f"{run['result']['loss']:.6g}; with {name} fitted {redo['result']['loss']:.6g}; "
                                f"theta_d does not spread, so {name} is otherwise not determined)")}
            raised = {name: {"start": held_at, "value": value, "loss_capped": run["result"]["loss"],
                             "loss_freed": redo["result"]["loss"]}}
            redo["result"] = {**redo["result"], "params": params, "loss": loss,
                              "free": [f for f in redo["result"]["free"] if not f.startswith(name)]}
            run, spec = redo, spec_l
        extra = [({**best[0], "freed": name}, redo)]
    result, rounds, built_at = run["result"], run["rounds"], run["built_at"]
    runs = [(choice, r) for choice, r, _ in tried] + extra
    if shared:   # the global stage the choices shared, first, under the values it evaluated in
        runs.insert(0, (shared["choice"], shared))
    evaluations = sum(r["evaluations"] for _, r in runs) + cv_evaluations
    refused = sum(r["refused"] for _, r in runs)
    stages = [{**st, **choice} for choice, r in runs for st in r["stages"]]
    result = {**result, "evaluations": evaluations, "refused": refused, "stages": stages}
    model = _checked_model(p.cls, result["params"])
    wall = time.perf_counter() - t0
    score = score_samples(model, p.samples)
    opt = p.optimizer
    fit = {
        "mode": p.mode,
        "model": p.cls.name,
        "captures": p.samples.sources,
        "samples": p.samples.n,
        "optimizer": {"name": opt.name, "global": opt.global_alg, "local": opt.local_alg,
                      "starts": opt.starts, "seed": seed,
                      "stop": {"global_maxeval_per_dim": free_mode.GLOBAL_EVALS_PER_DIM,
                               "local_maxeval_per_dim": free_mode.LOCAL_EVALS_PER_DIM,
                               "local_continuations": free_mode.LOCAL_CONTINUATIONS,
                               "local_ftol_rel": free_mode.LOCAL_FTOL_REL,
                               "local_xtol_rel": free_mode.LOCAL_XTOL_REL,
                               "max_time_s": max_time}},
        "loss": {"name": p.loss_name, "formula": p.loss.formula, "value": result["loss"]},
        "evaluations": result["evaluations"],
        "refused_evaluations": result["refused"],
        "wall_s": round(wall, 3),
        "rgb": "per channel" if p.per_channel else "achromatic",
        "free": result["free"],
        "fixed": sorted(p.fix),
        "held": {**p.held, **(p.choices_held or {}), **lift_note},
        "stages": result["stages"],
        "error": {k: score[k] for k in ("rmse", "log_rmse", "rel_err", "median_rel_err", "p90_rel_err",
                                        "rms_decades", "floor", "per_orientation", "per_incidence")},
    }
    if len(tried) > 1:     # the choices tried, each with its loss, and the rule that kept one
        fit["choices"] = [{**choice, "loss": r["result"]["loss"],
                           **({"cv_loss": cv[k]} if cv is not None else {})}
                          for k, (choice, r, _) in enumerate(tried)]
        fit["choice_rule"] = rule
    if raised:             # a held Fresnel index the energy budget raised, with both losses
        fit["raised"] = raised
    if result["note"]:
        fit["note"] = result["note"]
    if spec is not None:   # the curves as written: built at the diffuse of the last round's start
        fit["seed_curves"] = {**spec.report(built_at), "diffuse_rounds": rounds}
    elif p.seed_report is not None:
        fit["seed_curves"] = p.seed_report
    if hasattr(model, "poles"):
        fit["poles_theta_h_deg"] = model.poles().tolist()
    return model, {"kescl": __version__, "created": utc_now(), "fit": fit}, result


def fit_model(captures, model_name: str, mode: str = "auto", optimizer: str | None = None,
              loss: str = DEFAULT_LOSS, seed: int = 0, progress: bool = True, *, names=None, smooth: int = 0,
              init: Model | None = None, fix: dict | None = None, free: tuple[str, ...] = (),
              free_curves: bool = False, rgb: str = "auto", starts: int | None = None,
              max_time: float | None = None) -> tuple[Model, dict]:
    """Fit ``model_name`` to ``captures``; returns the model and its provenance (formats/losses.md).

    mode: "seed" (models that declare ``seed_curves``: the four curves from the
    specular-plane samples less the fitted diffuse, the rest fitted), "free"
    (every fit=True parameter, plus ``free`` and, with ``free_curves``, the
    curves), "auto" (seed where the model has seed curves, else free). ``fix`` holds parameters at given values;
    ``init`` gives the starting point; ``names`` label the captures in
    messages and provenance.
    """
    t0 = time.perf_counter()
    problem = prepare_fit(captures, model_name, mode, optimizer, loss, names=names, smooth=smooth, init=init,
                          fix=fix, free=free, free_curves=free_curves, rgb=rgb, starts=starts)
    model, provenance, _ = run_fit(problem, seed, progress, max_time, t0)
    return model, provenance


def _checked_model(cls, params: dict) -> Model:
    """The fitted model, re-validated: never NaN, never outside the schema bounds."""
    model = cls(params, source="the fitted model")
    for p in cls.schema:
        v = np.asarray(model.params[p.name], dtype=np.float64)
        if not (np.all(np.isfinite(v)) and np.all(v >= p.lo) and np.all(v <= p.hi)):
            raise KesclError(f"the fit produced an invalid '{p.name}' ({v.tolist()}); please report this.")
    return model


__all__ = ["fit_model", "prepare_fit", "run_fit", "FitProblem", "MODES", "seeded_models"]
