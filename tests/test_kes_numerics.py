"""Numerics of both KES forms over the whole parameter schema, its edges included
(formats/model.md, "Numerical guarantees"): finite, non-negative, zero below the
horizon, reciprocal, float64 kernel = reference, float32 kernel within its bound,
kes-microfacet's albedo <= 1, the normalisation against an adaptive reference,
continuity at the mirror direction, at the normal and across nodes.

The property tests run a few dozen models per form by default and >= 1,000 per
form in the ``slow`` variant (pytest -m slow).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kescl import geometry as geo
from kescl.cl.evaluate import evaluate
from kescl.energy import directional_albedo, energy
from kescl.models import model_from_dict
from kescl.models.kes import CURVE_NAMES, MASKING, KesCurves, bilinear_backfacing
from kescl.presets import example_model

FLOAT64_REL = 1e-12
FLOAT32_NODE_REL = 1e-5    # float32 table path at the measured nodes and orientations
RECIPROCITY_REL = 1e-12
EPS64 = float(np.finfo(np.float64).eps)
TINY_Z = (1e-9, 1e-15, 1e-154, 1e-300, 2.2250738585072014e-308)  # down to the smallest normal double


# --- models ----------------------------------------------------------------------------------

def log_uniform(lo, hi):
    return st.one_of(st.sampled_from([lo, hi, 1.0]),
                     st.floats(math.log10(lo), math.log10(hi)).map(lambda x: min(max(10.0 ** x, lo), hi)))


@st.composite
def kes_params(draw, name):
    step = draw(st.one_of(st.sampled_from([0.1, 3.0, 15.0]), st.floats(0.1, 15.0)))
    n = draw(st.integers(2, max(2, min(40, int(90.0 / step) + 1))))
    curve = st.lists(log_uniform(1e-8, 1e4), min_size=n, max_size=n)
    p = {"theta_h_step_deg": step, **{c: draw(curve) for c in CURVE_NAMES}}
    p["correction_a"] = draw(st.one_of(st.sampled_from([0.0, -0.9, 20.0]), st.floats(-0.9, 20.0)))
    p["correction_b"] = draw(st.one_of(st.sampled_from([0.5, 4.0]), st.floats(0.5, 4.0)))
    p["correction_c"] = draw(st.one_of(st.sampled_from([1.0, 64.0]), st.floats(1.0, 64.0)))
    p["pole_cap"] = draw(st.one_of(st.sampled_from([1.0, 100.0]), st.floats(1.0, 100.0)))
    p["tail_efold_deg"] = draw(st.one_of(st.sampled_from([0.5, 45.0]), st.floats(0.5, 45.0)))
    rgb = st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3)
    if name == "kes":
        p["diffuse"] = draw(rgb)
        p["specular"] = draw(st.lists(st.floats(0.0, 100.0), min_size=3, max_size=3))
        p["cos_floor"] = draw(st.one_of(st.sampled_from([1e-4, 1.0]), st.floats(1e-4, 1.0)))
    else:
        d = np.array(draw(rgb))
        p["diffuse"] = d.tolist()
        p["specular"] = ((1.0 - d) * draw(st.floats(0.0, 1.0))).tolist()
        p["eta"] = draw(st.one_of(st.sampled_from([1.01, 3.0]), st.floats(1.01, 3.0)))
        p["masking"] = draw(st.sampled_from(MASKING))
    return p


# --- directions ------------------------------------------------------------------------------

def unit(x, y, z):
    v = np.stack(np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)), -1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def near_horizon(z, phi):
    """Unit vectors with z exactly as given (down to the smallest normal double)."""
    z = np.asarray(z, dtype=np.float64)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


def edge_pairs(rng):
    """Mirror, near mirror, theta_d -> 90 deg, grazing down to tiny z, below horizon, random."""
    wi, wo = [], []
    for th in (0.0, 1e-8, 1e-5, np.radians(1e-3), 0.02, 0.5, 1.2, 1.55):
        for td in (0.0, 0.3, 0.785, 1.3, 1.57, np.pi / 2 - 1e-9):
            for ph in (0.0, 0.3, np.pi / 4, np.pi / 2, 2.0, 3 * np.pi / 4):
                a, b = geo.half_diff_to_dirs(th, ph, td, 0.7)
                wi.append(a), wo.append(b)
    for z in TINY_Z:
        for phi in (0.0, 0.4, np.pi / 2, 2.5):
            g = near_horizon(z, phi)
            for other in (near_horizon(z, phi + np.pi), near_horizon(z, phi + 2.0), unit(0.3, -0.2, 0.9),
                          near_horizon(1e-3, phi + np.pi)):
                wi.append(g), wo.append(other)
    wi.append(unit(0.5, 0.1, -1e-3)), wo.append(unit(0.1, 0.2, 0.9))  # below the horizon
    wi, wo = np.array(wi), np.array(wo)
    v = rng.normal(size=(600, 3))
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return np.concatenate([wi, v[:300]]), np.concatenate([wo, v[300:]])


def rel(a, b, floor=1e-300):
    return np.abs(a - b) / np.maximum(np.maximum(np.abs(a), np.abs(b)), floor)


# --- the properties --------------------------------------------------------------------------

def check_model(name, params, rng, albedo=True):
    model = model_from_dict({"model": name, "params": params})
    wi, wo = edge_pairs(rng)
    with np.errstate(over="raise", divide="raise", invalid="raise"):  # (gradual underflow is fine)
        ref = model.reference(wi, wo)
        back = model.reference(wo, wi)
    k64, k32 = evaluate(model, wi, wo, "float64"), evaluate(model, wi, wo, "float32")
    for f in (ref, back, k64, k32):
        assert np.all(np.isfinite(f)) and np.all(f >= 0)
    below = (wi[:, 2] <= 0) | (wo[:, 2] <= 0)
    assert np.all(ref[below] == 0) and np.all(k64[below] == 0) and np.all(k32[below] == 0)
    assert rel(ref, back).max() <= RECIPROCITY_REL
    assert rel(k64, evaluate(model, wo, wi, "float64")).max() <= RECIPROCITY_REL
    # 1e-12, plus the rounding of psi's weights amplified by kappa and theta_h's (~1e-15 rad:
    # k_polar_angle) by the curves' log-slope
    kappa, slope = model.condition(wi, wo)
    bound = FLOAT64_REL + 16 * EPS64 * kappa[:, None] + 2e-15 * slope[:, None]
    err = rel(k64, ref) / bound
    worst = int(np.argmax(err.max(axis=1)))
    assert err.max() <= 1.0, (wi[worst].tolist(), wo[worst].tolist(), ref[worst], k64[worst])
    check_nodes(model)
    if albedo and name == "kes-microfacet":
        for t in (0.0, 89.5):
            wi0 = np.array([math.sin(math.radians(t)), 0.0, math.cos(math.radians(t))])
            a = directional_albedo(model, wi0)
            assert np.all(a <= 1.0 + 1e-6), (t, a)


ORIENT = {0: (1.0, 0.0), 45: (math.sqrt(0.5),) * 2, 90: (0.0, 1.0), 135: (-math.sqrt(0.5), math.sqrt(0.5))}
ANGLE_ERR32 = 4e-7  # float32 kernel's theta_h error (k_polar_angle, rad), times the curve's log-slope


def node_pairs(model):
    """Specular-plane pairs (theta_d = 45 deg) at the measured nodes outside the mirror blend and
    the four measured orientations, rounded to float32 so both sides see the same input; in-plane
    components exact (hx = hy at 45 degrees, 0 at 0 and 90), so psi is exact in float32 too."""
    cv = model.curves
    nodes = np.arange(1, cv.n_measured)
    # outside the blend, and short of theta_h = 45 deg, where the specular plane's wo reaches
    # the normal and the paper form's cos(2 theta_h) vanishes (float32 keeps only its absolute error)
    nodes = nodes[(nodes * cv.step >= cv.theta_blend) & (nodes * cv.step < np.radians(40.0))]
    th = nodes * cv.step
    wi, wo, which = [], [], []
    for k, (c, s) in enumerate(ORIENT.values()):
        ti, to = th + np.pi / 4, th - np.pi / 4   # polar angles of wi, wo in the plane (signed)
        for a, out in ((ti, wi), (to, wo)):
            x = np.float32(np.sin(a)).astype(np.float64)
            out.append(np.stack([x * np.float32(c), x * np.float32(s), np.float32(np.cos(a)) + 0 * x], -1))
        which += [(k, i) for i in nodes]
    wi, wo = np.concatenate(wi).astype(np.float32), np.concatenate(wo).astype(np.float32)
    return wi.astype(np.float64), wo.astype(np.float64), which


def check_nodes(model):
    """float32 kernel at the measured nodes and orientations, curves spanning 1e-8 ... 1e4:
    within FLOAT32_NODE_REL plus the theta_h rounding times the curve's log-slope there."""
    wi, wo, which = node_pairs(model)
    if len(wi) == 0:
        return
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    ref = model.reference(wi, wo)
    got = evaluate(model, wi, wo, "float32")
    cv = model.curves
    slope = np.array([abs(3.0 * (cv.coef[k, 1, i] - cv.coef[k, 0, i]) / cv.step) if i < cv.n - 1 else 0.0
                      for k, i in which])  # d ln(rho_k) / d theta_h at the node
    bound = FLOAT32_NODE_REL + ANGLE_ERR32 * slope[:, None]
    big = up[:, None] & (ref > 1e-30)
    ratio = np.where(big, rel(got, ref) / bound, 0.0)
    worst = np.unravel_index(np.argmax(ratio), ratio.shape)
    assert ratio.max() <= 1.0, (float(ratio.max()), which[worst[0]], ref[worst], got[worst],
                                wi[worst[0]].tolist(), wo[worst[0]].tolist())


SUITE = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("name", ["kes", "kes-microfacet"])
@settings(max_examples=12, **SUITE)
@given(data=st.data())
def test_numerics_over_the_schema(name, data):
    check_model(name, data.draw(kes_params(name)), np.random.default_rng(7))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["kes", "kes-microfacet"])
@settings(max_examples=1000, **SUITE)
@given(data=st.data())
def test_numerics_over_the_schema_slow(name, data):
    check_model(name, data.draw(kes_params(name)), np.random.default_rng(7))


# --- continuity --------------------------------------------------------------------------------

MOVE_DEG = 1e-4
CONTINUITY_REL = 1e-2


def rotate(v, axis, angle):
    """Rodrigues rotation of unit vectors v (N, 3) about unit axes (N, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=1, keepdims=True) * (1 - c)


def continuity_pairs(model, rng):
    """Pairs within 1e-3 deg of the mirror direction (all around it), of the normal (either
    direction), across the theta_h nodes on the four measured planes, and random ones."""
    wi, wo = [], []
    for ti, pi_ in ((30.0, 10.0), (60.0, 100.0), (5.0, 45.0)):
        a = geo.sph_to_vec(np.radians(ti), np.radians(pi_))
        m = a * [-1.0, -1.0, 1.0]
        for off in (0.0, 1e-5, 1e-4, 5e-4, 1e-3):
            for k in range(12):
                axis = np.cross(m, [np.cos(k * 0.52), np.sin(k * 0.52), 0.1])
                axis /= np.linalg.norm(axis)
                wi.append(a), wo.append(rotate(m[None], axis[None], np.radians(off))[0])
    for off in (0.0, 1e-4, 1e-3):                        # the normal (theta = 0 of either direction)
        n = geo.sph_to_vec(np.radians(off), 0.3)
        for t in (0.0, 20.0, 50.0):
            for p in (0.0, 1.0, 2.5):
                o = geo.sph_to_vec(np.radians(t), p)
                wi += [n, o]
                wo += [o, n]
    cv = model.curves
    nodes = np.arange(1, min(cv.n_measured + 2, cv.n)) * cv.step
    nodes = nodes[nodes < np.radians(40.0)]
    for psi in (0.0, 45.0, 90.0, 135.0, 22.5):
        for d in (-1e-3, 0.0, 1e-3):
            a, b = geo.half_diff_to_dirs(nodes + np.radians(d), np.radians(psi), np.full_like(nodes, np.pi / 4),
                                         np.zeros_like(nodes))
            wi += list(a)
            wo += list(b)
    v = rng.normal(size=(400, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    wi += list(v[:200])
    wo += list(v[200:])
    return np.array(wi), np.array(wo)


def moved(wo, rng):
    """wo turned by MOVE_DEG about a random axis perpendicular to it."""
    axis = np.cross(wo, rng.normal(size=wo.shape))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return rotate(wo, axis, np.radians(MOVE_DEG))


def continuity_models():
    satin = example_model("kes").with_params(diffuse=0.0)
    return {
        "kes satin": satin,
        "kes-microfacet satin": example_model("kes-microfacet").with_params(diffuse=0.0, specular=1.0),
        "kes twill": model_from_dict({"model": "kes", "params": {
            **{k: v for k, v in example_model("kes").to_dict()["params"].items() if k not in CURVE_NAMES},
            **{n: example_model("kes").params[n] * s for n, s in zip(CURVE_NAMES, (1.0, 1.6, 1.0, 0.5))},
            "diffuse": 0.0}}),
        "kes satin four-leaf": satin.with_params(correction_a=4.0, correction_b=0.9, correction_c=50.0),
        "kes with a pole": model_from_dict({"model": "kes", "params": {
            "theta_h_step_deg": 5.0, "rho_0": [0.01, 1.0, 0.5], "rho_45": [1.0, 1.0, 0.5],
            "rho_90": [1.0, 1.0, 0.5], "rho_135": [1.0, 1.0, 0.5]}}),
    }


@pytest.mark.parametrize("precision", ["reference", "float64", "float32"])
@pytest.mark.parametrize("label", list(continuity_models()))
def test_a_small_move_makes_a_small_change(label, precision):
    """Continuity everywhere, the mirror direction and the normal included (no pinch point):
    turning wo by 1e-4 degrees changes f by at most 1e-2 relative."""
    model = continuity_models()[label]
    rng = np.random.default_rng(11)
    wi, wo = continuity_pairs(model, rng)
    wo2 = moved(wo, rng)
    if precision == "reference":
        f, g = model.reference(wi, wo), model.reference(wi, wo2)
    else:
        f, g = evaluate(model, wi, wo, precision), evaluate(model, wi, wo2, precision)
    big = f[:, 2] > 1e-6 * f[:, 2].max()
    change = rel(f[big, 2], g[big, 2])
    assert change.max() <= CONTINUITY_REL, (label, float(change.max()))


def test_mirror_value_is_the_orientation_average_and_the_blend_is_narrow():
    """At theta_h = 0 the value is 1 / mean(1/rho_k); from theta_b = 0.99 step (just inside the first
    node) on, (1) is untouched (the measured values are reproduced exactly on the specular plane at the nodes)."""
    model = example_model("kes").with_params(diffuse=0.0)
    cv = model.curves
    assert cv.theta_blend == pytest.approx(np.radians(0.99 * 3.0))
    e0 = 1.0 / np.array([model.params[n][0] for n in CURVE_NAMES])
    assert cv.rho_at(np.array([0.0]), np.array([0.0]), np.array([0.0]))[0] == pytest.approx(1 / e0.mean(), 1e-14)
    th = np.array([cv.theta_blend, cv.step, 0.3])
    for k, psi in enumerate(np.radians([0.0, 45.0, 90.0, 135.0])):
        want = 1.0 / cv.reciprocals(th)[k]
        np.testing.assert_allclose(cv.rho_at(th, np.sin(th) * np.cos(psi), np.sin(th) * np.sin(psi)), want,
                                   rtol=1e-12)


def test_curves_are_smooth_and_shape_preserving():
    """C1 in theta_h (the derivative matches across nodes), monotone between nodes (no overshoot),
    and the tail joins the last node C1."""
    cv = example_model("kes").curves
    th_nodes = np.arange(1, cv.n - 1) * cv.step
    h = 1e-7
    e = lambda t: np.log(cv.reciprocals(t))
    left = (e(th_nodes) - e(th_nodes - h)) / h
    right = (e(th_nodes + h) - e(th_nodes)) / h
    np.testing.assert_allclose(left, right, rtol=1e-3, atol=1e-3)     # C1 at every node, the last included
    fine = np.linspace(0, (cv.n - 1) * cv.step, 20001)
    vals = cv.reciprocals(fine)
    i = np.minimum((fine / cv.step).astype(int), cv.n - 2)
    lo = np.minimum(cv.log_inv[:, i], cv.log_inv[:, i + 1])
    hi = np.maximum(cv.log_inv[:, i], cv.log_inv[:, i + 1])
    assert np.all(np.log(vals) >= lo - 1e-12) and np.all(np.log(vals) <= hi + 1e-12)


# --- the four-leaf correction ------------------------------------------------------------------

def test_four_leaf_vanishes_for_an_isotropic_fabric_and_does_not_amplify_rounding():
    iso = {"theta_h_step_deg": 3.0, **{n: [2.0, 1.5, 0.8, 0.3, 0.1] for n in CURVE_NAMES}}
    plain = model_from_dict({"model": "kes", "params": iso})
    leafy = model_from_dict({"model": "kes", "params": {**iso, "correction_a": 20.0, "correction_b": 0.5,
                                                       "correction_c": 1.0}})
    rng = np.random.default_rng(5)
    wi, wo = edge_pairs(rng)
    np.testing.assert_array_equal(leafy.reference(wi, wo), plain.reference(wi, wo))  # u = 0: no 0^0 = 1
    # next to a measured orientation the term grows no faster than |sin 4 psi| (c >= 1)
    satin = example_model("kes").with_params(diffuse=0.0, correction_a=20.0, correction_b=0.5,
                                             correction_c=1.0)
    cv, base = satin.curves, example_model("kes").curves
    th = np.full(3, 0.3)
    psi = np.array([1e-16, 1e-12, 1e-8])
    factor = cv.rho_at(th, np.sin(th) * np.cos(psi), np.sin(th) * np.sin(psi)) / \
        base.rho_at(th, np.sin(th) * np.cos(psi), np.sin(th) * np.sin(psi))
    assert np.all(factor - 1.0 <= 20.0 * 4.0 * psi * (1 + 1e-9))


# --- the normalisation against an adaptive reference ------------------------------------------

def scipy_normalisation(curves):
    """Z by nested scipy.integrate.quad (adaptive), split at the same theta breaks and octants."""
    from scipy import integrate

    def over_psi(th):
        st = math.sin(th)
        f = lambda ps: float(curves.rho_at(np.array([th]), np.array([st * math.cos(ps)]),
                                           np.array([st * math.sin(ps)]))[0])
        return sum(integrate.quad(f, k * math.pi / 4, (k + 1) * math.pi / 4, limit=200, epsabs=0,
                                  epsrel=1e-11)[0] for k in range(4)) * 2.0 * math.cos(th) * st

    br = curves.theta_breaks()
    return sum(integrate.quad(over_psi, a, b, limit=100, epsabs=0, epsrel=1e-11)[0]
               for a, b in zip(br[:-1], br[1:]))


Z_REL = 1e-6  # the stated bound of kescl.models.kes.hemisphere_rule (measured: formats/model.md)


def peaked_params():
    """A peaked node: 1e-8, 1e4, 1e-8 on every curve, with a bias asymmetry and the four-leaf term."""
    return {"theta_h_step_deg": 3.0, "rho_0": [1e-8, 1e4, 1e-8], "rho_45": [1e-8, 3e3, 1e-8],
            "rho_90": [1e-8, 1e4, 1e-8], "rho_135": [1e-8, 5e3, 1e-8],
            "correction_a": 4.0, "correction_b": 0.9, "correction_c": 50.0}


def test_normalisation_matches_adaptive_quadrature():
    model = model_from_dict({"model": "kes-microfacet", "params": peaked_params()})
    assert model.z == pytest.approx(scipy_normalisation(model.curves), rel=Z_REL)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["satin", "twill-leaf", "anisotropic-spike"])
def test_normalisation_matches_adaptive_quadrature_slow(which):
    base = example_model("kes-microfacet").to_dict()["params"]
    params = {"satin": base,
              "twill-leaf": {**base, "rho_45": (np.array(base["rho_45"]) * 1.6).tolist(),
                             "correction_a": 4.0, "correction_b": 0.9, "correction_c": 50.0},
              "anisotropic-spike": {"theta_h_step_deg": 3.0, "rho_0": [1e4, 1e-8, 1e-8],
                                    "rho_45": [1.0, 1.0, 1e-3], "rho_90": [1e-8, 1e-4, 1e-8],
                                    "rho_135": [3.0, 1e2, 1e-8]}}[which]
    model = model_from_dict({"model": "kes-microfacet", "params": params})
    assert model.z == pytest.approx(scipy_normalisation(model.curves), rel=Z_REL)


# --- the Smith table against an adaptive reference ---------------------------------------------

def scipy_backfacing(model, theta, phi):
    """B(w) = integral of max(-w.m, 0) D(m) dm by nested scipy.integrate.quad (adaptive): in psi
    over the back-facing arc only (its ends are the kink), split at the octants; in theta_h at
    the model's breaks and where the arc appears (theta_h = 90 deg - theta)."""
    from scipy import integrate

    cv, ct, stt = model.curves, math.cos(theta), math.sin(theta)

    def over_psi(tm):
        sm, cm = math.sin(tm), math.cos(tm)
        c = -ct * cm / max(stt * sm, 1e-300)  # back-facing where cos(psi - phi) < c
        if c <= -1.0:
            return 0.0
        f = lambda ps: (-(stt * sm * math.cos(ps - phi) + ct * cm)
                        * float(cv.rho_at(np.array([tm]), np.array([sm * math.cos(ps)]),
                                          np.array([sm * math.sin(ps)]))[0]))
        a, b = phi + math.acos(c), phi + 2 * math.pi - math.acos(c)
        cuts = [a, *(k * math.pi / 4 for k in range(-8, 17) if a < k * math.pi / 4 < b), b]
        return sm * sum(integrate.quad(f, u, v, limit=200, epsabs=0, epsrel=1e-10)[0]
                        for u, v in zip(cuts[:-1], cuts[1:]))

    br = np.unique(np.clip([*cv.theta_breaks(), 0.5 * math.pi - theta], 0.0, 0.5 * math.pi))
    return sum(integrate.quad(over_psi, a, b, limit=100, epsabs=0, epsrel=1e-10)[0]
               for a, b in zip(br[:-1], br[1:])) / model.z


G1_REL = 3e-3  # the stated bound of the Smith table's G1 = cos(theta) / (cos(theta) + B) (formats/model.md)
OFF_NODE = ((37.0, 20.0), (71.0, 100.0), (85.0, 50.0), (88.0, 0.0), (89.0, 3.0))  # (theta, phi) degrees


def broad_params():
    """A broad, biased distribution (15-degree nodes): much back-facing area away from grazing."""
    return {"theta_h_step_deg": 15.0, "rho_0": [1, 0.8, 0.5, 0.3, 0.2, 0.1, 0.05],
            "rho_45": [1, 0.7, 0.4, 0.2, 0.1, 0.05, 0.02], "rho_90": [1, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01],
            "rho_135": [1, 0.6, 0.3, 0.15, 0.08, 0.04, 0.02], "masking": "smith"}


def check_smith_table(model, directions=OFF_NODE):
    for th, ph in directions:
        t, p = math.radians(th), math.radians(ph)
        want = scipy_backfacing(model, t, p)
        w = np.array([[math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)]])
        got = float(bilinear_backfacing(model.backfacing, w)[0])
        assert abs(got - want) / (math.cos(t) + want) <= G1_REL, (th, ph, got, want)
    # at a node (theta = 90 deg, phi = 45 deg) only the quadrature is left
    node = float(model.backfacing[-1, 6])
    assert node == pytest.approx(scipy_backfacing(model, 0.5 * math.pi, math.pi / 4), rel=1e-7)


def test_smith_table_matches_adaptive_quadrature():
    check_smith_table(model_from_dict({"model": "kes-microfacet", "params": broad_params()}),
                      OFF_NODE[1::2])


def test_z_and_the_smith_table_split_at_the_leaf_are_the_plain_rule_sums():
    """Kept split at the four-leaf factor (so a fit moving a, b, c reuses the rest), Z and B are
    still the plain rule's sums of rho, reordered."""
    from kescl.models.kes import MASK_NP, MASK_NT, hemisphere_rule

    model = model_from_dict({"model": "kes-microfacet", "params": {
        **broad_params(), "correction_a": 1.5, "correction_b": 0.8, "correction_c": 6.0}})
    cv = model.curves
    T, P, W = hemisphere_rule(cv)
    st_ = np.sin(T)
    plain_z = 2.0 * np.sum(cv.rho_at(T, st_ * np.cos(P), st_ * np.sin(P)) * np.cos(T) * W)
    assert model.z == pytest.approx(plain_z, rel=1e-13)
    T, P, W = hemisphere_rule(cv, 2.0 * math.pi)
    st_ = np.sin(T)
    m = np.stack(np.broadcast_arrays(st_ * np.cos(P), st_ * np.sin(P), np.cos(T)), -1).reshape(-1, 3)
    d = (cv.rho_at(T, st_ * np.cos(P), st_ * np.sin(P)) * W).ravel() / model.z
    for i, j in ((MASK_NT - 1, 6), (30, 0), (40, 13), (12, 21)):
        t, p = math.acos(1.0 - i / (MASK_NT - 1)), j * math.pi / MASK_NP
        w = np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])
        assert model.backfacing[i, j] == pytest.approx(np.sum(np.maximum(-(m @ w), 0.0) * d), rel=1e-12)


def test_the_smith_tables_device_prefix_sums_are_the_direct_numpy_sum():
    """kes_backfacing_prefix / kes_backfacing_table (OpenCL, float64, arcs of psi) against
    backfacing_area_reference (every rule point for every table direction): a broad lobe with a
    mild leaf, the narrow satin lobe (most rows reach few directions), and the satin with a
    sharp leaf (c = 50, the prefix sums' differences taken across peaks 1e10 apart)."""
    from kescl.models import kes

    satin = example_model("kes-microfacet").with_params(masking="smith")
    for model in (model_from_dict({"model": "kes-microfacet", "params": {
                      **broad_params(), "correction_a": 1.5, "correction_b": 0.8, "correction_c": 6.0}}),
                  satin, satin.with_params(correction_a=2.0, correction_b=1.3, correction_c=50.0)):
        want = kes.backfacing_area_reference(model.params)
        assert want.max() > 0.05 and np.count_nonzero(want) > 0.9 * want.size
        np.testing.assert_allclose(model.backfacing, want, rtol=1e-12, atol=1e-14 * want.max())


def test_the_smith_table_is_kept_while_only_diffuse_specular_and_eta_move():
    from kescl.models import kes

    model = model_from_dict({"model": "kes-microfacet", "params": {**broad_params(), "correction_a": 0.5}})
    model.pack()
    tables, rules = kes._backfacing_table.cache_info().misses, kes._backfacing_rule.cache_info().misses
    moved = model.with_params(diffuse=[0.1, 0.2, 0.3], specular=[0.5, 0.4, 0.3], eta=2.0)
    np.testing.assert_array_equal(moved.pack()[-model.backfacing.size:], model.backfacing.ravel())
    assert kes._backfacing_table.cache_info().misses == tables
    # new four-leaf parameters: a new table, on the rule kept on the device
    leaf = model.with_params(correction_a=2.0, correction_b=1.5, correction_c=9.0)
    assert not np.array_equal(leaf.backfacing, model.backfacing)
    assert kes._backfacing_table.cache_info().misses == tables + 1
    assert kes._backfacing_rule.cache_info().misses == rules


def test_curves_for_new_leaf_parameters_are_built_as_from_scratch():
    """curves_of keeps a shape's curves and rebuilds only the leaf's tables for a new a, b, c
    (KesCurves.with_leaf): every attribute is what KesCurves builds from scratch, bit for bit;
    a new shape (a curve, the step, the pole cap, the tail) gives curves of its own."""
    from kescl.models import kes

    base = {**broad_params(), "correction_a": 0.5, "correction_b": 0.8, "correction_c": 4.0}
    base = model_from_dict({"model": "kes-microfacet", "params": base}).params
    rho0 = base["rho_0"].copy()
    rho0[3] *= 1.5
    variants = [{}, {"correction_a": 2.0}, {"correction_b": 1.7}, {"correction_c": 9.0},
                {"correction_a": 0.0, "correction_b": 3.0, "correction_c": 1.0},
                {"rho_0": rho0}, {"pole_cap": 5.0}, {"tail_efold_deg": 2.0}]
    built = []
    for change in variants:
        params = {**base, **change}
        cached, fresh = kes.curves_of(params), KesCurves(params)
        assert vars(cached).keys() == vars(fresh).keys()
        for k, v in vars(fresh).items():
            assert np.array_equal(getattr(cached, k), v), k
        built.append(cached)
    # each variant changed what it names: its curves differ from the base's
    for cv, change in zip(built[1:], variants[1:]):
        assert any(not np.array_equal(getattr(cv, k), getattr(built[0], k))
                   for k in ("coef", "leaf_coef", "a", "c", "inv_cap", "k_tail")), change


def test_smith_tables_made_in_threads_on_one_rule_are_the_serial_ones():
    """A rule's device buffers are rewritten by every table: tables made at once in threads (a Dask
    worker may run fits so) come out as made one after another."""
    from concurrent.futures import ThreadPoolExecutor

    from kescl.models import kes

    base = model_from_dict({"model": "kes-microfacet", "params": {**broad_params(), "correction_a": 0.5}})
    curves = [base.with_params(correction_a=0.5 + 0.1 * k, correction_c=3.0 + k).curves for k in range(16)]
    rule = kes._backfacing_rule(kes._distribution_key(base.params)[: len(kes.SHAPE_PARAMS)])
    serial = [rule.sums(cv) for cv in curves]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(rule.sums, curves))
    for want, got in zip(serial, threaded):
        np.testing.assert_array_equal(got, want)


def test_a_smith_table_on_a_kept_rule_equals_one_on_a_fresh_rule():
    """The device buffers a rule keeps (prefix sums, leaf weights) are rewritten by every table:
    a table made after others on the same rule is the one a fresh rule gives, bit for bit."""
    from kescl.models import kes

    model = model_from_dict({"model": "kes-microfacet", "params": {
        **broad_params(), "correction_a": 0.5, "correction_b": 0.8, "correction_c": 4.0}})
    model.backfacing
    moved = model.with_params(correction_a=1.5, correction_b=1.3, correction_c=7.0)
    table = moved.backfacing
    for cache in (kes._backfacing_table, kes._backfacing_rule):
        cache.cache_clear()
    fresh = model_from_dict({"model": "kes-microfacet", "params": moved.to_dict()["params"]}).backfacing
    np.testing.assert_array_equal(table, fresh)
    assert not np.allclose(table, model.backfacing, rtol=1e-3)


@pytest.mark.slow
def test_smith_table_matches_adaptive_quadrature_slow():
    check_smith_table(model_from_dict({"model": "kes-microfacet", "params": broad_params()}))
    check_smith_table(example_model("kes-microfacet").with_params(masking="smith"))


@pytest.mark.parametrize("masking", MASKING)
def test_microfacet_albedo_of_a_peaked_node_is_at_most_one(masking):
    """The case that once gave albedo 1.22 at normal incidence and 3.7 at 89.5 degrees."""
    p = {"theta_h_step_deg": 3.0, **{n: [1e-8, 1e4, 1e-8] for n in CURVE_NAMES}, "eta": 3.0,
         "diffuse": 0.0, "specular": 1.0, "masking": masking}
    model = model_from_dict({"model": "kes-microfacet", "params": p})
    for t in (0.0, 30.0, 60.0, 80.0, 89.5):
        a = directional_albedo(model, geo.sph_to_vec(np.radians(t), 0.0))
        assert np.all(a <= 1.0 + 1e-6) and np.all(a > 0.2), (t, a)  # F(0) = 0.25 at eta = 3
    e = energy(model)
    assert e.max_albedo <= 1.0 + 1e-6 and np.isfinite(e.peak)


def test_an_isotropic_capture_fits_no_four_leaf_pattern():
    """Seed mode on an isotropic fabric (1% noise): the fitted eq. (3) term stays within noise of
    nothing (it once came out a = -0.42, c at its 0.5 bound: rho(22.5 deg) / rho(0 deg) = 0.58)."""
    from kescl.fit import fit_model
    from test_fit_common import FULL_REDUCED_POSES, SPECULAR_POSES, model_capture

    curve = (0.02 + 3.0 * np.exp(-(np.arange(15) * 3.0 / 12.0) ** 2)).tolist()
    truth = model_from_dict({"model": "kes", "params": {"theta_h_step_deg": 3.0, "diffuse": 0.1,
                                                       **{n: curve for n in CURVE_NAMES}}})
    caps = [model_capture(truth, SPECULAR_POSES, noise=0.01, seed=1),
            model_capture(truth, FULL_REDUCED_POSES, noise=0.01, seed=2)]
    model, _ = fit_model(caps, "kes", mode="seed", seed=0, fix={"specular": 1.0})
    cv = model.curves
    th = np.radians(np.arange(3.0, 31.0, 3.0))
    leaf = lambda psi: cv.rho_at(th, np.sin(th) * np.cos(psi), np.sin(th) * np.sin(psi))
    plain = model.with_params(correction_a=0.0).curves
    ratio = leaf(np.radians(22.5)) / plain.rho_at(th, np.sin(th) * np.cos(np.radians(22.5)),
                                                 np.sin(th) * np.sin(np.radians(22.5)))
    assert np.all(np.abs(ratio - 1.0) <= 0.03), (model.params["correction_a"], ratio)
