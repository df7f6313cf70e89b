"""The virtual fabric: a normalised NDF, consistent Smith masking, reciprocity, the seed's features."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kescl.capture.fabric import FABRICS, VirtualFabric
from kescl.errors import KesclError
from kescl.geometry import sph_to_vec


def _hemisphere_grid(n_theta=240, n_phi=360):
    """Midpoint quadrature of the upper hemisphere: directions (N, 3) and solid angles (N,)."""
    t = (np.arange(n_theta) + 0.5) * (math.pi / 2 / n_theta)
    p = (np.arange(n_phi) + 0.5) * (2 * math.pi / n_phi)
    tt, pp = np.meshgrid(t, p, indexing="ij")
    dw = np.sin(tt) * (math.pi / 2 / n_theta) * (2 * math.pi / n_phi)
    return sph_to_vec(tt.ravel(), pp.ravel()), dw.ravel()


@pytest.fixture(scope="module")
def grid():
    return _hemisphere_grid()


def _specular_plane(fabric, psi_deg):
    """BRDF (red) along the seed's Step-1 curve: incidence 87..3 degrees, theta_d = 45."""
    ti = np.radians(np.arange(87.0, 2.0, -3.0))
    wi = sph_to_vec(ti, np.radians(psi_deg))
    wo = sph_to_vec(np.pi / 2 - ti, np.radians(psi_deg + 180.0))
    return fabric.true_brdf(wi, wo)[:, 0]


@pytest.mark.parametrize("name", sorted(FABRICS))
def test_ndf_is_normalised(name, grid):
    m, dw = grid
    fabric = VirtualFabric(name)
    assert (fabric.ndf(m) * m[:, 2] * dw).sum() == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("name", ["satin", "twill", "acetate"])
def test_smith_lambda_matches_the_ndf(name, grid):
    """The projected area of visible normals equals cos(theta_o) (Heitz 2014, eq. 15)."""
    m, dw = grid
    fabric = VirtualFabric(name)
    d = fabric.ndf(m) * dw
    for theta in (20.0, 55.0, 80.0):
        for phi in (0.0, 30.0, 90.0, 135.0):
            wo = sph_to_vec(math.radians(theta), math.radians(phi))
            g1 = 1.0 / (1.0 + fabric.smith_lambda(wo[None])[0])
            projected = g1 * (d * np.clip(m @ wo, 0, None)).sum()
            assert projected == pytest.approx(math.cos(math.radians(theta)), rel=3e-3)


@pytest.mark.parametrize("name", sorted(FABRICS))
def test_brdf_is_reciprocal_positive_and_zero_below_horizon(name, dir_pairs):
    wi, wo = dir_pairs
    fabric = VirtualFabric(name)
    f = fabric.true_brdf(wi, wo)
    assert f.shape == (len(wi), 3) and f.dtype == np.float64
    assert np.all(np.isfinite(f)) and np.all(f > 0)
    np.testing.assert_allclose(f, fabric.true_brdf(wo, wi), rtol=1e-12, atol=0)
    below = wo * np.array([1.0, 1.0, -1.0])
    assert np.all(fabric.true_brdf(wi, below) == 0)


@pytest.mark.parametrize("name", sorted(FABRICS))
def test_white_furnace_albedo_is_at_most_one(name):
    m, dw = _hemisphere_grid(120, 180)
    fabric = VirtualFabric(name)
    for theta in (0.0, 45.0, 80.0):
        wi = np.repeat(sph_to_vec(math.radians(theta), 0.3)[None], len(m), axis=0)
        albedo = (fabric.true_brdf(wi, m) * m[:, 2:3] * dw[:, None]).sum(axis=0)
        assert np.all(albedo < 1.0) and np.all(albedo > fabric.diffuse)


def test_satin_has_a_specular_peak_and_the_weft_bumps_in_the_warp_plane():
    """Seed Fig. 12: peak at the mirror direction, two side bumps in the warp (psi = 90) curve."""
    curve = _specular_plane(VirtualFabric("satin"), 90.0)
    mid = len(curve) // 2                      # incidence 45: the mirror direction
    assert np.argmax(curve[mid - 5:mid + 6]) == 5
    inner = curve[1:-1]
    local_max = np.flatnonzero((inner > curve[:-2]) & (inner > curve[2:])) + 1
    assert len(local_max) == 3                 # the peak and one bump on each side
    np.testing.assert_allclose(curve, curve[::-1], rtol=1e-12)   # symmetric about the mirror


def test_bias_option_breaks_the_45_135_symmetry():
    satin, twill = VirtualFabric("satin"), VirtualFabric("twill")
    np.testing.assert_allclose(_specular_plane(satin, 45.0), _specular_plane(satin, 135.0), rtol=1e-12)
    a, b = _specular_plane(twill, 45.0), _specular_plane(twill, 135.0)
    assert np.max(np.abs(a / b - 1)) > 0.2


def test_acetate_has_a_lower_index_and_heavier_slope_tails():
    """Its NDF along the warp falls faster near the peak and slower far from it than the satin's."""
    satin, acetate = VirtualFabric("satin"), VirtualFabric("acetate")
    assert acetate.eta < satin.eta
    t = np.radians([0.0, 2.0, 50.0])
    m = np.stack([np.zeros(3), np.sin(t), np.cos(t)], axis=1)   # tilted toward the warp (y)
    ds, da = satin.ndf(m), acetate.ndf(m)
    assert da[1] / da[0] < ds[1] / ds[0]          # a sharper core
    assert da[2] / da[0] > 10.0 * ds[2] / ds[0]   # longer skirts


def test_dyed_fibre_lobe_is_coloured_on_the_fibre_cone_and_off_the_mirror():
    """The dye-tinted lobe lies where t.(wi + wo) = 0 for the warp fibres (t = y), mirror or not."""
    dyed, satin = VirtualFabric("dyed"), VirtualFabric("satin")
    # light and camera in the weft-normal plane (wi_y + wo_y = 0), 20 degrees off the mirror direction
    wi = sph_to_vec(np.radians(40.0), 0.0)[None]
    wo = sph_to_vec(np.radians(60.0), np.pi)[None]
    extra = (dyed.true_brdf(wi, wo) - satin.true_brdf(wi, wo))[0] - (dyed.diffuse - satin.diffuse) / math.pi
    assert extra[0] > 3.0 * extra[2] > 0            # red dye: the lobe is coloured
    off = sph_to_vec(np.radians(60.0), np.radians(90.0))[None]       # wi_y + wo_y = 0.87
    far = (dyed.true_brdf(wi, off) - satin.true_brdf(wi, off))[0] - (dyed.diffuse - satin.diffuse) / math.pi
    assert far[0] < 0.2 * extra[0]


def test_unknown_fabric_or_parameter_is_one_sentence():
    with pytest.raises(KesclError, match="unknown virtual fabric 'velvet'"):
        VirtualFabric("velvet")
    with pytest.raises(KesclError, match="unknown virtual-fabric parameter"):
        VirtualFabric("satin", shininess=3)
