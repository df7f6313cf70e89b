"""A model's error against measured samples (spec: formats/losses.md, "Scores").

Over the M = 3 N (sample, channel) pairs of the measurement m and the model f
(evaluated by the float64 OpenCL kernel, as fitting does):

    rmse     = sqrt(mean (f - m)^2)                                   1/sr
    log_rmse = sqrt(mean (ln(1 + f cos theta_i) - ln(1 + m cos theta_i))^2)
               (the square root of the default "log" loss)
    rel_err  = sqrt(sum (f - m)^2) / sqrt(sum m^2)                     (relative RMS)

and, over the pairs whose measurement exceeds the floor
(floor = FLOOR_FRACTION x the mean measured value unless one is given; model
values below it count as the floor, so a model that predicts 0 scores a
finite error):

    median_rel_err, p90_rel_err  the median and 90th percentile of |f - m| / m
    rms_decades                  sqrt(mean log10(f / m)^2)   (decades: 0.1 = a factor 1.26)

The last three are the ones a person reads ("half the samples within x %,
nine in ten within y %"); log_rmse is the fitting loss's square root, which a
low-cos theta_i weighting and ln(1 + .) compress (0.03 for a fit whose median
error is 60 %).

Each over all samples, per orientation (psi, the half vector's azimuth folded
mod 180 degrees, to the nearest of 0, 45, 90, 135) and per incidence angle
(theta_i to the nearest multiple of INCIDENCE_BIN_DEG).
"""

from __future__ import annotations

import numpy as np

from kescl.fit.samples import Samples, pool
from kescl.fit.seed import ORIENTATIONS_DEG
from kescl.geometry import nearest_orientation, sample_angles

INCIDENCE_BIN_DEG = 15.0
FLOOR_FRACTION = 1e-3   # default floor of the relative metrics: this x the mean measured value


def default_floor(measured: np.ndarray) -> float:
    return FLOOR_FRACTION * float(np.mean(measured))


def _errors(f: np.ndarray, m: np.ndarray, cos_i: np.ndarray, floor: float) -> dict:
    d = f - m
    c = np.maximum(cos_i, 0.0)[:, None]
    dl = np.log1p(f * c) - np.log1p(m * c)
    norm = float(np.sqrt(np.sum(m * m)))
    above = m > floor
    mm, ff = m[above], np.maximum(f[above], floor)
    rel = np.abs(ff - mm) / mm
    dec = np.log10(ff / mm)
    nan = float("nan")
    return {
        "samples": int(m.shape[0]),
        "rmse": float(np.sqrt(np.mean(d * d))),
        "log_rmse": float(np.sqrt(np.mean(dl * dl))),
        "rel_err": float(np.sqrt(np.sum(d * d)) / norm) if norm > 0 else nan,
        "median_rel_err": float(np.median(rel)) if rel.size else nan,
        "p90_rel_err": float(np.percentile(rel, 90.0)) if rel.size else nan,
        "rms_decades": float(np.sqrt(np.mean(dec * dec))) if dec.size else nan,
        "pairs_above_floor": int(rel.size),
    }


def error_report(f: np.ndarray, samples: Samples, floor: float | None = None) -> dict:
    """Errors of model values f (N, 3) at ``samples``: overall, per orientation, per incidence."""
    m, ci = samples.value, samples.wi[:, 2]
    floor = default_floor(m) if floor is None else float(floor)
    out = {**_errors(f, m, ci, floor), "floor": floor}
    label = nearest_orientation(sample_angles(samples.wi, samples.wo)["psi"])
    out["per_orientation"] = {str(p): _errors(f[label == p], m[label == p], ci[label == p], floor)
                              for p in ORIENTATIONS_DEG if np.any(label == p)}
    bins = np.rint(samples.theta_i_deg / INCIDENCE_BIN_DEG) * INCIDENCE_BIN_DEG
    out["per_incidence"] = {f"{b:g}": _errors(f[bins == b], m[bins == b], ci[bins == b], floor)
                            for b in np.unique(bins)}
    return out


def score_samples(model, samples: Samples, floor: float | None = None) -> dict:
    from kescl.cl.evaluate import DirectionEvaluator

    f = DirectionEvaluator(type(model), samples.wi, samples.wo, double=True)(model.pack())
    return {"model": model.name, **error_report(f, samples, floor)}


def score_model(model, capture, floor: float | None = None) -> dict:
    """Error of ``model`` against a capture (or a list of captures): keys rmse, log_rmse, rel_err,
    median_rel_err, p90_rel_err, rms_decades (over pairs above ``floor``, 1/sr; default
    FLOOR_FRACTION x the mean measured value), floor, samples, per_orientation {psi: {...}} and
    per_incidence {theta_i: {...}}."""
    captures = capture if isinstance(capture, (list, tuple)) else [capture]
    return score_samples(model, pool(captures), floor)


def format_score(score: dict, title: str = "") -> str:
    """The score as a plain-text table (one row overall, then per orientation and incidence)."""
    head = (f"{'':<16}{'samples':>9}{'median rel':>12}{'p90 rel':>10}{'rms decades':>13}"
            f"{'rmse (1/sr)':>14}{'log_rmse':>12}{'rel_err':>10}")
    row = lambda name, e: (f"{name:<16}{e['samples']:>9}{e['median_rel_err']:>12.3g}{e['p90_rel_err']:>10.3g}"
                           f"{e['rms_decades']:>13.3g}{e['rmse']:>14.4g}{e['log_rmse']:>12.4g}"
                           f"{e['rel_err']:>10.4g}")
    lines = [title] if title else []
    lines += [f"relative errors and decades over the (sample, channel) pairs measured above "
              f"{score['floor']:.3g} 1/sr ({score['pairs_above_floor']} of {3 * score['samples']})"]
    lines += [head, row("all", score)]
    lines += [row(f"psi {k} deg", e) for k, e in score["per_orientation"].items()]
    lines += [row(f"theta_i {k} deg", e) for k, e in score["per_incidence"].items()]
    return "\n".join(lines)
