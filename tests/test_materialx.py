"""kescl.materialx against MaterialX's own library: the analytic fits' constants read from
the GLSL sources MaterialX ships, and the closures' float64 transcriptions checked against
those fits by numerical integration (a wrong D, G or sheen NDF would not integrate to them)."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from kescl import materialx as kx

mx = pytest.importorskip("MaterialX", reason="the test extra installs MaterialX")
GENGLSL = Path(mx.__file__).parent / "libraries" / "pbrlib" / "genglsl"


def _glsl(name: str) -> str:
    return (GENGLSL / "lib" / name).read_text()


def _function(src: str, name: str) -> str:
    start = src.index(name)
    return src[start:src.index("\n}", start)]


def _vectors(body: str, kind: str) -> np.ndarray:
    return np.array([[float(v) for v in m.split(",")] for m in re.findall(rf"{kind}\(([^)]*)\)", body)])


def test_albedo_fit_constants_are_materialx_own():
    ggx = _function(_glsl("mx_microfacet_specular.glsl"), "vec3 mx_ggx_dir_albedo_analytic")
    np.testing.assert_array_equal(_vectors(ggx, "vec4"), kx.GGX_DIR_ALBEDO_COEFFS)
    sheen = _function(_glsl("mx_microfacet_sheen.glsl"), "float mx_imageworks_sheen_dir_albedo_analytic")
    np.testing.assert_array_equal(_vectors(sheen, "vec2"), kx.SHEEN_DIR_ALBEDO_COEFFS)
    assert "1e-8" in (GENGLSL.parent.parent / "stdlib" / "genglsl" / "lib" / "mx_math.glsl").read_text()
    assert "clamp(anisotropy, 0.0, 0.98)" in (GENGLSL / "mx_roughness_anisotropy.glsl").read_text()


def _hemisphere(n: int = 400):
    """A midpoint grid over the upper hemisphere in (cos theta, phi) and its solid-angle weight."""
    u = (np.arange(n) + 0.5) / n
    phi = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * math.pi
    c, p = np.meshgrid(u, phi, indexing="ij")
    s = np.sqrt(1 - c * c)
    w = np.stack([s * np.cos(p), s * np.sin(p), c], axis=-1).reshape(-1, 3)
    return w, (1.0 / n) * (2 * math.pi / (2 * n))


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.6])
@pytest.mark.parametrize("n_v", [0.3, 0.7, 0.95])
def test_ggx_lobe_integrates_to_materialx_directional_albedo(alpha, n_v):
    """int D G / (4 NdotV) dL (F = 1) is the single-scattering albedo mx_ggx_dir_albedo fits."""
    wl, dw = _hemisphere()
    wv = np.tile([math.sqrt(1 - n_v * n_v), 0.0, n_v], (len(wl), 1))
    h = wl + wv
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    d = kx.ggx_ndf(h, (alpha, alpha))
    g = kx.ggx_smith_g2(np.maximum(wl[:, 2], kx.M_FLOAT_EPS), n_v, alpha)
    e_num = float(np.sum(d * g / (4 * n_v)) * dw)
    e_fit = float(kx.ggx_dir_albedo(np.array([n_v]), alpha, 1.0, 1.0)[0])
    assert e_num == pytest.approx(e_fit, abs=0.02)


@pytest.mark.parametrize("rough", [0.3, 0.6])
@pytest.mark.parametrize("n_v", [0.4, 0.8])
def test_sheen_lobe_integrates_to_materialx_directional_albedo(rough, n_v):
    wl, dw = _hemisphere()
    wv = np.tile([math.sqrt(1 - n_v * n_v), 0.0, n_v], (len(wl), 1))
    response, throughput = kx.sheen_reflection(wl, wv, 1.0, (1.0, 1.0, 1.0), rough)
    e_num = float(np.sum(response[:, 0]) * dw)          # response already carries NdotL
    e_fit = 1.0 - float(throughput[0, 0])
    assert e_num == pytest.approx(e_fit, rel=0.05)


def test_dielectric_lobe_follows_its_tangent_rotation():
    """Rotation 0.25 turns the stretched axis from the weft (x) to the warp (y)."""
    wi = np.array([[math.sin(0.6), 0.0, math.cos(0.6)]])
    wo_x = np.array([[-math.sin(0.9), 0.0, math.cos(0.9)]])     # off-specular along x
    wo_y = np.array([[-math.sin(0.6), math.sin(0.3), 0.0]])
    wo_y[0, 2] = math.sqrt(1 - wo_y[0, 0] ** 2 - wo_y[0, 1] ** 2)
    alpha = kx.roughness_anisotropy(0.5, 0.8)
    assert alpha[0] > alpha[1]
    lobe = lambda wo, rot: kx.dielectric_reflection(wi, wo, 1.0, (1, 1, 1), 1.5, alpha, rot, 0.8)[0][0, 0]
    assert lobe(wo_x, 0.0) > lobe(wo_x, 0.25)   # stretched along x, the x-off-specular is brighter
    assert lobe(wo_y, 0.25) > lobe(wo_y, 0.0)


def test_standard_surface_layers_conserve_energy():
    """White base, specular and coat: the network reflects about what arrives (white furnace;
    MaterialX's albedo scaling of the layers below is an approximation, good to a few percent)."""
    wl, dw = _hemisphere(200)
    for n_v in (0.2, 0.6, 0.95):
        wv = np.tile([math.sqrt(1 - n_v * n_v), 0.0, n_v], (len(wl), 1))
        inputs = {"base_color": (1, 1, 1), "specular_roughness": 0.4, "specular_anisotropy": 0.5,
                  "coat": 1.0, "coat_roughness": 0.3, "coat_anisotropy": 0.5, "coat_rotation": 0.25}
        albedo = float(np.sum(kx.standard_surface_response(inputs, wl, wv)[:, 0]) * dw)
        assert 0.85 < albedo < 1.05, (n_v, albedo)


# --- OpenPBR Surface ------------------------------------------------------------------

def test_open_pbr_constants_and_defaults_are_materialx_own():
    src = _glsl("mx_microfacet_sheen.glsl")
    for name, numbers in (("float mx_zeltner_sheen_dir_albedo", ("0.0206607", "1.58491", "0.0379424", "1.32227",
                                                                 "-0.193854", "-1.14885", "1.7932", "0.95943",
                                                                 "0.046391", "0.000654023", "-0.0207818",
                                                                 "0.119681", "1.26264", "-1.92021")),
                          ("float mx_zeltner_sheen_ltc_aInv", ("2.58126", "0.813703", "0.310327", "2.60994")),
                          ("float mx_zeltner_sheen_ltc_bInv", ("0.0000254053", "1.71228", "1.71506", "1.34174"))):
        body = _function(src, name)
        assert all(n in body for n in numbers), name
    assert "0.5 - 2.0 / (3.0 * M_PI)" in _glsl("mx_microfacet_diffuse.glsl")
    assert "2.0 / 3.0 - 28.0 / (15.0 * M_PI)" in _glsl("mx_microfacet_diffuse.glsl")
    doc = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), doc)
    nodedef = doc.getNodeDef("ND_open_pbr_surface_surfaceshader")
    for name, value in kx.OPEN_PBR_DEFAULTS.items():
        theirs = nodedef.getActiveInput(name).getValue()
        theirs = tuple(theirs.asTuple()) if hasattr(theirs, "asTuple") else theirs
        assert theirs == pytest.approx(value), name


@pytest.mark.parametrize("rough", [0.3, 0.7])
@pytest.mark.parametrize("n_v", [0.3, 0.8])
def test_zeltner_sheen_lobe_integrates_to_its_directional_albedo(rough, n_v):
    """The LTC is a normalised clamped cosine: its response integrates to the fitted albedo
    (less what the transformed lobe puts below the horizon)."""
    wl, dw = _hemisphere()
    wv = np.tile([math.sqrt(1 - n_v * n_v), 0.0, n_v], (len(wl), 1))
    response, throughput = kx.zeltner_sheen_reflection(wl, wv, 1.0, (1.0, 1.0, 1.0), rough)
    e_num = float(np.sum(response[:, 0]) * dw)
    e_fit = 1.0 - float(throughput[0, 0])
    assert e_num == pytest.approx(e_fit, rel=0.05)


@pytest.mark.parametrize("rough", [0.0, 0.5, 1.0])
def test_compensated_oren_nayar_multiple_scattering_makes_up_the_single_scattering_loss(rough):
    """For a white base the multiple-scattering lobe integrates to 1 - E(V), E the Fujii
    directional albedo of the single-scattering lobe (so a rough-0 base is exactly Lambert).
    The single-scattering lobe itself is not checked against E: MaterialX clamps LdotV at
    M_FLOAT_EPS, which brightens it at grazing views, and kescl follows MaterialX."""
    wl, dw = _hemisphere(300)
    a = 1.0 / (1.0 + kx.FUJII_CONSTANT_1 * rough)
    for n_v in (0.2, 0.7):
        wv = np.tile([math.sqrt(1 - n_v * n_v), 0.0, n_v], (len(wl), 1))
        s = np.clip(np.sum(wl * wv, axis=1), kx.M_FLOAT_EPS, 1.0) - wl[:, 2] * n_v
        single = a * (1.0 + rough * np.where(s > 0, s / np.maximum(wl[:, 2], n_v), s)) * wl[:, 2] / math.pi
        total = kx.oren_nayar_compensated_reflection(wl, wv, 1.0, (1, 1, 1), rough)[:, 0]
        multiple = float(np.sum(total - single) * dw)
        assert multiple == pytest.approx(1.0 - float(kx._fujii_dir_albedo(np.array([n_v]), rough)[0]), abs=2e-3)
        if rough == 0.0:
            assert float(np.sum(total) * dw) == pytest.approx(1.0, abs=1e-3)


def _pairs(n=500, seed=3):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(2 * n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v[:n], v[n:]


def test_open_pbr_without_coat_or_fuzz_is_standard_surface():
    """Isotropic, no coat, no fuzz, base roughness 0: both networks are a GGX dielectric over
    Lambert with the same alpha = roughness^2, so they must agree."""
    wi, wo = _pairs()
    pbr = {"base_color": (0.6, 0.2, 0.1), "specular_roughness": 0.4, "specular_ior": 1.5,
           "specular_color": (0.9, 1.0, 0.8)}
    std = {"base_color": (0.6, 0.2, 0.1), "specular_roughness": 0.4, "specular_IOR": 1.5,
           "specular_color": (0.9, 1.0, 0.8)}
    np.testing.assert_allclose(kx.open_pbr_surface_brdf(pbr, wi, wo), kx.standard_surface_brdf(std, wi, wo),
                               rtol=1e-6)


def test_open_pbr_coat_takes_the_specular_ior_relative_to_its_own():
    """A full coat of the specular lobe's own IOR leaves that lobe an index ratio of 1: it reflects
    nothing, whatever its weight (open_pbr_surface.mtlx, eta_s); a half coat does not cancel it."""
    wi, wo = _pairs()
    coat = {"base_color": (0.5, 0.5, 0.5), "specular_ior": 1.55, "coat_ior": 1.55, "coat_roughness": 0.3}
    full = {**coat, "coat_weight": 1.0}
    np.testing.assert_allclose(kx.open_pbr_surface_brdf({**full, "specular_weight": 1.0}, wi, wo),
                               kx.open_pbr_surface_brdf({**full, "specular_weight": 0.0}, wi, wo), rtol=1e-12)
    half = {**coat, "coat_weight": 0.5}
    assert not np.allclose(kx.open_pbr_surface_brdf({**half, "specular_weight": 1.0}, wi, wo),
                           kx.open_pbr_surface_brdf({**half, "specular_weight": 0.0}, wi, wo), rtol=1e-3)


def test_open_pbr_layers_conserve_energy_and_follow_their_tangents():
    wl, dw = _hemisphere(200)
    inputs = {"base_color": (1, 1, 1), "specular_roughness": 0.4, "specular_roughness_anisotropy": 0.5,
              "coat_weight": 1.0, "coat_roughness": 0.3, "coat_roughness_anisotropy": 0.5,
              "fuzz_weight": 0.5, "fuzz_roughness": 0.5}
    for n_v in (0.2, 0.6, 0.95):
        wv = np.tile([math.sqrt(1 - n_v * n_v), 0.0, n_v], (len(wl), 1))
        albedo = float(np.sum(kx.open_pbr_surface_response(inputs, wl, wv)[:, 0]) * dw)
        assert 0.8 < albedo < 1.05, (n_v, albedo)
    wi = np.array([[math.sin(0.6), 0.0, math.cos(0.6)]])
    wo_x = np.array([[-math.sin(0.9), 0.0, math.cos(0.9)]])
    lobe = {"base_color": (0, 0, 0), "specular_roughness": 0.5, "specular_roughness_anisotropy": 0.8}
    assert (kx.open_pbr_surface_brdf(lobe, wi, wo_x, tangent="weft")[0, 0]
            > kx.open_pbr_surface_brdf(lobe, wi, wo_x, tangent="warp")[0, 0])
