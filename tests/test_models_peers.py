"""The analytic peers ward-aniso and ashikhmin-shirley: kernels against their float64
references, reciprocity, bounded albedo, and tabulation of the example model files.

Bounds (docs/architecture.md, "Two implementations of every model"): the float64
kernel within 1e-12 relative wherever the reference exceeds 1e-300; the
float32 kernel within FLOAT32_REL relative wherever the value exceeds 1e-6 of
the lobe peak (f at wi = wo = n), and within FLOAT32_REL of that floor below it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kescl.models import MODELS, load_model

pytest.importorskip("pyopencl")

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PEERS = ("ward-aniso", "ashikhmin-shirley")
FLOAT64_REL = 1e-12
FLOAT32_REL = 1e-5
FLOOR_OF_PEAK = 1e-6

PARAM_SETS = {
    "ward-aniso": [
        dict(alpha_x=0.35, alpha_y=0.12, diffuse=[0.3, 0.04, 0.05], specular=0.06),
        dict(alpha_x=1e-3, alpha_y=1e-3, diffuse=0.0, specular=1.0),
        dict(alpha_x=1e-3, alpha_y=0.5, diffuse=[0.0, 0.5, 1.0], specular=[1.0, 0.3, 0.0]),
        dict(alpha_x=1.0, alpha_y=1.0, diffuse=1.0, specular=10.0),
    ],
    "ashikhmin-shirley": [
        dict(nu=15, nv=140, specular=0.05, diffuse=[0.3, 0.04, 0.05]),
        # red: Rs = Rd = 0 leaves the Fresnel tail (1 - k)^5 alone; blue: Rs = 1, the bare lobe
        dict(nu=1, nv=1, specular=[0.0, 0.5, 1.0], diffuse=[0.0, 0.5, 0.0]),
        dict(nu=1e5, nv=1e5, specular=0.04, diffuse=0.5),
        dict(nu=10, nv=1e4, specular=[0.0, 1.0, 0.2], diffuse=1.0),
    ],
}

CASES = [(name, i) for name in PEERS for i in range(len(PARAM_SETS[name]))]


def model_for(case):
    name, i = case
    return MODELS[name](PARAM_SETS[name][i])


def kernel(model, wi, wo, precision):
    from kescl.cl.evaluate import evaluate

    return evaluate(model, wi, wo, precision)


# --- directions ----------------------------------------------------------------------

def sph(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)


def upper_hemisphere(rng, n):
    return sph(np.arccos(rng.uniform(0.0, 1.0, n)), rng.uniform(0.0, 2 * np.pi, n))


def reflect(wi, h):
    return 2.0 * np.sum(wi * h, axis=1, keepdims=True) * h - wi


def lobe_pairs(rng, n):
    """Pairs whose half vector lies within ~1e-3 ... 1 rad of the normal (inside sharp lobes)."""
    wi = upper_hemisphere(rng, n)
    spread = 10.0 ** rng.uniform(-3.5, 0.0, n)
    h = sph(np.minimum(np.abs(rng.normal(0.0, spread)), 1.5), rng.uniform(0.0, 2 * np.pi, n))
    wo = reflect(wi, h)
    keep = wo[:, 2] > 0
    return wi[keep], wo[keep]


def adversarial_pairs():
    """Grazing, theta_h = 0 exactly, theta_d = 0, -> 0 and -> 90 degrees, normal incidence."""
    wi, wo = [], []
    phis = np.radians([0.0, 17.0, 45.0, 90.0, 133.0])
    for t in np.radians([89.99, 89.9, 85.0, 60.0, 30.0, 1e-3, 0.0]):
        for p in phis:
            w = sph(t, p)
            wi += [w, w]
            wo += [w * [-1.0, -1.0, 1.0], w]  # theta_h = 0 exactly; wi = wo (theta_d = 0)
    for t in np.radians([89.98, 60.0, 30.0, 0.5]):
        for step in (1e-2, 1e-4, 1e-6):  # near retro-reflection: theta_d ~ step / 2
            for p in phis:
                wi += [sph(t, p), sph(t, p)]
                wo += [sph(t + step, p), sph(t, p + step)]
    for ti in np.radians([89.99, 89.9, 80.0]):
        for to in np.radians([89.99, 89.0, 45.0, 0.0]):
            for dp in np.radians([180.0, 179.99, 179.0, 170.0, 90.0, 0.01]):
                for p in phis:
                    wi.append(sph(ti, p))
                    wo.append(sph(to, p + dp))
    return np.array(wi), np.array(wo)


def below_horizon_pairs(rng, n):
    """wi, wo or both below the horizon, or exactly in the surface plane (z = 0)."""
    wi, wo = upper_hemisphere(rng, n), upper_hemisphere(rng, n)
    third = n // 3
    wi[:third, 2] *= -1.0
    wo[third:2 * third, 2] *= -1.0
    wi[2 * third:, 2] *= -1.0
    wo[2 * third:, 2] *= -1.0
    in_plane = sph(np.full(n, np.pi / 2), rng.uniform(0.0, 2 * np.pi, n))
    in_plane[:, 2] = 0.0
    above = upper_hemisphere(rng, n)
    return (np.concatenate([wi, in_plane, above, in_plane]),
            np.concatenate([wo, above, in_plane, -in_plane]))  # last: wi = -wo, h undefined


@pytest.fixture
def seeded_rng():
    return np.random.default_rng(7)


def all_pairs(rng):
    parts = [(upper_hemisphere(rng, 20000), upper_hemisphere(rng, 20000)), lobe_pairs(rng, 20000),
             adversarial_pairs()]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def lobe_peak(model):
    n = np.array([[0.0, 0.0, 1.0]])
    return float(model.reference(n, n).max())


# --- kernel against reference --------------------------------------------------------

@pytest.mark.parametrize("case", CASES, ids=[f"{n}-{i}" for n, i in CASES])
def test_float64_kernel_matches_reference(case, seeded_rng):
    model = model_for(case)
    wi, wo = all_pairs(seeded_rng)
    ref, got = model.reference(wi, wo), kernel(model, wi, wo, "float64")
    assert np.all(np.isfinite(got))
    # relative where ref > 1e-300; below that the kernel must be as tiny
    err = np.abs(got - ref)
    tol = FLOAT64_REL * ref + 1e-300
    worst = np.unravel_index(np.argmax(err / tol), err.shape)
    assert np.all(err <= tol), (f"rel err {err[worst] / ref[worst]:.3g} at wi={wi[worst[0]]}, "
                                f"wo={wo[worst[0]]}: ref {ref[worst]:.6g}, kernel {got[worst]:.6g}")
    assert (ref > 1e-300).mean() > 0.3  # the comparison is not vacuous


@pytest.mark.parametrize("case", CASES, ids=[f"{n}-{i}" for n, i in CASES])
def test_float32_kernel_matches_reference(case, seeded_rng):
    model = model_for(case)
    wi, wo = all_pairs(seeded_rng)
    # The reference sees the kernel's float32-rounded inputs: the bound is the kernel's.
    wi, wo = (w.astype(np.float32).astype(np.float64) for w in (wi, wo))
    ref, got = model.reference(wi, wo), kernel(model, wi, wo, "float32")
    assert np.all(np.isfinite(got)) and np.all(got >= 0)
    floor = FLOOR_OF_PEAK * lobe_peak(model)
    err = np.abs(got - ref)
    tol = FLOAT32_REL * np.maximum(ref, floor)
    worst = np.unravel_index(np.argmax(err / tol), err.shape)
    assert np.all(err <= tol), (f"err {err[worst]:.3g} (ref {ref[worst]:.6g}, floor {floor:.3g}) "
                                f"at wi={wi[worst[0]]}, wo={wo[worst[0]]}")
    assert (ref > floor).mean() > 0.1


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("case", CASES, ids=[f"{n}-{i}" for n, i in CASES])
def test_below_horizon_is_exactly_zero(case, precision, seeded_rng):
    model = model_for(case)
    wi, wo = below_horizon_pairs(seeded_rng, 3000)
    for got in (kernel(model, wi, wo, precision), model.reference(wi, wo)):
        assert np.all(got == 0.0)


@pytest.mark.parametrize("case", CASES, ids=[f"{n}-{i}" for n, i in CASES])
def test_reciprocity(case, seeded_rng):
    model = model_for(case)
    wi, wo = all_pairs(seeded_rng)
    np.testing.assert_allclose(kernel(model, wo, wi, "float64"), kernel(model, wi, wo, "float64"),
                               rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(model.reference(wo, wi), model.reference(wi, wo), rtol=1e-14, atol=0.0)


# --- energy --------------------------------------------------------------------------

def half_vector_quadrature(n_theta=400, n_phi=360):
    """Unit half vectors and their solid-angle weights over the upper hemisphere.

    Midpoint rule in v with theta_h = (pi/2) v^2, which packs nodes near the
    normal where sharp lobes live.
    """
    v = (np.arange(n_theta) + 0.5) / n_theta
    theta = 0.5 * np.pi * v * v
    phi = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    weight = np.sin(t) * (np.pi * v / n_theta)[:, None] * (2 * np.pi / n_phi)
    return sph(t, p).reshape(-1, 3), weight.ravel()


def directional_albedo(model, wi):
    """integral of f(wi, wo) cos(theta_o) dwo, in half vectors: dwo = 4 (wi.h) dwh."""
    h, w = half_vector_quadrature()
    c = h @ wi
    wo = 2.0 * c[:, None] * h - wi
    ok = (c > 0) & (wo[:, 2] > 0)
    f = model.reference(np.broadcast_to(wi, wo.shape)[ok], wo[ok])
    return np.sum(f * (wo[ok, 2] * 4.0 * c[ok] * w[ok])[:, None], axis=0)


def normalised_density_integral(model, h, w):
    """The quadrature applied to each model's normalised half-vector density (should be 1)."""
    p = model.params
    hx, hy, hz = h[:, 0], h[:, 1], h[:, 2]
    if model.name == "ward-aniso":  # Beckmann-like D with integral D h_z dwh = 1
        ax, ay = p["alpha_x"], p["alpha_y"]
        d = np.exp(-((hx / ax) ** 2 + (hy / ay) ** 2) / hz**2) / (np.pi * ax * ay * hz**4) * hz
    else:  # sqrt((nu+1)(nv+1)) / (2 pi) h_z^e
        nu, nv = p["nu"], p["nv"]
        s2 = np.maximum(hx**2 + hy**2, 1e-300)
        d = np.sqrt((nu + 1) * (nv + 1)) / (2 * np.pi) * hz ** ((nu * hx**2 + nv * hy**2) / s2)
    return np.sum(d * w)


ALBEDO_SETS = {
    "ward-aniso": [dict(alpha_x=0.05, alpha_y=0.2), dict(alpha_x=0.35, alpha_y=0.12),
                   dict(alpha_x=1.0, alpha_y=1.0)],
    "ashikhmin-shirley": [dict(nu=1, nv=1), dict(nu=15, nv=140), dict(nu=1000, nv=3000)],
}
ALBEDO_CASES = [(name, i) for name in PEERS for i in range(len(ALBEDO_SETS[name]))]


@pytest.mark.parametrize("case", ALBEDO_CASES, ids=[f"{n}-{i}" for n, i in ALBEDO_CASES])
def test_directional_albedo_at_most_one(case):
    name, i = case
    # Specular lobe only, at full strength: rho_d = 0, rho_s = 1 (AS: Rs = 1, so F = 1, f_d = 0).
    model = MODELS[name]({**ALBEDO_SETS[name][i], "diffuse": 0.0, "specular": 1.0})
    h, w = half_vector_quadrature()
    quadrature_error = abs(normalised_density_integral(model, h, w) - 1.0)
    assert quadrature_error < 2e-4  # else the albedo values below are not to be trusted
    for theta_i in np.radians([0.0, 30.0, 60.0, 80.0, 89.0]):
        for phi_i in (0.0, 0.5 * np.pi, 0.3):
            albedo = directional_albedo(model, sph(theta_i, phi_i))
            assert np.all(albedo <= 1.0 + 2 * quadrature_error + 1e-6), (theta_i, phi_i, albedo)
            assert np.all(albedo > 0.2)  # and not vacuously small


# --- tabulation of the example models --------------------------------------------------

SMALL_SHAPE = (30, 30, 60)
N_AZIMUTH = 16


@pytest.fixture(scope="module", params=PEERS)
def example_table(request):
    from kescl.tabulate import tabulate_iso

    model = load_model(EXAMPLES / f"{request.param}.json")
    return model, tabulate_iso(model, n_azimuth=N_AZIMUTH, shape=SMALL_SHAPE, show_progress=False)


def test_example_table_is_finite_and_nonnegative(example_table):
    model, table = example_table
    assert table.rgb.shape == SMALL_SHAPE + (3,)
    assert np.all(np.isfinite(table.rgb)) and np.all(table.rgb >= 0)
    assert np.all(table.rgb[table.valid].max(axis=-1) > 0)
    assert np.all(table.rgb[~table.valid] == 0)


# drivers.cl builds the grid's wi, wo in float32 from rounded sines and cosines,
# so their z components carry an absolute error of about 1.6e-8 (measured). A
# model term proportional to cos(theta) (the Ashikhmin-Shirley diffuse term at
# grazing) then inherits a relative error of about that / cos(theta); the kernel
# arithmetic itself stays within FLOAT32_REL.
GRID_Z_ERR = 3e-8


def test_example_table_matches_reference(example_table):
    from kescl.tabulate import azimuth_angles, cell_directions, computed_cells, tabulate_iso_reference

    model, table = example_table
    i, j, k, _ = computed_cells(model, SMALL_SHAPE)
    sel = np.random.default_rng(3).choice(len(i), size=2000, replace=False)
    i, j, k = i[sel], j[sel], k[sel]
    ref = tabulate_iso_reference(model, i, j, k, N_AZIMUTH, SMALL_SHAPE)
    got = table.rgb[i, j, k]
    wi, wo = cell_directions(i, j, k, azimuth_angles(N_AZIMUTH), SMALL_SHAPE)
    cos_min = np.minimum(wi[..., 2], wo[..., 2]).min(axis=1)[:, None]
    floor = FLOOR_OF_PEAK * lobe_peak(model)
    rel = np.abs(got - ref) / np.maximum(ref, floor)
    assert np.all(rel <= FLOAT32_REL + GRID_Z_ERR / cos_min), f"max rel err {rel.max():.3g}"
    assert np.all(rel[cos_min[:, 0] > 0.05] <= FLOAT32_REL)
