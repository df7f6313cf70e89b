"""Finding an OpenCL device and building (cached) programs.

kescl runs on any OpenCL CPU device; PoCL from PyPI (pocl-binary-distribution)
is the one it installs. PYOPENCL_CTX overrides the choice as in pyopencl.
PoCL's kernel cache goes to a per-user cache directory so that a second run
does not recompile.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

from kescl.errors import KesclError


def _user_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "kescl"


# Must be set before PoCL initialises, i.e. before the first pyopencl platform query.
os.environ.setdefault("POCL_CACHE_DIR", str(_user_cache_dir() / "pocl"))

_INSTALL_HINT = ("install PoCL with `pip install pocl-binary-distribution` (kescl's own "
                 "dependency), or point PYOPENCL_CTX at another OpenCL device")


@functools.lru_cache(maxsize=None)
def get_context():
    """The OpenCL context kescl uses: PYOPENCL_CTX if set, else the first CPU device found."""
    try:
        import pyopencl as cl
    except ImportError as exc:  # pragma: no cover - a broken install
        raise KesclError(f"pyopencl cannot be imported ({exc}); reinstall kescl with pip.") from exc
    Path(os.environ["POCL_CACHE_DIR"]).mkdir(parents=True, exist_ok=True)
    if os.environ.get("PYOPENCL_CTX"):
        try:
            return cl.create_some_context(interactive=False)
        except Exception as exc:
            raise KesclError(f"PYOPENCL_CTX={os.environ['PYOPENCL_CTX']!r} selects no usable "
                             f"OpenCL device ({exc}); unset it or pick another.") from exc
    try:
        platforms = cl.get_platforms()
    except Exception:  # pyopencl raises LogicError when no ICD is installed
        platforms = []
    devices = [d for p in platforms for d in p.get_devices()
               if d.type & cl.device_type.CPU]
    if not devices:
        raise KesclError(f"no OpenCL CPU device was found; {_INSTALL_HINT}.")
    return cl.Context([devices[0]])


@functools.lru_cache(maxsize=None)
def get_queue():
    import pyopencl as cl
    return cl.CommandQueue(get_context())


def device_supports_double() -> bool:
    dev = get_context().devices[0]
    return bool(dev.double_fp_config)


def kernel_source(name: str) -> str:
    """Text of a file in kernels/ (shipped in the wheel as the kescl.kernels package), or
    beside a model kept on KESCL_MODEL_PATH."""
    from kescl.models import model_resource

    return model_resource("kescl.kernels", "kernels", name).read_text()


def program_for(model, double: bool, *, specialise: bool, extra: tuple[str, ...] = (),
                choices: dict | None = None):
    """The compiled program of a model or a table: its headers, kernel file, drivers.cl, then ``extra``.

    The caller chooses. specialise=True: a program for this one parameter set,
    whose ``kernel_defines`` switch off the terms those parameters leave at zero
    (kes without the four-leaf term when a = 0): a table, a render. False: the
    general program that serves every parameter value, for a fit, whose
    parameters change between calls (a class may be given then); ``choices`` (a fit's
    parameters, whose choices it never changes) then leave out what those choices do not use.
    """
    if specialise and isinstance(model, type):
        raise TypeError("a specialised program is built for a model instance, not a class")
    if specialise:
        defines = tuple(getattr(model, "kernel_defines", ()))
    else:
        defines = tuple(model.choice_defines(choices)) if choices is not None else ()
    return build_program((*model.kernel_headers, model.kernel_file, "drivers.cl", *extra), double, defines)


def program_source(files: tuple[str, ...], double: bool, defines: tuple[str, ...] = ()) -> str:
    """The text a program compiles: the precision and term switches, common.h, grid.h, then ``files`` (kernels/).

    grid.h (the optional per-cell table interface) comes with every program, so
    a model file adopts it by defining KESCL_GRID and its three functions alone.

    Sources are concatenated on the host (no #include) so PoCL's cache key is
    the full text. Model parameters are kernel arguments, never defines, so one
    program serves every fit iteration; ``defines`` only switch whole terms off.
    """
    parts = ["#define KESCL_DOUBLE 1\n" if double else "", *(f"#define {d} 1\n" for d in defines),
             kernel_source("common.h"), kernel_source("grid.h"), *map(kernel_source, files)]
    return "\n".join(parts)


@functools.lru_cache(maxsize=None)
def build_program(files: tuple[str, ...], double: bool, defines: tuple[str, ...] = ()):
    """Build (once per process; PoCL caches across runs) :func:`program_source` of these files."""
    import pyopencl as cl

    if double and not device_supports_double():
        raise KesclError("the OpenCL device has no float64 support, which fitting needs; "
                         f"{_INSTALL_HINT}.")
    try:
        return cl.Program(get_context(), program_source(files, double, defines)).build(
            options=["-cl-std=CL1.2"])
    except cl.RuntimeError as exc:  # a kernel bug, not a user error: keep the log
        raise RuntimeError(f"OpenCL build of {', '.join(files)} failed:\n{exc}") from exc
