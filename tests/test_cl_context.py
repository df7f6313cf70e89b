"""Finding the OpenCL device, the clear message when there is none, the kernel cache."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).parent.parent / "examples" / "ggx-aniso.json"


def kescl(args, env_extra, tmp_path):
    env = {**os.environ, **env_extra}
    return subprocess.run([sys.executable, "-m", "kescl", *args], capture_output=True, text=True,
                          env=env, cwd=tmp_path)


def test_no_device_says_what_to_install(tmp_path):
    p = kescl(["tabulate", str(EXAMPLE), "-o", "t.binary"], {"POCL_DEVICES": "nonexistent"}, tmp_path)
    assert p.returncode == 1
    assert "no OpenCL CPU device was found" in p.stderr and "pocl-binary-distribution" in p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "t.binary").exists()


def test_bad_pyopencl_ctx_is_named(tmp_path):
    p = kescl(["tabulate", str(EXAMPLE), "-o", "t.binary"], {"PYOPENCL_CTX": "9"}, tmp_path)
    assert p.returncode == 1 and "PYOPENCL_CTX='9'" in p.stderr


def test_kernel_cache_lives_in_the_user_cache_and_is_reused(tmp_path):
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k != "POCL_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(cache)
    run = lambda: subprocess.run([sys.executable, "-m", "kescl", "tabulate", str(EXAMPLE), "-o",
                                  "t.binary", "--azimuths", "8", "--force"], capture_output=True, text=True,
                                 cwd=tmp_path, env=env)
    pocl = cache / "kescl" / "pocl"
    # compiled kernels, not the scratch files PoCL leaves at the top level
    kernels = lambda: sorted(p for p in pocl.rglob("*") if p.is_file() and p.parent != pocl)
    assert run().returncode == 0
    built = kernels()
    assert built, "PoCL wrote no compiled kernel to the per-user cache"
    assert run().returncode == 0
    assert kernels() == built  # the second run compiled nothing new


def test_program_for_builds_the_variant_the_caller_asks_for():
    """specialise=True leaves out what the instance's parameters switch off (kes with a = 0: no
    four-leaf term); specialise=False is the general program, the same for every parameter value."""
    import pyopencl as cl

    from kescl.cl.context import program_for
    from kescl.models import MODELS
    from kescl.presets import example_model

    flat = example_model("kes")
    flat = type(flat)({**flat.params, "correction_a": 0.0})
    assert flat.kernel_defines == ("KES_NO_CORRECTION",)
    source = lambda prog: prog.get_info(cl.program_info.SOURCE)
    assert "#define KES_NO_CORRECTION 1" in source(program_for(flat, False, specialise=True))
    general = program_for(flat, False, specialise=False)
    assert "KES_NO_CORRECTION 1" not in source(general)
    assert program_for(MODELS["kes"], False, specialise=False) is general
    with pytest.raises(TypeError, match="instance"):
        program_for(MODELS["kes"], False, specialise=True)
