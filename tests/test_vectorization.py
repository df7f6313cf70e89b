"""Every model's table kernel must vectorise on PoCL: one stray construct (a call,
an int-valued select, an SLP-packed pair) keeps the work-item loop scalar and
costs 3-5x. PoCL prints its loop-vectorizer remarks when a kernel is compiled.

Models with the per-cell grid interface (kernels/grid.h) are vectors by
construction (float16 per work-item); for them the check is that the kernel,
its rotation loop included, is call-free: every helper inlined, no builtin
left as a call (PoCL 3.0 does not inline its math builtins)."""

import os
import subprocess
import sys

import pytest

from kescl.presets import EXAMPLE_FILES

VARIANTS = [(name, 0.0) for name in sorted(EXAMPLE_FILES)] + [("kes", 4.0), ("kes-microfacet", 4.0)]


def assert_vectorises(script, tmp_path):
    env = {**os.environ, "POCL_VECTORIZER_REMARKS": "1", "POCL_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    remarks = out.stdout + out.stderr
    assert "vectorized loop" in remarks
    assert "loop not vectorized" not in remarks, remarks[-3000:]
    return remarks


GRID_MODELS = ("ggx-aniso", "ward-aniso", "ashikhmin-shirley")


def assert_call_free(script, tmp_path, kernel):
    env = {**os.environ, "POCL_VECTORIZER_REMARKS": "1", "POCL_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    remarks = (out.stdout + out.stderr).replace("<unknown>:0:0: ", "\n").splitlines()
    assert any(f"'_pocl_kernel_{kernel}' inlined" in r for r in remarks)  # the remarks are there
    calls = [r for r in remarks if "not inlined into" in r or "contains a call" in r]
    assert not calls, calls[:5]


@pytest.mark.parametrize("name", GRID_MODELS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_grid_table_kernels_are_call_free(name, precision, tmp_path):
    assert_call_free("from kescl.presets import example_model\n"
                     "from kescl.tabulate import tabulate_iso\n"
                     f"tabulate_iso(example_model('{name}'), 3, '{precision}', shape=(8, 8, 16), "
                     "show_progress=False)\n", tmp_path, "tabulate_iso_grid")
    assert_call_free("from kescl.presets import example_model\n"
                     "from kescl.tabulate_aniso import tabulate_aniso\n"
                     f"tabulate_aniso(example_model('{name}'), (2, 4, 2, 4), precision='{precision}')\n",
                     tmp_path / "aniso", "tabulate_aniso_grid")


@pytest.mark.parametrize("name, correction_a", [v for v in VARIANTS if v[0] not in GRID_MODELS])
def test_tabulate_kernel_vectorises(name, correction_a, tmp_path):
    tweak = f".with_params(correction_a={correction_a})" if name.startswith("kes") else ""
    assert_vectorises("from kescl.presets import example_model\n"
                      "from kescl.tabulate import tabulate_iso\n"
                      f"tabulate_iso(example_model('{name}'){tweak}, 1, shape=(8, 8, 16), "
                      "show_progress=False)\n", tmp_path)


def test_smith_table_kernel_vectorises(tmp_path):
    """The presets' kes-microfacet uses V-cavity masking; the Smith program must vectorise too."""
    assert_vectorises("from kescl.presets import example_model\n"
                      "from kescl.tabulate import tabulate_iso\n"
                      "tabulate_iso(example_model('kes-microfacet').with_params(masking='smith'), 1, "
                      "shape=(8, 8, 16), show_progress=False)\n", tmp_path)


def test_anisotropic_table_kernel_vectorises(tmp_path):
    remarks = assert_vectorises("from kescl.presets import example_model\n"
                                "from kescl.tabulate_aniso import tabulate_aniso\n"
                                "tabulate_aniso(example_model('kes'), (2, 4, 2, 4))\n", tmp_path)
    assert "'_pocl_kernel_tabulate_aniso' inlined" in remarks
