"""Measure the KES models' numerics: continuity at the mirror direction, float32 at a
measured node beside a curve at its floor, reciprocity near theta_d = 90 deg, the
horizon, the normalisation of a peaked node against scipy, and the albedo.

    python examples/kes_numerics.py

Prints one line per figure (BENCHMARKS.md, "KES numerics", quotes them).
"""

from __future__ import annotations

import math

import numpy as np

from kescl import geometry as geo
from kescl.cl.evaluate import evaluate
from kescl.energy import directional_albedo, energy
from kescl.models import model_from_dict
from kescl.models.kes import CURVE_NAMES
from kescl.presets import example_model


def pose(ti, pi_, to, po):
    return geo.sph_to_vec(math.radians(ti), math.radians(pi_))[None], \
        geo.sph_to_vec(math.radians(to), math.radians(po))[None]


def all_three(model, wi, wo):
    return (model.reference(wi, wo)[0, 0], evaluate(model, wi, wo, "float64")[0, 0],
            evaluate(model, wi, wo, "float32")[0, 0])


def main():
    satin = example_model("kes").with_params(diffuse=0.0)
    micro = example_model("kes-microfacet").with_params(diffuse=0.0, specular=1.0)
    for name, model in (("kes", satin), ("kes-microfacet", micro)):
        at = all_three(model, *pose(30, 10, 30, 190))
        dt = all_three(model, *pose(30, 10, 30.001, 190))
        dp = all_three(model, *pose(30, 10, 30, 190.001))
        print(f"{name} satin at the mirror (30,10,30,190): reference {at[0]:.5g}, float64 {at[1]:.5g}, "
              f"float32 {at[2]:.5g}; +0.001 deg in theta_o {dt[0]:.5g}; +0.001 deg in phi_o {dp[0]:.5g} 1/sr")

    # one curve at its floor: the measured rho_45 node at theta_h = 30 deg, psi = 45 deg
    floor = satin.with_params(rho_0=[1e-8] * 15)
    wi, wo = geo.half_diff_to_dirs(np.radians([30.0]), np.radians([45.0]), np.array([np.pi / 4]),
                                   np.array([0.0]))
    r, k64, k32 = all_three(floor, wi, wo)
    print(f"rho_0 at 1e-8, node theta_h = 30 deg, psi = 45 deg: measured {satin.params['rho_45'][10]:.5g}, "
          f"reference {r:.5g}, float64 {k64:.5g}, float32 {k32:.5g} (rel {abs(k32 - r) / r:.1e})")

    # reciprocity near theta_d = 90 deg
    for name, model in (("kes", satin), ("kes-microfacet", micro)):
        worst = 0.0
        for eps in (1e-6, 1e-7, 1e-9):
            wi, wo = geo.half_diff_to_dirs(np.array([0.2]), np.array([0.7]), np.array([np.pi / 2 - eps]),
                                           np.array([1.1]))
            for f in (model.reference, lambda a, b: evaluate(model, a, b, "float64")):
                x, y = f(wi, wo)[0, 0], f(wo, wi)[0, 0]
                worst = max(worst, abs(x - y) / max(abs(x), abs(y), 1e-300))
        print(f"{name} reciprocity at theta_d = 90 deg - (1e-6 .. 1e-9) rad: worst relative {worst:.1e}")

    # the horizon: z down to the smallest normal double
    for name, model in (("kes", satin), ("kes-microfacet", micro)):
        vals = []
        for z in (1e-15, 1e-154, 1e-300, 2.2250738585072014e-308):
            s = math.sqrt(1 - z * z)
            wi, wo = np.array([[-s, 0.0, z]]), np.array([[s, 0.0, z]])
            vals += [model.reference(wi, wo)[0, 0], evaluate(model, wi, wo, "float64")[0, 0]]
        print(f"{name} at the grazing mirror, z = 1e-15 .. 2.2e-308: all finite "
              f"{bool(np.all(np.isfinite(vals)))}, min {min(vals):.3g}, max {max(vals):.3g} 1/sr")

    # a peaked node: normalisation and albedo
    p = {"theta_h_step_deg": 3.0, **{n: [1e-8, 1e4, 1e-8] for n in CURVE_NAMES}, "eta": 3.0,
         "diffuse": 0.0, "specular": 1.0}
    peaked = model_from_dict({"model": "kes-microfacet", "params": p})
    from scipy import integrate
    cv = peaked.curves
    zs = 0.0
    for a, b in zip(cv.theta_breaks()[:-1], cv.theta_breaks()[1:]):
        zs += integrate.quad(lambda t: float(cv.rho_at(np.array([t]), np.array([math.sin(t)]),
                                                       np.array([0.0]))[0]) * 2 * math.pi * math.cos(t)
                             * math.sin(t), a, b, epsabs=0, epsrel=1e-12)[0]
    print(f"peaked node [1e-8, 1e4, 1e-8] x4: Z = {peaked.z:.10g}, scipy.integrate.quad {zs:.10g} "
          f"(rel {abs(peaked.z - zs) / zs:.1e})")
    alb = [directional_albedo(peaked, geo.sph_to_vec(math.radians(t), 0.0))[0] for t in (0, 60, 89.5)]
    print(f"peaked node, eta 3: directional albedo at 0 / 60 / 89.5 deg: "
          + " / ".join(f"{a:.4f}" for a in alb))

    for name in ("kes", "kes-microfacet", "ggx-aniso", "ward-aniso", "ashikhmin-shirley"):
        print(f"preset {name}: {energy(example_model(name)).line()}")


if __name__ == "__main__":
    main()
