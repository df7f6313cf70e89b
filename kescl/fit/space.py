"""The optimiser's view of a model's parameters: the unit box [0, 1]^k.

Each free parameter (or each channel of an RGB parameter, or each node of a
free KES curve) is one coordinate, mapped linearly onto its schema bounds
[Param.lo, Param.hi], or logarithmically where the bounds are positive and
span LOG_RATIO or more (roughness 1e-3..1, Phong exponents 1..1e5, curve
values), so that every coordinate has the same resolution per unit.
Decoding clips to the box and to the bounds, so no point the optimiser
proposes can leave the schema's bounds.

RGB parameters are either one coordinate per channel or one achromatic
coordinate broadcast to all three. Joint constraints that a box cannot
express are reparametrised so that the whole box is feasible: for
a model that declares an energy budget (Model.energy_budget, e.g.
diffuse + specular <= 1 per channel), the coordinate of ``specular`` is its
share of the remaining budget, specular = share * (1 - diffuse).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kescl.errors import KesclError
from kescl.models.base import Model

LOG_RATIO = 100.0
CHANNELS = "rgb"


@dataclass(frozen=True)
class Coord:
    name: str            # parameter name
    index: int | None    # channel or node; None: the whole parameter (a scalar, or achromatic RGB)
    lo: float
    hi: float
    log: bool
    local_only: bool     # curve nodes: too many for a global search, polished locally

    @property
    def label(self) -> str:
        if self.index is None:
            return self.name
        return f"{self.name}[{self.index}]"


class ParameterSpace:
    """Maps x in [0, 1]^k to a full parameter dict (free coordinates over fixed values)."""

    def __init__(self, model_cls: type[Model], start: dict, free: list[str], rgb_per_channel: bool):
        self.model_cls = model_cls
        self.schema = {p.name: p for p in model_cls.schema}
        self.fixed = {k: (np.array(v, dtype=np.float64) if isinstance(v, (list, np.ndarray)) else v)
                      for k, v in start.items()}
        self.budget = model_cls.energy_budget
        self.rgb_per_channel = rgb_per_channel
        coords = []
        for name in free:
            p = self.schema[name]
            lo, hi = p.lo, p.hi
            if self.budget and name == self.budget[0]:
                lo, hi = 0.0, 1.0                               # a share of the budget
            log = lo > 0 and hi / lo >= LOG_RATIO
            if p.size == 3 and rgb_per_channel:
                coords += [Coord(name, c, lo, hi, log, False) for c in range(3)]
            elif p.size == 0:
                coords += [Coord(name, k, lo, hi, log, True) for k in range(len(self.fixed[name]))]
            else:
                coords.append(Coord(name, None, lo, hi, log, False))
        self.coords = coords
        self.k = len(coords)
        # Vectorised decoding: value = lo + u (hi - lo), in log space where c.log.
        self._log = np.array([c.log for c in coords], dtype=bool)
        self._lo = np.array([math.log(c.lo) if c.log else c.lo for c in coords])
        self._span = np.array([(math.log(c.hi) - math.log(c.lo)) if c.log else c.hi - c.lo for c in coords])
        self._vmin = np.array([c.lo for c in coords])
        self._vmax = np.array([c.hi for c in coords])
        self._groups = self._slots(coords)
        self._names = {c.name for c in coords}
        # The first point the model accepts, as its validation returned it (every parameter, in
        # the schema's order, canonical types): later points reuse its fixed values and skip the
        # per-parameter checks (decoding keeps every coordinate within its bounds), see model().
        self._checked: dict | None = None
        self._trusted = model_cls.checks_params_as_base()

    def _slots(self, coords):
        """Per parameter: (name, size, coordinate positions, indices into the parameter or None)."""
        out = {}
        for i, c in enumerate(coords):
            out.setdefault(c.name, []).append((i, c.index))
        return [(name, self.schema[name].size, np.array([i for i, _ in v]),
                 None if v[0][1] is None else np.array([j for _, j in v])) for name, v in out.items()]

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.coords]

    # --- one coordinate ---------------------------------------------------------------

    @staticmethod
    def _to_unit(c: Coord, v: float) -> float:
        v = min(max(float(v), c.lo), c.hi)
        if c.log:
            return (math.log(v) - math.log(c.lo)) / (math.log(c.hi) - math.log(c.lo))
        return (v - c.lo) / (c.hi - c.lo) if c.hi > c.lo else 0.0

    # --- whole vectors -------------------------------------------------------------------

    def decode(self, x) -> dict:
        """Parameter dict (NumPy arrays for RGB and curves) of a point of the box."""
        return self._decode(x, self.fixed)

    def _decode(self, x, base: dict) -> dict:
        u = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        v = self._lo + u * self._span
        # Clipped: rounding in exp/log must not step outside the bounds.
        v = np.clip(np.where(self._log, np.exp(v), v), self._vmin, self._vmax)
        params = dict(base)
        for name, size, pos, idx in self._groups:
            if idx is None:
                value = float(v[pos[0]])
                params[name] = np.full(3, value) if size == 3 else value
            else:
                arr = np.array(params[name], dtype=np.float64)
                arr[idx] = v[pos]
                params[name] = arr
        if self.budget:
            name, other, total = self.budget
            if name in self._names:                               # decoded as a share
                params[name] = params[name] * np.maximum(total - np.asarray(params[other]), 0.0)
        return params

    def encode(self, params: dict) -> np.ndarray:
        """The box point of a parameter dict (achromatic coordinates take the channel mean)."""
        # a model's choices (e.g. masking) are not box coordinates: only numbers are encoded
        vals = {k: np.asarray(v, dtype=np.float64) for k, v in params.items() if not isinstance(v, str)}
        if self.budget and self.budget[0] in self._names:
            name, other, total = self.budget
            room = np.maximum(total - vals[other], 1e-300)
            vals[name] = np.clip(vals[name] / room, 0.0, 1.0)
        x = np.empty(self.k)
        for i, c in enumerate(self.coords):
            v = vals[c.name]
            x[i] = self._to_unit(c, float(v.mean()) if c.index is None else float(v.ravel()[c.index]))
        return x

    def model(self, x, source: str = "fit") -> Model:
        """The model at a point of the box. Validated in full until one point passes; after that
        the per-parameter checks are skipped (Model.from_checked: the fixed values are those
        checked, each free one decodes within its bounds; a NaN coordinate is refused here) and
        only the joint constraints are checked, at every point. A class that checks its
        parameters its own way is validated in full at every point."""
        if self._checked is None or not self._trusted:
            model = self.model_cls(self.decode(x), source=source)
            if self._trusted:
                self._checked = dict(model.params)
            return model
        if not np.all(np.isfinite(x)):
            raise KesclError(f"{source}: a coordinate of the parameter box is NaN or infinite.")
        return self.model_cls.from_checked(self._decode(x, self._checked), source=source)
