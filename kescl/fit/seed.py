"""Seed mode, the seed paper's Step 1 and Step 3: the four KES curves straight from specular-plane samples.

Samples are recognised from their geometry alone (no plan metadata), so a
capture imported from CSV works as well as a native one:

* specular plane: light, camera and normal in one plane, light and camera on
  opposite sides of the normal, 90 degrees apart (theta_d = 45 degrees);
* orientation psi: the half vector's azimuth phi_h in the fabric frame, folded
  mod 180 degrees (at theta_h = 0, where phi_h is undefined, the azimuth of the
  plane of incidence), matched to 0, 45, 90 or 135 degrees.

Each sample's curve value is its channel-mean BRDF, less the channel-mean
diffuse term rho_d / pi, divided by the model form's own specular-plane factor
s(wi, wo) (the form evaluated with flat unit curves and its ``seed_neutral``
values, so the geometry is never written twice): s = 1 at ideal poses for the
paper form, whose curves are then the measured specular BRDF; for a form with
a normalised distribution (``curves_normalised``) s = F G / (4 pi cos theta_i
cos theta_o), and the curves are rescaled to the measured peak (only their
shape matters). Where G follows the distribution (Smith masking), the flat
curves' factor is only the start: the factor is recomputed with the curves it
gave (s = f / rho, the form at unit specular) until the curves move by less
than FACTOR_TOL (a fixed point; V-cavity's factor does not depend on them). The diffuse comes out jointly with the fit: the curves are a
function of rho_d (:meth:`SpecularSeed.curves`), and the fitter alternates
fit and rebuild until the fitted rho_d and the one the curves were built at
agree (kescl.fit.fitter.SEED_DIFFUSE_ROUNDS), so the distribution does not
carry the floor. A node keeps at
least SUBTRACT_KEEP of its reading, so no trial diffuse empties a curve.
Dark or zero readings are accepted: a node whose value is below the schema's
lower bound is raised to it, and the report lists it (``floored_nodes``,
``dark_readings``).

The two sides of the mirror direction (equal |theta_h|) and repeats are
averaged (Step 1); at theta_h = 0, where the half vector is the normal and
psi means nothing, the samples of all four orientations are pooled into one
value shared by the four curves. The nodes are the samples' theta_h,
resampled onto a uniform grid from 0 when they are not one already.
"""

from __future__ import annotations

import math

import numpy as np

from kescl.errors import KesclError
from kescl.fit.samples import Samples, pool
from kescl.geometry import nearest_orientation, sample_angles  # noqa: F401  (re-exported)

ORIENTATIONS_DEG = (0, 45, 90, 135)   # the seed's four measured orientations (Step 1)
CURVE_LABELS = tuple(f"rho_{p}" for p in ORIENTATIONS_DEG)  # curve names without a model
SUBTRACT_KEEP = 1e-3        # a node keeps at least this share of its reading when the diffuse comes out
# Seed mode's alternation starts where the dimmest node keeps this share of its reading (the lobe's
# tail is never all diffuse). The model interpolates in 1/rho, so a node emptied to 1e-3 took the
# tail out over a whole node spacing. kes-microfacet's held-out RMS decades from specular /
# specular-plus (logrel loss) with a start at 1e-3, 0.1, 0.3: satin 0.380/0.386, 0.261/0.230,
# 0.220/0.218; twill 0.299/0.340, 0.239/0.241, 0.227/0.227; dyed 0.217/0.191, 0.213/0.183,
# 0.237/0.241; acetate 0.165/0.167, 0.105/0.105, 0.121/0.117; plain 0.081/0.081, 0.077/0.082,
# 0.097/0.341.
TOP_KEEP = 0.1

ORIENTATION_TOL_DEG = 3.0   # |psi - label| for a specular-plane sample to count at that orientation
# Where the factor follows the curves (Smith), curves <-> factor rounds until the curves move by
# less than FACTOR_TOL relative; each round costs one Smith table (kescl.models.kes caches).
FACTOR_ROUNDS = 8
FACTOR_TOL = 1e-6
NODE_DECIMALS = 3           # theta_h (degrees) rounded to this many decimals groups samples into nodes
CURVE_FLOOR = 1e-8          # a curve value's lower bound when no model says otherwise


def _as_samples(data) -> Samples:
    return data if isinstance(data, Samples) else pool([data] if not isinstance(data, (list, tuple)) else data)


def _directions(data):
    if isinstance(data, Samples):
        return data.wi, data.wo
    return data.directions()


def orientation_of(capture) -> np.ndarray:
    """Orientation psi of each sample in degrees, [0, 180): phi_h folded mod 180 degrees.

    Where theta_h = 0 (phi_h undefined) it is the azimuth of the plane of
    incidence. :func:`nearest_orientation` turns it into the four KES labels.
    """
    return sample_angles(*_directions(capture))["psi"]


def _unit_curve_model(cls, choices=None):
    """The form with flat unit curves and its seed_neutral values (its specular-plane factor s)."""
    flat = [1.0] * 7                       # nodes 0..90 degrees: no tail rule, no poles
    params = {cls.curve_step_param: 15.0, **{n: flat for n in cls.seed_curves}, **cls.seed_neutral,
              **(choices or {})}
    return cls(params, source="seed mode")


def _smooth_log(rho: np.ndarray, passes: int) -> np.ndarray:
    """``passes`` times the [1 2 1]/4 filter on ln rho along theta_h (even at 0, linear at the end)."""
    if passes <= 0 or rho.size < 3:
        return rho                          # exp(log(x)) need not give x back
    y = np.log(rho)
    for _ in range(passes):
        lo = y[1]                          # the curve is even in theta_h: rho(-step) = rho(step)
        hi = 2.0 * y[-1] - y[-2]           # continue the last slope
        padded = np.concatenate([[lo], y, [hi]])
        y = 0.25 * padded[:-2] + 0.5 * padded[1:-1] + 0.25 * padded[2:]
    return np.exp(y)


def _names(samples: Samples) -> str:
    files = [s.get("file") for s in samples.sources if s.get("file")]
    return ", ".join(files) if files else "the given capture(s)"


class SpecularSeed:
    """The specular-plane samples, grouped into curve nodes once; :meth:`curves` for any diffuse.

    ``model_cls``: a model class with ``seed_curves`` (its curve names, bounds,
    specular-plane factor and normalisation), or None for the measured curves
    as they are (s = 1, the labels rho_0 ... rho_135).
    """

    def __init__(self, data, model_cls=None, smooth: int = 0, choices: dict | None = None):
        from kescl.cl.evaluate import evaluate

        samples = _as_samples(data)
        ang = sample_angles(samples.wi, samples.wo)
        label = nearest_orientation(ang["psi"])
        near = np.abs(((ang["psi"] - label + 90.0) % 180.0) - 90.0) <= ORIENTATION_TOL_DEG
        use = ang["specular_plane"] & near
        where = _names(samples)
        if not use.any():
            raise KesclError(f"{where}: no sample lies in the specular plane (light and camera 90 degrees "
                             f"apart in one plane through the normal), which seed mode needs; capture with "
                             f"--plan specular, or fit with --mode free.")
        self.names = tuple(model_cls.seed_curves) if model_cls is not None else CURVE_LABELS
        self.step_name = model_cls.curve_step_param if model_cls is not None else "theta_h_step_deg"
        schema = {p.name: p for p in model_cls.schema} if model_cls is not None else {}
        curve = schema.get(self.names[0])
        self.lo, self.hi = (curve.lo, curve.hi) if curve else (CURVE_FLOOR, math.inf)
        step_p = schema.get(self.step_name)
        step_range = (step_p.lo, step_p.hi) if step_p else (0.1, 15.0)
        self.normalised = bool(model_cls is not None and model_cls.curves_normalised)
        self.cls, self.choices = model_cls, dict(choices or {})
        self.follows = bool(model_cls is not None and model_cls.seed_factor_follows_curves(self.choices))
        self.used = use      # the samples the curves are built from (the rest inform the other parameters)
        self._wi, self._wo = samples.wi[use], samples.wo[use]
        if model_cls is not None and model_cls.seed_neutral:
            s = evaluate(_unit_curve_model(model_cls, self.choices), self._wi, self._wo).mean(axis=1)
        else:
            s = np.ones(int(use.sum()))
        s = np.maximum(s, 1e-300)
        v = samples.value[use].mean(axis=1)
        self._v = v
        theta = np.round(ang["theta_h"][use], NODE_DECIMALS)
        lab = label[use]

        missing = [psi for psi in ORIENTATIONS_DEG if not np.any(lab == psi)]
        if missing:
            which = " and ".join(f"{p} degrees" for p in missing)
            raise KesclError(f"{where}: no specular-plane sample lies at the orientation {which} (half "
                             f"vector at that azimuth from the weft, mod 180); seed mode needs all four of "
                             f"0, 45, 90 and 135 degrees.")
        # Per node: A = mean(v / s), B = mean(1 / s), so the curve value at diffuse d is A - B d / pi.
        self.per, self._groups, self._warm = {}, {}, None
        for psi, name in zip(ORIENTATIONS_DEG, self.names):
            at = lab == psi
            nodes = np.unique(theta[at])
            if nodes.size < 2:
                raise KesclError(f"{where}: the specular-plane samples at the {psi} degree orientation lie "
                                 f"at one theta_h only ({nodes[0]:g} degrees); the curves need at least two.")
            # theta_h = 0 is one pose family for every orientation (h = normal, psi undefined):
            # its node pools them all, so the curves agree there and the model is isotropic at 0.
            groups = [(theta == 0.0) if t == 0.0 else at & (theta == t) for t in nodes]
            self._groups[name] = groups
            self.per[name] = (nodes, *self._node_sums(groups, s), int(at.sum()))
        self.dark = int(np.sum(v <= 0.0))
        self.peak = max(float(v.max()), self.lo)

        all_nodes = np.unique(np.concatenate([x[0] for x in self.per.values()]))
        gaps = np.diff(all_nodes)
        gaps = gaps[gaps > 10.0 ** -NODE_DECIMALS]
        step = round(float(np.median(gaps)), NODE_DECIMALS)
        if not step_range[0] <= step <= step_range[1]:
            raise KesclError(f"{where}: the specular-plane samples lie {step:g} degrees apart in theta_h; the "
                             f"curves need a spacing between {step_range[0]:g} and {step_range[1]:g} degrees.")
        top = min(x[0][-1] for x in self.per.values())
        n = int(math.floor(top / step + 1e-6)) + 1
        if n < 2:
            raise KesclError(f"{where}: the specular-plane samples reach only theta_h = {top:g} degrees at "
                             f"some orientation, less than one node spacing ({step:g} degrees).")
        self.step, self.grid, self.smooth = step, step * np.arange(n), int(smooth)
        self.on_grid = {name: bool(nodes.size == n and all(np.any(np.abs(nodes - g) <= 10.0 ** -NODE_DECIMALS)
                                                          for g in self.grid))
                        for name, (nodes, *_rest) in self.per.items()}

    def _node_sums(self, groups, s):
        return (np.array([np.mean(self._v[g] / s[g]) for g in groups]),
                np.array([np.mean(1.0 / s[g]) for g in groups]))

    def node_values(self, diffuse: float = 0.0, per: dict | None = None) -> dict:
        """Per curve: the measured nodes' values with the channel-mean diffuse ``diffuse`` taken out."""
        out = {}
        for name, (nodes, a, b, _) in (per or self.per).items():
            rho = np.maximum(a - b * (diffuse / math.pi), SUBTRACT_KEEP * a)
            out[name] = (nodes, np.maximum(rho, self.lo))
        return out

    def _latest_per(self) -> dict:
        """The per-node sums with the factor the curves stand on: the flat one, or where the factor
        follows the curves, the last fixed point's (reached at diffuse 0 if none yet)."""
        if not self.follows:
            return self.per
        if self._warm is None:
            self.curves(0.0)
        return self._warm

    def max_diffuse(self) -> float:
        """The largest channel-mean diffuse the seed starts from: every node keeps TOP_KEEP of its reading."""
        ratio = min(float(np.min(a / b)) for _, a, b, _ in self._latest_per().values())
        return max(math.pi * (1.0 - TOP_KEEP) * ratio, 0.0)

    def curves(self, diffuse: float = 0.0, shape: dict | None = None) -> dict:
        """The curves (float64 arrays) and the theta_h step as model params, for a channel-mean diffuse.

        Where the factor follows the curves (Smith masking: G from D), curves and factor are
        iterated to a fixed point; ``shape`` gives the rest of the distribution (four-leaf, pole
        cap, tail: B integrates over all of D), from the fit so far.
        """
        if not self.follows:
            return self._curves(diffuse, self.per)
        params = self._curves(diffuse, self._warm or self.per)  # from the last fixed point's factor
        for _ in range(FACTOR_ROUNDS):
            per = self._per_for(params, shape or {})
            new = self._curves(diffuse, per)
            change = max(float(np.max(np.abs(new[n] / params[n] - 1.0))) for n in self.names)
            params, self._warm = new, per
            if change < FACTOR_TOL:
                break
        return params

    def _per_for(self, curves: dict, shape: dict) -> dict:
        """The per-node sums with the factor of the distribution ``curves`` (and ``shape``) define."""
        from kescl.cl.evaluate import evaluate
        from kescl.models.base import half_vector

        known = {p.name for p in self.cls.schema}
        neutral = {k: v for k, v in self.cls.seed_neutral.items() if k not in self.cls.leaf_params}
        params = {**{k: v for k, v in shape.items() if k in known}, **curves, **neutral, **self.choices}
        model = self.cls(params, source="seed mode's factor")
        # s = f / rho at the pose: rho's scale cancels (D = rho / Z), as it does in the flat factor
        s = evaluate(model, self._wi, self._wo).mean(axis=1) / model._rho(half_vector(self._wi, self._wo))
        s = np.maximum(s, 1e-300)
        return {name: (nodes, *self._node_sums(self._groups[name], s), count)
                for name, (nodes, _a, _b, count) in self.per.items()}

    def _curves(self, diffuse: float, per: dict) -> dict:
        params = {self.step_name: self.step}
        for name, (nodes, values) in self.node_values(diffuse, per).items():
            if self.on_grid[name]:
                curve = values
            else:
                # Linear in 1/rho, as the model interpolates between nodes; the first value
                # holds below the first measured theta_h (the curve is flat at 0 by symmetry).
                curve = 1.0 / np.interp(self.grid, nodes, 1.0 / values)
            params[name] = _smooth_log(curve, self.smooth)
        if self.normalised:  # a normalised distribution: only the shape matters
            scale = self.peak / max(float(params[n].max()) for n in self.names)
            for name in self.names:
                params[name] = params[name] * scale
        for name in self.names:  # rounding (1/(1/x), the scale) must not step outside the bounds
            params[name] = np.clip(params[name], self.lo, self.hi)
        return params

    def report(self, diffuse: float = 0.0) -> dict:
        floored = {}
        for name, (nodes, values) in self.node_values(diffuse, self._latest_per()).items():
            low = nodes[values <= self.lo]
            if low.size:
                floored[name] = [float(t) for t in low]
        return {
            "source": "channel-mean specular-plane samples less the fitted diffuse, both sides of the "
                      "mirror direction averaged",
            "specular_plane_samples": {str(p): self.per[c][3] for p, c in zip(ORIENTATIONS_DEG, self.names)},
            "theta_h_step_deg": self.step,
            "theta_h_max_deg": float(self.grid[-1]),
            "nodes": int(self.grid.size),
            "resampled": not all(self.on_grid.values()),
            "smoothing_passes": self.smooth,
            "diffuse_removed": float(diffuse),
            "dark_readings": self.dark,
            "floored_nodes": floored,
        }


def seed_curves(data, model=None, smooth: int = 0, diffuse: float = 0.0) -> tuple[dict, dict]:
    """The four curves and the theta_h step as model params (lists), and a report of how they were made.

    ``model``: a model class or registry name with ``seed_curves``, or None (the measured curves).
    """
    if isinstance(model, str):
        from kescl.models import get_model_class
        model = get_model_class(model)
    seed = SpecularSeed(data, model, smooth)
    params = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in seed.curves(diffuse).items()}
    return params, seed.report(diffuse)


def specular_curves(capture, smooth: int = 0, model=None) -> dict:
    """The four curves rho_0 ... rho_135 and theta_h_step_deg from a specular capture, as model params."""
    return seed_curves(capture, model, smooth)[0]
