"""The RGL tensor format (formats/rgl.md): bytes against the spec, the warp, the reader's
refusals, and the real renderer: Mitsuba 3's `measured` plugin loads kescl's files, its eval
agrees with the model, its sampling passes a chi-square test, and a render of a sphere matches
kescl's own; an RGL file read into a capture and fitted gives the model back."""

import importlib.util
import math
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.cli import main
from kescl.errors import KesclError
from kescl.io import registry
from kescl.io.rgl import Warp2D, read_rgl
from kescl.io.tensor_file import read_tensor_file, write_tensor_file
from kescl.models import load_model
from kescl.presets import example_model

ROOT = Path(__file__).parent.parent
SATIN = ROOT / "examples" / "kes-satin.json"
GGX = ROOT / "examples" / "ggx-aniso.json"
# The tabulation error of kescl's RGL files at the default resolution (KES satin, random
# pairs within 80 degrees, luminance above 1% of the peak): measured 0.54% median and 2.7%
# at the 90th percentile in Mitsuba, 0.42% / 2.3% through kescl's reader.
EVAL_MEDIAN, EVAL_P90 = 0.01, 0.04
RENDER_MEAN = 0.03  # measured 1.99% (BENCHMARKS.md)


def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.output


def example(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def satin_rgl(tmp_path_factory):
    path = tmp_path_factory.mktemp("rgl") / "satin.rgl.bsdf"
    code, out = run("tabulate", SATIN, "-o", path)
    assert code == 0 and "(rgl, anisotropic" in out, out
    return path


def mitsuba_or_skip():
    """The optional extra: CI installs it and sets KESCL_REQUIRE_MITSUBA, so there a missing
    Mitsuba fails instead of skipping."""
    if os.environ.get("KESCL_REQUIRE_MITSUBA"):
        import mitsuba  # noqa: F401
    else:
        pytest.importorskip("mitsuba", reason="Mitsuba 3 is the optional extra: pip install '.[mitsuba]'")
    return example("rgl_vs_mitsuba")


# --- the file ------------------------------------------------------------------------------

def test_tensor_file_bytes_follow_the_spec(tmp_path):
    path = tmp_path / "t.bsdf"
    write_tensor_file(path, {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "name": "hi"})
    raw = path.read_bytes()
    assert raw[:12] == b"tensor_file\0" and raw[12:14] == bytes([1, 0])
    assert struct.unpack("<I", raw[14:18]) == (2,)
    # field "a": name length, name, ndim, dtype (10 = float32), offset, shape
    assert struct.unpack("<H", raw[18:20]) == (1,) and raw[20:21] == b"a"
    ndim, dtype, offset = struct.unpack("<HBQ", raw[21:32])
    assert (ndim, dtype) == (2, 10) and offset % 8 == 0
    assert struct.unpack("<2Q", raw[32:48]) == (2, 3)
    assert np.array_equal(np.frombuffer(raw[offset:offset + 24], "<f4"), np.arange(6))
    back = read_tensor_file(path)
    assert back["a"].shape == (2, 3) and bytes(back["name"]) == b"hi"


def test_satin_file_has_the_fields_mitsuba_checks(satin_rgl):
    f = read_tensor_file(satin_rgl)
    n_phi, n_theta = len(f["phi_i"]), len(f["theta_i"])
    assert f["vndf"].shape[:2] == (n_phi, n_theta) and f["rgb"].shape[:3] == (n_phi, n_theta, 3)
    assert f["luminance"].shape == f["rgb"].shape[:2] + f["rgb"].shape[3:]
    assert f["jacobian"].tolist() == [1] and "wavelengths" not in f
    assert np.isclose(f["phi_i"][-1] - f["phi_i"][0], 2 * np.pi)  # no phi_i reduction
    assert all(f[k].dtype == np.float32 for k in ("theta_i", "phi_i", "ndf", "sigma", "vndf", "rgb"))


def test_warp_sample_and_invert_are_inverses():
    rng = np.random.default_rng(4)
    density = rng.random((9, 13)) ** 3
    density[:, 0] = 0.0  # a zero column, like the vndf's u_theta = 0
    warp = Warp2D(density)
    s = rng.random((2000, 2))
    np.testing.assert_allclose(warp.invert(warp.sample(s)), s, atol=1e-9)
    # the sampled points follow the density: the mean of x against a quadrature of pdf * x
    pts = warp.sample(rng.random((200_000, 2)))
    g = np.linspace(0, 1, 401)
    gx, gy = np.meshgrid(g, g)
    p = warp.pdf(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gx.shape)
    want = np.trapezoid(np.trapezoid(p * gx, g, axis=1), g)
    assert abs(pts[:, 0].mean() - want) < 3e-3


def test_reader_agrees_with_the_model(satin_rgl):
    model = example_model("kes")
    wi, wo = example("rgl_vs_mitsuba").random_pairs(3000, seed=2)
    ref = model.reference(wi, wo) @ [0.2126, 0.7152, 0.0722]
    got = read_rgl(satin_rgl).reference(wi, wo) @ [0.2126, 0.7152, 0.0722]
    keep = ref > 0.01 * ref.max()
    rel = np.abs(got - ref)[keep] / ref[keep]
    assert np.median(rel) < EVAL_MEDIAN and np.percentile(rel, 90) < EVAL_P90, \
        (np.median(rel), np.percentile(rel, 90))


def test_registry_tells_rgl_from_moonray_by_content(satin_rgl, tmp_path):
    assert registry.detect(satin_rgl).name == "rgl"
    plain = tmp_path / "plain.bsdf"          # RGL content under MoonRay's extension: by content
    plain.write_bytes(satin_rgl.read_bytes())
    assert registry.detect(plain).name == "rgl"
    assert registry.for_output(tmp_path / "x.rgl.bsdf").name == "rgl"
    assert registry.for_output(tmp_path / "x.bsdf").name == "aniso"
    code, out = run("info", satin_rgl)
    assert code == 0 and "tensor file" in out and "anisotropic" in out
    for cmd in (["convert", satin_rgl, tmp_path / "o.exr"], ["render", satin_rgl, "-o", tmp_path / "o.png"]):
        code, out = run(*cmd)
        assert code == 1 and "Traceback" not in out and out.count("\n") == 1, out


def test_convert_writes_rgl_from_a_table(tmp_path):
    code, out = run("tabulate", SATIN, "-o", tmp_path / "t.bsdf", "--shape", "32,64,32,32")
    assert code == 0
    code, out = run("convert", tmp_path / "t.bsdf", tmp_path / "t.rgl.bsdf")
    assert code == 0 and "quadrilinear" in out, out
    assert read_rgl(tmp_path / "t.rgl.bsdf").isotropic is False


@pytest.mark.parametrize("edit, words", [
    (lambda b: b"tensor_filX" + b[11:], "magic"),
    (lambda b: b[:-100], "does not fit in the file"),
    (lambda b: b[:14] + struct.pack("<I", 9999) + b[18:], "declares 9999 fields"),
])
def test_malformed_rgl_files_are_one_sentence(satin_rgl, tmp_path, edit, words):
    bad = tmp_path / "bad.rgl.bsdf"  # the name says RGL: its reader explains what is wrong
    bad.write_bytes(edit(satin_rgl.read_bytes()))
    code, out = run("info", bad)
    assert code == 1 and words in out and str(bad) in out and out.count("\n") == 1, out


def test_missing_fields_and_nan_are_refused(tmp_path, satin_rgl):
    fields = read_tensor_file(satin_rgl)
    partial = {k: v for k, v in fields.items() if k != "sigma"}
    write_tensor_file(tmp_path / "a.bsdf", partial)
    with pytest.raises(KesclError, match="without the RGL field.*sigma"):
        read_rgl(tmp_path / "a.bsdf")
    fields["rgb"] = fields["rgb"].copy()
    fields["rgb"][0, 0, 0, 3, 3] = np.nan
    write_tensor_file(tmp_path / "b.bsdf", fields)
    with pytest.raises(KesclError, match="'rgb' holds NaN"):
        read_rgl(tmp_path / "b.bsdf")


def test_rgl_read_into_a_capture_fits_back_the_model(tmp_path):
    """A GGX fabric to RGL, back into a capture at the file's incidence nodes, fitted: every
    parameter within 2% of the model's (measured: 0.6% at most)."""
    rgl = tmp_path / "g.rgl.bsdf"
    assert run("tabulate", GGX, "-o", rgl)[0] == 0
    code, out = run("import-brdf", rgl, "-o", tmp_path / "g.capture")
    assert code == 0, out
    code, out = run("fit", tmp_path / "g.capture", "--model", "ggx-aniso", "-o", tmp_path / "fit.json")
    assert code == 0, out
    want, got = load_model(GGX).params, load_model(tmp_path / "fit.json").params
    for name in ("alpha_x", "alpha_y", "eta", "diffuse", "specular"):
        np.testing.assert_allclose(got[name], want[name], rtol=0.02, err_msg=name)


# --- Mitsuba 3 ------------------------------------------------------------------------------

def test_mitsuba_eval_agrees_with_the_model(satin_rgl):
    check = mitsuba_or_skip()
    e = check.eval_error(satin_rgl, example_model("kes"))
    assert e["median"] < EVAL_MEDIAN and e["p90"] < EVAL_P90, e


@pytest.mark.parametrize("theta_phi", [(30.0, 20.0), (65.0, 200.0)])
def test_mitsuba_sampling_passes_chi_square(satin_rgl, theta_phi):
    check = mitsuba_or_skip()
    t, p = np.radians(theta_phi)
    c = check.chi2_test(satin_rgl, [math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)],
                        tests=2)
    assert c["passed"], c


def test_mitsuba_render_of_a_sphere_matches_kescls(satin_rgl):
    check = mitsuba_or_skip()
    r = check.render_error(satin_rgl, example_model("kes"))
    assert r["mean"] < RENDER_MEAN and r["pixels"] > 500, r
