"""Evaluating a model's kernel at direction pairs (the path fitting uses)."""

from __future__ import annotations

import numpy as np

from kescl.cl.context import get_context, get_queue, program_for
from kescl.models.base import Model


class DirectionEvaluator:
    """Keeps one set of directions on the device; each call evaluates new parameters.

    This is the fitting objective's inner loop: only the packed parameter vector
    is uploaded per call, and the same compiled program serves every iteration.
    """

    def __init__(self, model_cls: type[Model], wi: np.ndarray, wo: np.ndarray, double: bool = True,
                 choices: dict | None = None):
        import pyopencl as cl

        self.dtype = np.float64 if double else np.float32
        self.n = len(wi)
        ctx = get_context()
        mf = cl.mem_flags
        # one program for every iteration, without what the (fixed) choices leave out
        self._prog = program_for(model_cls, double, specialise=False, choices=choices)
        self._kernel = cl.Kernel(self._prog, "eval_dirs")
        # (3, n) planes, the layout eval_dirs vectorises over (kernels/drivers.cl)
        to_dev = lambda a: cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,  # noqa: E731
                                     hostbuf=np.ascontiguousarray(np.asarray(a).T, dtype=self.dtype))
        self._wi = to_dev(wi)
        self._wo = to_dev(wo)
        self._out = cl.Buffer(ctx, mf.WRITE_ONLY, max(self.n, 1) * 3 * np.dtype(self.dtype).itemsize)

    def __call__(self, packed: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(self.planes(packed).T, dtype=np.float64)  # the caller's own (n, 3) array

    def planes(self, packed: np.ndarray) -> np.ndarray:
        """The values as the kernel writes them: (3, n) planes in the evaluator's precision
        (the fit's loss reads them so, PreparedLoss.of_planes: no transposed copy)."""
        import pyopencl as cl

        if self.n == 0:
            return np.zeros((3, 0), dtype=self.dtype)
        q = get_queue()
        p = np.ascontiguousarray(packed, dtype=self.dtype)
        # A fresh small buffer per call: creating it copies p on the host, where rewriting
        # one buffer would cost a blocking round trip through the queue (measured slower).
        pbuf = cl.Buffer(get_context(), cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=p)
        self._kernel(q, (self.n,), None, self._wi, self._wo, pbuf, self._out, np.int32(self.n))
        planes = np.empty((3, self.n), dtype=self.dtype)
        cl.enqueue_copy(q, planes, self._out)
        return planes


def evaluate(model: Model, wi: np.ndarray, wo: np.ndarray, precision: str = "float64") -> np.ndarray:
    """BRDF (N, 3) in 1/sr from the model's OpenCL kernel at unit direction pairs (N, 3)."""
    wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
    wo = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
    ev = DirectionEvaluator(type(model), wi, wo, double=(precision == "float64"), choices=model.params)
    return ev(model.pack())
