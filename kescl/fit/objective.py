"""The fitting objective: a point of the parameter box -> loss, evaluated by the OpenCL kernels.

The model is evaluated at the samples' directions by the same kernel that
tabulates (:class:`~kescl.cl.evaluate.DirectionEvaluator`: directions stay on
the device, only the packed parameters go up per call), in float64 unless
asked for float32 (the optimiser's polishes before its last: kescl.fit.free). The objective
remembers the best point it has seen, so a stopped or failed optimiser still
leaves a result, and a trace of (seconds, evaluations, best loss) for the
run-time benchmarks.
"""

from __future__ import annotations

import math
import time

import numpy as np

from kescl.errors import KesclError
from kescl.fit.losses import Loss
from kescl.fit.samples import Samples
from kescl.fit.space import ParameterSpace

PENALTY = 1e30     # loss of a point the model refuses (never the best; finite for BOBYQA's models)
FD_STEP = 1e-7     # forward-difference step in box units for gradient-based local optimisers


class Objective:
    def __init__(self, space: ParameterSpace, samples: Samples, loss: Loss, clock=None, on_eval=None,
                 double: bool = True):
        """``on_eval(objective)`` runs before each evaluation and may return the run's evaluation count
        (for the trace, when several objectives share one fit) or raise nlopt.ForcedStop.
        ``double``: the kernel's precision (the loss is summed in float64 either way)."""
        from kescl.cl.evaluate import DirectionEvaluator

        self.space = space
        self.loss = loss.prepare(samples.value, samples.wi[:, 2])
        self.evaluator = DirectionEvaluator(space.model_cls, samples.wi, samples.wo, double=double,
                                            choices=space.fixed)
        self.precision = "float64" if double else "float32"
        self.evaluations = 0
        self.best_loss = math.inf
        self.best_x: np.ndarray | None = None
        self.t0 = time.perf_counter() if clock is None else clock
        self.trace: list[tuple[float, int, float]] = []
        self.on_eval = on_eval
        self.refused = 0
        self.start_run()

    def start_run(self) -> None:
        """Begin one optimiser run: :attr:`run_best_x` / :attr:`run_best_loss` then follow that run only."""
        self.run_best_loss = math.inf
        self.run_best_x: np.ndarray | None = None

    def value(self, x: np.ndarray) -> float:
        self.evaluations += 1
        count = self.on_eval(self) if self.on_eval is not None else None
        try:
            model = self.space.model(x)
        except KesclError:  # a joint constraint the box does not encode
            self.refused += 1
            return PENALTY
        loss = self.loss.of_planes(self.evaluator.planes(model.pack()))
        if not math.isfinite(loss):
            self.refused += 1
            return PENALTY
        if loss < self.run_best_loss:
            self.run_best_loss = loss
            self.run_best_x = np.array(x, dtype=np.float64)
        if loss < self.best_loss:
            self.best_loss = loss
            self.best_x = np.array(x, dtype=np.float64)
            self.trace.append((time.perf_counter() - self.t0, count or self.evaluations, loss))
        return loss

    def __call__(self, x: np.ndarray, grad: np.ndarray) -> float:
        """nlopt's signature: fills ``grad`` (forward differences, toward the box's interior) when asked."""
        fx = self.value(x)
        if grad.size:
            for i in range(x.size):
                step = FD_STEP if x[i] + FD_STEP <= 1.0 else -FD_STEP
                xs = np.array(x, dtype=np.float64)
                xs[i] += step
                grad[i] = (self.value(xs) - fx) / step
        return fx

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0
