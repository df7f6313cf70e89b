"""A model's error against measured samples (spec: formats/losses.md, "Scores").

Over the M = 3 N (sample, channel) pairs of the measurement m and the model f
(evaluated by the float64 OpenCL kernel, as fitting does):

    rmse     = sqrt(mean (f - m)^2)                                   1/sr
    log_rmse = sqrt(mean (ln(1 + f cos theta_i) - ln(1 + m cos theta_i))^2)
               (the square root of the default "log" loss)
    rel_err  = sqrt(sum (f - m)^2) / sqrt(sum m^2)                     (relative RMS)

each over all samples, per orientation (psi, the half vector's azimuth folded
mod 180 degrees, to the nearest of 0, 45, 90, 135) and per incidence angle
(theta_i to the nearest multiple of INCIDENCE_BIN_DEG).
"""

from __future__ import annotations

import numpy as np

from kescl.fit.samples import Samples, pool
from kescl.geometry import nearest_orientation, sample_angles
from kescl.models.kes import ORIENTATIONS_DEG

INCIDENCE_BIN_DEG = 15.0


def _errors(f: np.ndarray, m: np.ndarray, cos_i: np.ndarray) -> dict:
    d = f - m
    c = np.maximum(cos_i, 0.0)[:, None]
    dl = np.log1p(f * c) - np.log1p(m * c)
    norm = float(np.sqrt(np.sum(m * m)))
    return {
        "samples": int(m.shape[0]),
        "rmse": float(np.sqrt(np.mean(d * d))),
        "log_rmse": float(np.sqrt(np.mean(dl * dl))),
        "rel_err": float(np.sqrt(np.sum(d * d)) / norm) if norm > 0 else float("nan"),
    }


def error_report(f: np.ndarray, samples: Samples) -> dict:
    """Errors of model values f (N, 3) at ``samples``: overall, per orientation, per incidence."""
    m, ci = samples.value, samples.wi[:, 2]
    out = _errors(f, m, ci)
    label = nearest_orientation(sample_angles(samples.wi, samples.wo)["psi"])
    out["per_orientation"] = {str(p): _errors(f[label == p], m[label == p], ci[label == p])
                              for p in ORIENTATIONS_DEG if np.any(label == p)}
    bins = np.rint(samples.theta_i_deg / INCIDENCE_BIN_DEG) * INCIDENCE_BIN_DEG
    out["per_incidence"] = {f"{b:g}": _errors(f[bins == b], m[bins == b], ci[bins == b])
                            for b in np.unique(bins)}
    return out


def score_samples(model, samples: Samples) -> dict:
    from kescl.cl.evaluate import DirectionEvaluator

    f = DirectionEvaluator(type(model), samples.wi, samples.wo, double=True)(model.pack())
    return {"model": model.name, **error_report(f, samples)}


def score_model(model, capture) -> dict:
    """Error of ``model`` against a capture (or a list of captures): keys rmse, log_rmse, rel_err,
    samples, per_orientation {psi: {...}} and per_incidence {theta_i: {...}}."""
    captures = capture if isinstance(capture, (list, tuple)) else [capture]
    return score_samples(model, pool(captures))


def format_score(score: dict, title: str = "") -> str:
    """The score as a plain-text table (one row overall, then per orientation and incidence)."""
    head = f"{'':<16}{'samples':>9}{'rmse (1/sr)':>14}{'log_rmse':>12}{'rel_err':>10}"
    row = lambda name, e: (f"{name:<16}{e['samples']:>9}{e['rmse']:>14.4g}{e['log_rmse']:>12.4g}"
                           f"{e['rel_err']:>10.4g}")
    lines = [title] if title else []
    lines += [head, row("all", score)]
    lines += [row(f"psi {k} deg", e) for k, e in score["per_orientation"].items()]
    lines += [row(f"theta_i {k} deg", e) for k, e in score["per_incidence"].items()]
    return "\n".join(lines)
