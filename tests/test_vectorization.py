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
from pathlib import Path

import pytest

from models_common import GRID_VARIANTS, KES_GRID_VARIANTS

TESTS = str(Path(__file__).parent)
# The models below run their tables on the scalar kescl_brdf kernels (the fallback of a
# model without the grid interface, and the function every fit evaluates).
SCALAR = ("import sys\n"
          f"sys.path.insert(0, {TESTS!r})\n"
          "from models_common import scalar_tables, variant_model\n")


def assert_vectorises(script, tmp_path, warm=None):
    """``warm``: a script run first, without remarks, into the same PoCL cache, so the kernels it
    builds are read from the cache (and remark nothing) when ``script`` runs."""
    env = {**os.environ, "POCL_VECTORIZER_REMARKS": "1", "POCL_CACHE_DIR": str(tmp_path)}
    if warm is not None:
        quiet = {k: v for k, v in env.items() if k != "POCL_VECTORIZER_REMARKS"}
        pre = subprocess.run([sys.executable, "-c", warm], env=quiet, capture_output=True, text=True,
                             timeout=300)
        assert pre.returncode == 0, pre.stderr[-2000:]
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    remarks = out.stdout + out.stderr
    assert "vectorized loop" in remarks
    # a plain flag: pytest's rewritten `not in` diffs the whole compiler log, for minutes
    scalar = [r for r in remarks.splitlines() if "loop not vectorized" in r]
    assert not scalar, scalar[:5]
    return remarks


def assert_call_free(script, tmp_path, kernel):
    env = {**os.environ, "POCL_VECTORIZER_REMARKS": "1", "POCL_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    remarks = (out.stdout + out.stderr).replace("<unknown>:0:0: ", "\n").splitlines()
    assert any(f"'_pocl_kernel_{kernel}' inlined" in r for r in remarks)  # the remarks are there
    calls = [r for r in remarks if "not inlined into" in r or "contains a call" in r]
    assert not calls, calls[:5]


@pytest.mark.parametrize("name, params", GRID_VARIANTS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_grid_table_kernels_are_call_free(name, params, precision, tmp_path):
    model = ("import sys\n"
             f"sys.path.insert(0, {TESTS!r})\n"
             "from models_common import variant_model\n"
             f"model = variant_model('{name}', {params!r})\n")
    assert_call_free(model + "from kescl.tabulate import tabulate_iso\n"
                     f"tabulate_iso(model, 3, '{precision}', shape=(8, 8, 16), show_progress=False)\n",
                     tmp_path, "tabulate_iso_grid")
    assert_call_free(model + "from kescl.tabulate_aniso import tabulate_aniso\n"
                     f"tabulate_aniso(model, (2, 4, 2, 4), precision='{precision}')\n",
                     tmp_path / "aniso", "tabulate_aniso_grid")


@pytest.mark.parametrize("name, params", KES_GRID_VARIANTS)
def test_scalar_table_kernel_vectorises(name, params, tmp_path):
    """kescl_brdf of every KES program (what fits evaluate, and the tables' fallback). A Smith
    model's table B is made first, without remarks (``warm``): its kernels
    (kernels/kes_backfacing.cl, float64 prefix sums, a loop-carried dependence the vectoriser
    may not reorder) are not table kernels and run once per distribution."""
    model = SCALAR + f"model = scalar_tables(variant_model('{name}', {params!r}))\n"
    assert_vectorises(model + "from kescl.tabulate import tabulate_iso\n"
                      "tabulate_iso(model, 1, shape=(8, 8, 16), show_progress=False)\n", tmp_path,
                      warm=model + "model.pack()\n")


def test_anisotropic_table_kernel_vectorises(tmp_path):
    remarks = assert_vectorises(SCALAR + "from kescl.tabulate_aniso import tabulate_aniso\n"
                                "tabulate_aniso(scalar_tables(variant_model('kes', {})), (2, 4, 2, 4))\n",
                                tmp_path)
    assert "'_pocl_kernel_tabulate_aniso' inlined" in remarks
