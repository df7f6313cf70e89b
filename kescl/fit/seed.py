"""Seed mode, the seed paper's Step 1 and Step 3: the four KES curves straight from specular-plane samples.

Samples are recognised from their geometry alone (no plan metadata), so a
capture imported from CSV works as well as a native one:

* specular plane: light, camera and normal in one plane, light and camera on
  opposite sides of the normal, 90 degrees apart (theta_d = 45 degrees);
* orientation psi: the half vector's azimuth phi_h in the fabric frame, folded
  mod 180 degrees (at theta_h = 0, where phi_h is undefined, the azimuth of the
  plane of incidence), matched to 0, 45, 90 or 135 degrees.

Each sample's curve value is its channel-mean BRDF divided by the model form's
own specular-plane factor s(wi, wo) (the form evaluated with flat unit curves,
so the geometry is never written twice): s = 1 at ideal poses for the paper form
``kes``, whose curves are then the measured BRDF as it is, diffuse included;
for ``kes-microfacet`` s = F G / (4 pi cos theta_i cos theta_o), and the curve
is rescaled to the measured peak (the form normalises its distribution, so the
scale is immaterial). The diffuse floor stays in the curves for both forms:
on the virtual satin, subtracting half or all of the smallest specular-plane
value first raised the kes-microfacet hemisphere log-RMSE from 0.019 to 0.023
and 0.042 (the latter with poles at five nodes). The cost: a bright diffuse
fabric's floor, read as microfacets behind Fresnel, can need more specular
than the energy bound diffuse + specular <= 1 allows.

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
from kescl.models.kes import CURVE_NAMES, ORIENTATIONS_DEG

ORIENTATION_TOL_DEG = 3.0   # |psi - label| for a specular-plane sample to count at that orientation
NODE_DECIMALS = 3           # theta_h (degrees) rounded to this many decimals groups samples into nodes
CURVE_FLOOR = 1e-8          # the kes schema's lower bound of a curve value
STEP_RANGE_DEG = (0.1, 15.0)  # the kes schema's bounds of theta_h_step_deg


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


def _unit_curve_model(model_name: str):
    """The form with flat unit curves, no diffuse, unit specular, no correction (its factor s)."""
    from kescl.models import get_model_class

    cls = get_model_class(model_name)
    flat = [1.0] * 7                       # nodes 0..90 degrees: no tail rule, no poles
    params = {"theta_h_step_deg": 15.0, **{n: flat for n in CURVE_NAMES},
              "diffuse": [0.0] * 3, "specular": [1.0] * 3, "correction_a": 0.0}
    return cls(params, source="seed mode")


def _smooth_log(rho: np.ndarray, passes: int) -> np.ndarray:
    """``passes`` times the [1 2 1]/4 filter on ln rho along theta_h (even at 0, linear at the end)."""
    y = np.log(rho)
    for _ in range(passes):
        if y.size < 3:
            break
        lo = y[1]                          # the curve is even in theta_h: rho(-step) = rho(step)
        hi = 2.0 * y[-1] - y[-2]           # continue the last slope
        padded = np.concatenate([[lo], y, [hi]])
        y = 0.25 * padded[:-2] + 0.5 * padded[1:-1] + 0.25 * padded[2:]
    return np.exp(y)


def _names(samples: Samples) -> str:
    files = [s.get("file") for s in samples.sources if s.get("file")]
    return ", ".join(files) if files else "the given capture(s)"


def seed_curves(data, model_name: str = "kes", smooth: int = 0) -> tuple[dict, dict]:
    """The four KES curves and the theta_h step as model params, and a report of how they were made."""
    from kescl.cl.evaluate import evaluate

    samples = _as_samples(data)
    ang = sample_angles(samples.wi, samples.wo)
    label = nearest_orientation(ang["psi"])
    near = np.abs(((ang["psi"] - label + 90.0) % 180.0) - 90.0) <= ORIENTATION_TOL_DEG
    use = ang["specular_plane"] & near
    # theta_h = 0 is the same pose at every orientation; its psi is the plane of incidence.
    where = _names(samples)
    if not use.any():
        raise KesclError(f"{where}: no sample lies in the specular plane (light and camera 90 degrees "
                         f"apart in one plane through the normal), which seed mode needs; capture with "
                         f"--plan specular, or fit with --mode free.")
    s = evaluate(_unit_curve_model(model_name), samples.wi[use], samples.wo[use]).mean(axis=1)
    rho = samples.value[use].mean(axis=1) / np.maximum(s, 1e-300)
    theta = np.round(ang["theta_h"][use], NODE_DECIMALS)
    lab = label[use]

    missing = [psi for psi in ORIENTATIONS_DEG if not np.any(lab == psi)]
    if missing:
        which = " and ".join(f"{p} degrees" for p in missing)
        raise KesclError(f"{where}: no specular-plane sample lies at the orientation {which} (half "
                         f"vector at that azimuth from the weft, mod 180); seed mode needs all four of "
                         f"0, 45, 90 and 135 degrees.")
    per = {}
    for psi, name in zip(ORIENTATIONS_DEG, CURVE_NAMES):
        at = lab == psi
        nodes = np.unique(theta[at])
        if nodes.size < 2:
            raise KesclError(f"{where}: the specular-plane samples at the {psi} degree orientation lie at "
                             f"one theta_h only ({nodes[0]:g} degrees); the KES curves need at least two.")
        # theta_h = 0 is one pose family for every orientation (h = normal, psi undefined):
        # its node pools them all, so the curves agree there and the model is isotropic at 0.
        mean = np.array([rho[(theta == 0.0) if t == 0.0 else at & (theta == t)].mean() for t in nodes])
        per[name] = (nodes, np.maximum(mean, CURVE_FLOOR), int(at.sum()))

    all_nodes = np.unique(np.concatenate([v[0] for v in per.values()]))
    gaps = np.diff(all_nodes)
    gaps = gaps[gaps > 10.0 ** -NODE_DECIMALS]
    step = round(float(np.median(gaps)), NODE_DECIMALS)
    if not STEP_RANGE_DEG[0] <= step <= STEP_RANGE_DEG[1]:
        raise KesclError(f"{where}: the specular-plane samples lie {step:g} degrees apart in theta_h; the "
                         f"KES curves need a spacing between {STEP_RANGE_DEG[0]:g} and "
                         f"{STEP_RANGE_DEG[1]:g} degrees.")
    top = min(v[0][-1] for v in per.values())
    n = int(math.floor(top / step + 1e-6)) + 1
    if n < 2:
        raise KesclError(f"{where}: the specular-plane samples reach only theta_h = {top:g} degrees at "
                         f"some orientation, less than one node spacing ({step:g} degrees).")
    grid = step * np.arange(n)
    params = {"theta_h_step_deg": step}
    resampled = False
    for name, (nodes, values, _) in per.items():
        on_grid = all(np.any(np.abs(nodes - g) <= 10.0 ** -NODE_DECIMALS) for g in grid)
        if on_grid and nodes.size == n:
            curve = values
        else:
            # Linear in 1/rho, as the model interpolates between nodes; the first value
            # holds below the first measured theta_h (the curve is flat at 0 by symmetry).
            curve = 1.0 / np.interp(grid, nodes, 1.0 / values)
            resampled = True
        params[name] = _smooth_log(curve, smooth)
    if model_name != "kes":  # a normalised distribution: only the shape matters
        peak = max(float(samples.value[use].mean(axis=1).max()), CURVE_FLOOR)
        scale = peak / max(float(params[n_].max()) for n_ in CURVE_NAMES)
        for name in CURVE_NAMES:
            params[name] = np.maximum(params[name] * scale, CURVE_FLOOR)
    params = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in params.items()}
    report = {
        "source": "channel-mean specular-plane samples, both sides of the mirror direction averaged",
        "specular_plane_samples": {str(p): per[c][2] for p, c in zip(ORIENTATIONS_DEG, CURVE_NAMES)},
        "theta_h_step_deg": step,
        "theta_h_max_deg": float(grid[-1]),
        "nodes": n,
        "resampled": resampled,
        "smoothing_passes": int(smooth),
    }
    return params, report


def specular_curves(capture, smooth: int = 0, model: str = "kes") -> dict:
    """The four curves rho_0 ... rho_135 and theta_h_step_deg from a specular capture, as model params."""
    return seed_curves(capture, model, smooth)[0]
