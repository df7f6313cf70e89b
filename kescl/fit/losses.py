"""Fitting losses (spec: formats/losses.md).

Every loss compares a transformed model value with the same transform of the
measurement, sample by sample and channel by channel:

    r_k = T(f_k) - T(m_k),        loss = (1 / M) sum_k r_k^2

over the M = 3 N (sample, channel) pairs, so the loss is a mean square and
least-squares solvers can be handed the residuals r_k / sqrt(M) directly.
``log`` (the default) uses T(f) = ln(1 + f cos theta_i): the logarithm keeps
the 1000:1 range between a satin's mirror peak and its diffuse floor from
letting the peak alone decide the fit, and the cosine weights each sample by
the reflected radiance it stands for, so grazing-incidence values near the
horizon (large BRDF, little light) do not dominate either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kescl.errors import KesclError

REL_FLOOR_FRACTION = 1e-3  # relative L2 divides by max(m, this x the mean measured value)
# Scale of the robust losses: a relative deviation of the reading. The log residual of a reading
# off by a fraction e is about e x / (1 + x), x = m cos theta_i, so each pair's scale is
# s = ROBUST_SCALE x / (1 + x): a 1 % noise counts as in the log loss, a reading off by a factor 2
# or more (a glint, dust, a saturated pixel) little, on the diffuse floor as on the peak. A fixed
# s did not do that: ln(1 + x) compresses the floor, where x ~ 0.03 turns a factor-3 outlier into
# a residual of 0.06 (with s = 0.1 the Cauchy fit's held-out error fell only 1.8x, Huber's 1.1x).
ROBUST_SCALE = 0.2


@dataclass(frozen=True)
class Loss:
    name: str
    formula: str
    robust: str | None = None   # "cauchy" or "huber": rho applied to the log residual
    floor_fraction: float | None = None   # log of x + this x mean(x) instead of 1 + x (x = m cos theta_i)

    def prepare(self, measured: np.ndarray, cos_i: np.ndarray) -> "PreparedLoss":
        """Precompute what does not change between evaluations (the measurement's transform)."""
        measured = np.asarray(measured, dtype=np.float64)
        cos_i = np.asarray(cos_i, dtype=np.float64).reshape(-1, 1)
        if self.name == "log" or self.robust or self.floor_fraction:
            scale = np.broadcast_to(np.maximum(cos_i, 0.0), measured.shape).copy()
        elif self.name == "l2":
            scale = np.ones_like(measured)
        else:  # rel
            floor = REL_FLOOR_FRACTION * float(measured.mean())
            scale = 1.0 / np.maximum(measured, floor)
        # logrel: the log's offset at the scores' floor (a fraction of the mean reading), so a
        # diffuse floor of 0.01 /sr counts in relative terms as the peak does; ln(1 + x) counts
        # readings below ~0.1 /sr as absolute errors and fits drove the diffuse to 0.
        offset = (self.floor_fraction * float(np.mean(measured * scale)) if self.floor_fraction else 1.0)
        prepared = PreparedLoss(self, scale, measured, offset)
        if self.robust:
            x = measured * scale
            x = np.maximum(x, REL_FLOOR_FRACTION * float(x.mean()))
            prepared.robust_scale = (ROBUST_SCALE * x / (1.0 + x)).ravel()
        return prepared


class PreparedLoss:
    """One loss bound to one set of measurements: residuals and loss of model values (N, 3)."""

    def __init__(self, loss: Loss, scale: np.ndarray, measured: np.ndarray, offset: float = 1.0):
        self.loss = loss
        self.scale = scale
        self.offset = offset
        self.log = loss.name == "log" or loss.robust is not None or loss.floor_fraction is not None
        self.robust = loss.robust
        self.target = self._transform(measured)
        self.m = measured.size
        self._buf = np.empty_like(measured)
        self._planes: tuple | None = None   # (scale, target, buffer, robust scale) as (3, N) planes

    def _transform(self, f: np.ndarray, out: np.ndarray | None = None, scale: np.ndarray | None = None) -> np.ndarray:
        out = np.multiply(f, self.scale if scale is None else scale, out=out)
        if self.log:
            # log(1 + x) rather than log1p: NumPy vectorises log and not log1p (5x here);
            # x >= 0, so the absolute error of the result stays at rounding level.
            np.add(out, self.offset, out=out)
            np.log(out, out=out)
        return out

    def residuals(self, f: np.ndarray) -> np.ndarray:
        """r_k as a new (N, 3) array (before a robust loss's rho)."""
        return self._transform(f) - self.target

    def __call__(self, f: np.ndarray) -> float:
        r = self._transform(f, out=self._buf)
        np.subtract(r, self.target, out=r)
        flat = r.ravel()
        if self.robust is None:
            # einsum, not np.dot: BLAS's threads wake up beside the OpenCL device's, which are still
            # spinning after the kernel, and a dot of 100k values took 12-47 ms instead of 0.3
            return float(np.einsum("i,i->", flat, flat)) / self.m
        return float(np.sum(robust_rho(flat, self.robust, self.robust_scale))) / self.m

    def of_planes(self, planes: np.ndarray) -> float:
        """The loss of model values given as (3, N) planes, float32 or float64 (the fit kernel's
        layout, kescl.cl.evaluate): the loss of ``planes.T`` without transposing it into a new
        array, the same terms (computed in float64) summed in another order."""
        if self._planes is None:
            t = lambda a: np.ascontiguousarray(a.T)  # noqa: E731
            rs = t(self.robust_scale.reshape(self.scale.shape)).ravel() if self.robust else None
            self._planes = (t(self.scale), t(self.target), np.empty(self.scale.shape[::-1]), rs)
        scale, target, buf, robust_scale = self._planes
        r = self._transform(planes, out=buf, scale=scale)
        np.subtract(r, target, out=r)
        flat = r.ravel()
        if self.robust is None:
            return float(np.einsum("i,i->", flat, flat)) / self.m   # einsum, not BLAS: see __call__
        return float(np.sum(robust_rho(flat, self.robust, robust_scale))) / self.m


def robust_rho(r: np.ndarray, kind: str, s) -> np.ndarray:
    """rho(r), equal to r^2 for |r| << s: Cauchy s^2 ln(1 + (r/s)^2), Huber r^2 or 2 s |r| - s^2."""
    if kind == "cauchy":
        return s * s * np.log1p((r / s) ** 2)
    a = np.abs(r)
    return np.where(a <= s, r * r, 2.0 * s * a - s * s)


LOSSES: dict[str, Loss] = {
    "log": Loss("log", "mean over samples and channels of (ln(1 + f cos theta_i) - ln(1 + m cos theta_i))^2"),
    "logrel": Loss("logrel", "mean over samples and channels of (ln(e + f cos theta_i) - ln(e + m cos theta_i))^2, "
                   f"e = {REL_FLOOR_FRACTION:g} mean(m cos theta_i)", floor_fraction=REL_FLOOR_FRACTION),
    "l2": Loss("l2", "mean over samples and channels of (f - m)^2"),
    "rel": Loss("rel", "mean over samples and channels of ((f - m) / max(m, 1e-3 mean(m)))^2"),
    "cauchy": Loss("cauchy", "mean over samples and channels of s^2 ln(1 + (r / s)^2), r = ln(1 + f cos theta_i) "
                   f"- ln(1 + m cos theta_i), s = {ROBUST_SCALE:g} x / (1 + x), x = max(m cos theta_i, "
                   "1e-3 mean(m cos theta_i))", robust="cauchy"),
    "huber": Loss("huber", "mean over samples and channels of r^2 where |r| <= s, else 2 s |r| - s^2; r = "
                  f"ln(1 + f cos theta_i) - ln(1 + m cos theta_i), s = {ROBUST_SCALE:g} x / (1 + x), "
                  "x = max(m cos theta_i, 1e-3 mean(m cos theta_i))", robust="huber"),
}


# The default fitting loss (formats/losses.md: why `logrel` is offered beside it, and the
# headline measured with each).
DEFAULT_LOSS = "log"


def get_loss(name: str) -> Loss:
    try:
        return LOSSES[name]
    except KeyError:
        raise KesclError(f"unknown loss '{name}'; choose one of {', '.join(LOSSES)}.") from None
