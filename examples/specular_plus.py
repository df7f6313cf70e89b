"""Derive the `specular-plus` capture plan: the seed's 116 specular-plane poses plus 84 chosen ones.

    python examples/specular_plus.py                 # writes examples/plans/specular-plus.plan
    python examples/specular_plus.py --check         # recompute and compare with the shipped file

The 116 specular-plane poses (theta_d = 45 degrees, four orientations) fix the
KES curves but say nothing about what the fit needs next: the Fresnel index
eta and the masking form (both only rescale the plane's values), the diffuse
colour (the plane sees it only under the peak), and the four-leaf correction
(zero at the four measured orientations). The 84 extra poses are chosen by
greedy D-optimal design on the Jacobian of the fit's residuals:

* model: the example kes-microfacet satin (examples/kes-microfacet-satin.json, Smith masking)
  with the seed's four-leaf correction a = 4, b = 0.9, c = 50;
* residual: the logrel loss's T = ln(e + f cos theta_i), per channel, with e = 1e-3 x the
  model's mean f cos theta_i over the reduced full plan (the offset the logrel loss puts at the
  scores' floor, for a capture that covers the hemisphere). The log loss's ln(1 + f cos theta_i)
  counts the off-peak readings as absolute errors, a hundredth of the peak's weight: on it the
  picks were near-mirror poses (66 of 84 under theta_h 10 degrees), the diffuse colour stayed
  loose (standard error 0.39, the full plan's 0.068), and kes-microfacet fitted on them came out
  1.55x (plain) and 1.51x (dyed) its full fit's held-out RMS decades, off mostly in the diffuse
  colour;
* parameters: eta, diffuse r, g, b, ln specular, correction a, b, c, and a
  masking mix m (G = (1 - m) G_model + m G_other: from the model's masking,
  Smith by default, toward its other one, V-cavity; the column is dT/dm at
  m = 0);
* the information of a pose set is M = sum J^T J over its poses and channels
  (columns by central differences); each step adds the candidate that most
  raises log det(M + ridge), starting from the 116 specular poses, where M is
  singular (the ridge, 1e-6 of M's mean diagonal, makes the first picks go to
  the unidentified directions);
* candidates: theta_i, theta_o in 0..80 by 10 degrees, light azimuth 0..157.5
  by 22.5 (the weave's half-turn symmetry covers the rest), camera azimuth
  relative to the light 0..330 by 30; no candidate repeats a specular-plane
  pose or lies in the specular plane at a measured orientation (seed mode
  would read it as a curve sample), each is taken at most once.

D-optimality is invariant to rescaling the parameters, so the choice does not
depend on their units. The script prints, for the specular plan, the
specular-plus plan and the reduced full plan (5,392 poses), each parameter's
standard error under unit noise (sqrt of diag M^-1, with the ridge).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from kescl.capture.plans import canonical_poses, full_plan, specular_plan
from kescl.fit.seed import sample_angles
from kescl.geometry import angles_to_dirs
from kescl.presets import example_model

EXTRA = 84
PARAMS = ["eta", "diffuse r", "diffuse g", "diffuse b", "ln specular", "correction_a", "correction_b",
          "correction_c", "masking mix"]
RIDGE = 1e-6
OFFSET_FRACTION = 1e-3   # the logrel loss's offset: this x the mean f cos theta_i (formats/losses.md)
OUT = Path(__file__).resolve().parent / "plans" / "specular-plus.plan"


def nominal():
    return example_model("kes-microfacet").with_params(correction_a=4.0, correction_b=0.9, correction_c=50.0)


def logrel_offset(model) -> float:
    """The logrel loss's offset for a capture of the model over the hemisphere (the reduced full plan)."""
    wi, wo = angles_to_dirs(*np.radians(canonical_poses(full_plan(reduced=True))).T)
    return OFFSET_FRACTION * float(np.mean(model.reference(wi, wo) * wi[:, 2:3]))


def jacobian(model, poses: np.ndarray, offset: float) -> np.ndarray:
    """(N, 3, P): dT/dparam per pose and channel, T = ln(offset + f cos theta_i)."""
    wi, wo = angles_to_dirs(*np.radians(poses).T)
    ci = wi[:, 2:3]

    def t(m):
        return np.log(offset + m.reference(wi, wo) * ci)

    def central(name, h, index=None):
        v = np.array(model.params[name], dtype=np.float64)
        up, down = v.copy(), v.copy()
        if index is None:
            up, down = up + h, down - h
        else:
            up[index] += h
            down[index] -= h
        return (t(model.with_params(**{name: up})) - t(model.with_params(**{name: down}))) / (2.0 * h)

    cols = [central("eta", 1e-4)]
    cols += [central("diffuse", 1e-4, c) for c in range(3)]
    spec = np.asarray(model.params["specular"])
    up, down = model.with_params(specular=spec * math.exp(1e-4)), model.with_params(specular=spec * math.exp(-1e-4))
    cols.append((t(up) - t(down)) / 2e-4)
    cols += [central("correction_a", 1e-3), central("correction_b", 1e-4), central("correction_c", 1e-2)]
    # Masking: the direction from the model's masking toward its other one (both from the
    # model itself: G = (1 - m) G_model + m G_other, dT/dm at m = 0).
    other = {"smith": "v-cavity", "v-cavity": "smith"}[model.params["masking"]]
    f = model.reference(wi, wo)
    cols.append(ci * (model.with_params(masking=other).reference(wi, wo) - f) / (offset + f * ci))
    return np.stack(cols, axis=2)


def candidates() -> np.ndarray:
    poses = []
    for ti in range(0, 81, 10):
        for pi_ in np.arange(0.0, 180.0, 22.5):
            for to in range(0, 81, 10):
                for dphi in range(0, 360, 30):
                    poses.append((ti, pi_, to, pi_ + dphi))
    poses = np.unique(np.round(canonical_poses(poses), 6), axis=0)
    wi, wo = angles_to_dirs(*np.radians(poses).T)
    ang = sample_angles(wi, wo)
    at_orientation = np.abs(((ang["psi"] + 22.5) % 45.0) - 22.5) <= 3.0
    keep = ~(ang["specular_plane"] & at_orientation) & (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return poses[keep]


def information(jac: np.ndarray) -> np.ndarray:
    return np.einsum("ncp,ncq->pq", jac, jac)


def standard_errors(m: np.ndarray, ridge: float) -> np.ndarray:
    return np.sqrt(np.diag(np.linalg.inv(m + ridge * np.eye(len(m)))))


def design(extra: int = EXTRA) -> tuple[np.ndarray, dict]:
    model = nominal()
    offset = logrel_offset(model)
    spec = canonical_poses(specular_plan())
    cand = candidates()
    j_spec, j_cand = jacobian(model, spec, offset), jacobian(model, cand, offset)
    m = information(j_spec)
    full_m = information(jacobian(model, canonical_poses(full_plan(reduced=True)), offset))
    ridge = RIDGE * float(np.mean(np.diag(full_m)))
    reg = m + ridge * np.eye(len(m))
    taken = np.zeros(len(cand), dtype=bool)
    chosen = []
    for _ in range(extra):
        inv = np.linalg.inv(reg)
        # log det(M + J_k^T J_k) - log det M = log det(I_3 + J_k M^-1 J_k^T)
        s = np.einsum("ncp,pq,ndq->ncd", j_cand, inv, j_cand)
        gain = np.linalg.slogdet(np.eye(3)[None] + s)[1]
        gain[taken] = -np.inf
        # Mirror-image poses tie; the first of them within rounding of the best, so the plan
        # does not hang on the last bits of the model's quadrature.
        k = int(np.flatnonzero(gain >= gain.max() - 1e-9 * max(1.0, abs(gain.max())))[0])
        taken[k] = True
        chosen.append(k)
        reg = reg + j_cand[k].T @ j_cand[k]
    plus_m = reg - ridge * np.eye(len(m))
    errors = {"specular (116)": standard_errors(m, ridge),
              f"specular-plus ({len(spec) + extra})": standard_errors(plus_m, ridge),
              "full-reduced (5392)": standard_errors(full_m, ridge)}
    return np.vstack([spec, cand[chosen]]), errors


def plan_text(poses: np.ndarray, errors: dict) -> str:
    head = ["# specular-plus: the seed's 116 specular-plane poses, then 84 poses chosen by greedy",
            "# D-optimal design on the logrel-loss Jacobian (eta, diffuse RGB, specular, four-leaf a b c,",
            "# masking mix) of the example kes-microfacet satin. Regenerate: python examples/specular_plus.py",
            "# theta_i phi_i theta_o phi_o (degrees, fabric frame)"]
    return "\n".join(head + ["%g %g %g %g" % tuple(p) for p in poses.tolist()]) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="Compare with the shipped plan instead of writing it.")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args()
    poses, errors = design()
    print("standard error per parameter under unit noise (sqrt diag M^-1, ridge included):")
    print(f"{'':<22}" + "".join(f"{p:>14}" for p in PARAMS))
    for label, e in errors.items():
        print(f"{label:<22}" + "".join(f"{x:>14.3g}" for x in e))
    text = plan_text(poses, errors)
    if args.check:
        same = args.output.read_text() == text
        print(f"{args.output}: {'matches' if same else 'DIFFERS from'} the derivation")
        sys.exit(0 if same else 1)
    args.output.write_text(text)
    print(f"wrote {args.output}: {len(poses)} poses")


if __name__ == "__main__":
    main()
