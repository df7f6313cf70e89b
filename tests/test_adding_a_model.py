"""Adding a model is four files: its module, its kernel, its example and its spec section.

The test writes a small model (a Lambertian term plus an anisotropic Gaussian
in the half vector's slopes) as exactly those four files into a folder on
KESCL_MODEL_PATH, changes nothing else, and sees every part of kescl that
works on models pick it up: `kescl models`, the model-file schema, `kescl info`,
the kernel against its float64 reference, tabulation, a free-mode fit, `eval`,
`render` and USD export. The commands run as real `kescl` processes with the variable set.
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kescl.models import MODEL_PATH_ENV
from models_common import adversarial_pairs, kernel_and_reference, rel_err, table_rel_err
from test_fit_common import FULL_REDUCED_POSES, synthetic_capture
from test_formats_docs import check_model_section

NAME = "slope-gauss"

MODULE = '''
import numpy as np

from kescl.models.base import INV_PI, Model, Param, half_vector


class SlopeGauss(Model):
    name = "slope-gauss"
    kernel_file = "slope_gauss.cl"
    example_file = "slope-gauss.json"
    summary = "Lambertian plus a Gaussian in the half vector's slopes (a test model)"
    schema = (
        Param("alpha_x", 1, 0.05, 1.0, 0.3, "slope width along the weft (x)"),
        Param("alpha_y", 1, 0.05, 1.0, 0.3, "slope width along the warp (y)"),
        Param("diffuse", 3, 0.0, 1.0, [0.1, 0.1, 0.1], "Lambertian albedo, RGB"),
        Param("specular", 3, 0.0, 10.0, [1.0, 1.0, 1.0], "lobe scale, RGB"),
    )

    def pack(self):
        p = self.params
        return np.concatenate([[p["alpha_x"], p["alpha_y"]], p["diffuse"], p["specular"]])

    def reference(self, wi, wo):
        p = self.params
        h = half_vector(wi, wo)
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        hz2 = np.maximum(h[:, 2] ** 2, 1e-300)
        q = ((h[:, 0] / p["alpha_x"]) ** 2 + (h[:, 1] / p["alpha_y"]) ** 2) / hz2
        lobe = np.where(up, INV_PI * np.exp(-q), 0.0)
        diff = np.where(up, INV_PI, 0.0)
        return diff[:, None] * p["diffuse"] + lobe[:, None] * p["specular"]
'''

KERNEL = '''
/* The test model slope-gauss; p = [alpha_x, alpha_y, diffuse r g b, specular r g b]. */
KINLINE rgb_t kescl_brdf(REAL ix, REAL iy, REAL iz, REAL ox, REAL oy, REAL oz,
                         REAL hx, REAL hy, REAL hz, __global const REAL* restrict p)
{
    const REAL up = (iz > R(0.0) && oz > R(0.0)) ? R(1.0) : R(0.0);
    const REAL q = (hx * hx / (p[0] * p[0]) + hy * hy / (p[1] * p[1])) / k_max(hz * hz, K_TINY);
    const REAL s = up * K_INV_PI * k_exp(-q);
    const REAL d = up * K_INV_PI;
    rgb_t f = { d * p[2] + s * p[5], d * p[3] + s * p[6], d * p[4] + s * p[7] };
    return f;
}
'''

EXAMPLE = {"format": "kescl-model", "version": 2, "model": NAME,
           "params": {"alpha_x": 0.2, "alpha_y": 0.45, "diffuse": [0.3, 0.12, 0.08],
                      "specular": [0.8, 0.8, 0.8]}}

SPEC = '''### `slope-gauss`

f = diffuse / pi + specular exp(-(tx^2 / alpha_x^2 + ty^2 / alpha_y^2)) / pi,
with (tx, ty) the slopes h_x / h_z, h_y / h_z of the half vector.

| parameter | meaning |
|---|---|
| `alpha_x` | slope width along the weft |
| `alpha_y` | slope width along the warp |
| `diffuse` | Lambertian albedo, RGB |
| `specular` | lobe scale, RGB |
'''


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """The four files of the new model, and nothing else."""
    root = tmp_path_factory.mktemp("models")
    (root / "slope_gauss.py").write_text(MODULE)
    (root / "slope_gauss.cl").write_text(KERNEL)
    (root / "slope-gauss.json").write_text(json.dumps(EXAMPLE, indent=2))
    (root / "slope-gauss.md").write_text(SPEC)
    return root


@pytest.fixture(scope="module")
def model(folder):
    """The new model's instance, its class loaded from its file (not through the registry)."""
    spec = importlib.util.spec_from_file_location("slope_gauss_direct", folder / "slope_gauss.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.SlopeGauss(EXAMPLE["params"])


def kescl(folder, *args, timeout=600):
    env = {**os.environ, MODEL_PATH_ENV: str(folder)}
    return subprocess.run([sys.executable, "-m", "kescl", *map(str, args)], env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_the_folder_holds_four_files(folder):
    assert sorted(p.name for p in folder.iterdir()) == ["slope-gauss.json", "slope-gauss.md",
                                                       "slope_gauss.cl", "slope_gauss.py"]


def test_models_lists_it_and_its_spec_section_names_every_parameter(folder, model):
    out = kescl(folder, "models")
    assert out.returncode == 0, out.stderr
    line = next(l for l in out.stdout.splitlines() if l.split()[0] == NAME)
    assert type(model).summary in line and " 4 parameters" in line
    check_model_section((folder / "slope-gauss.md").read_text(), type(model))


def test_its_example_passes_the_schema_and_info_describes_it(folder, tmp_path):
    out = kescl(folder, "info", folder / "slope-gauss.json")
    assert out.returncode == 0, out.stderr
    assert NAME in out.stdout and "alpha_y" in out.stdout and "0.45" in out.stdout
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**EXAMPLE, "params": {**EXAMPLE["params"], "alpha_x": [0.2, 0.3]}}))
    out = kescl(folder, "info", bad)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert str(bad) in out.stderr and "alpha_x" in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_without_the_folder_it_is_unknown(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(EXAMPLE))
    out = subprocess.run([sys.executable, "-m", "kescl", "info", str(path)], capture_output=True, text=True,
                         env={k: v for k, v in os.environ.items() if k != MODEL_PATH_ENV}, timeout=120)
    assert out.returncode != 0 and f"unknown model '{NAME}'" in out.stderr


def test_kernel_matches_its_float64_reference(folder, model, monkeypatch):
    monkeypatch.setenv(MODEL_PATH_ENV, str(folder))        # where kescl finds the kernel file
    wi, wo = adversarial_pairs()
    got64, _, ref = kernel_and_reference(model, wi, wo)
    big = ref > 1e-300
    assert big.mean() > 0.3 and np.max(np.abs(got64 - ref)[big] / ref[big]) <= 1e-12
    # float32: the reference sees the kernel's rounded inputs, as in test_models_peers
    wi, wo = (w.astype(np.float32).astype(np.float64) for w in (wi, wo))
    _, got32, ref = kernel_and_reference(model, wi, wo)
    assert rel_err(got32, ref) <= 1e-5
    assert table_rel_err(model, np.random.default_rng(0), shape=(8, 8, 16), n_azimuth=4) <= 1e-5


def test_tabulate_writes_the_model_at_the_cell_samples(folder, model, tmp_path):
    from kescl.io.aniso import read_aniso
    from kescl.tabulate_aniso import tabulate_aniso_reference

    shape = (6, 12, 6, 12)
    out = kescl(folder, "tabulate", folder / "slope-gauss.json", "-o", tmp_path / "t.bsdf",
                "--shape", ",".join(map(str, shape)))
    assert out.returncode == 0, out.stderr
    table = read_aniso(tmp_path / "t.bsdf")
    i, k, j, m = (a.ravel() for a in np.indices(shape))
    ref = tabulate_aniso_reference(model, i, k, j, m, shape, sampling=table.sampling)
    assert rel_err(np.asarray(table.rgb).reshape(-1, 3), ref) <= 1e-5


def test_fit_recovers_it(folder, model, tmp_path):
    from kescl.capture.file import write_capture

    write_capture(tmp_path / "m.capture", synthetic_capture(model.reference, FULL_REDUCED_POSES))
    out = kescl(folder, "fit", tmp_path / "m.capture", "--model", NAME, "-o", tmp_path / "fit.json",
                "--optimizer", "LN_BOBYQA", "--starts", "1")
    assert out.returncode == 0, out.stderr
    fitted = json.loads((tmp_path / "fit.json").read_text())
    assert fitted["model"] == NAME
    for name in ("alpha_x", "alpha_y"):
        assert fitted["params"][name] == pytest.approx(model.params[name], rel=1e-3)
    np.testing.assert_allclose(fitted["params"]["diffuse"], model.params["diffuse"], rtol=1e-3)


def test_export_usd_carries_it(folder, model, tmp_path):
    from pxr import Usd, UsdShade

    out = kescl(folder, "export-usd", folder / "slope-gauss.json", "-o", tmp_path / "m.usda", "--tables", "none")
    assert out.returncode == 0, out.stderr
    stage = Usd.Stage.Open(str(tmp_path / "m.usda"))
    shaders = [UsdShade.Shader(p) for p in stage.Traverse() if p.IsA(UsdShade.Shader)]
    kes = [s for s in shaders if s.GetInput("model") and s.GetInput("model").Get() == NAME]
    assert len(kes) == 1
    assert kes[0].GetInput("param:alpha_y").Get() == pytest.approx(model.params["alpha_y"])


def test_a_model_module_that_does_not_load_is_one_sentence(tmp_path):
    (tmp_path / "broken.py").write_text("import numpy as np\nthis is not python\n")
    out = kescl(tmp_path, "models")
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert str(tmp_path / "broken.py") in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_eval_and_render_draw_it(folder, model, tmp_path):
    from PIL import Image

    from kescl.geometry import angles_to_dirs

    angles = np.array([[10.0, 0.0, 30.0, 180.0], [45.0, 30.0, 45.0, 210.0], [70.0, 100.0, 20.0, 300.0]])
    csv = tmp_path / "dirs.csv"
    csv.write_text("theta_i,phi_i,theta_o,phi_o\n" + "".join(",".join(map(str, a)) + "\n" for a in angles))
    out = kescl(folder, "eval", folder / "slope-gauss.json", "--csv", csv)
    assert out.returncode == 0, out.stderr
    got = np.array([[float(v) for v in line.split(",")[4:]] for line in out.stdout.splitlines()[1:]])
    want = model.reference(*angles_to_dirs(*np.radians(angles).T))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    out = kescl(folder, "render", folder / "slope-gauss.json", "-o", tmp_path / "m.png", "--width", "32",
                "--shape", "sphere")
    assert out.returncode == 0, out.stderr
    pixels = np.asarray(Image.open(tmp_path / "m.png"))
    assert pixels.shape[:2] == (32, 32) and pixels[..., :3].std() > 10      # a lit sphere, not a blank
