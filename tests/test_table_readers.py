"""Table readers validate before they allocate: header fields by type, range and overflow
(in Python integers), a stated maximum table size, then the content; each refusal is one
sentence naming the file and the field, through the `kescl info` and `convert` commands."""

import struct
import tracemalloc

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.cli import main
from kescl.io import aniso as aniso_io
from kescl.io import merl as merl_io
from kescl.io.exr import write_exr_table
from kescl.presets import example_model
from kescl.tabulate import tabulate_iso


def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.output


def refused(path, *words):
    """`kescl info` and `kescl convert` both stop with one sentence naming the file."""
    for cmd in (["info", path], ["convert", path, path.with_name("out.exr")]):
        code, out = run(*cmd)
        assert code == 1 and "Traceback" not in out and out.count("\n") == 1, out
        assert str(path) in out and out.rstrip().endswith("."), out
        for w in words:
            assert w in out, out
    assert not path.with_name("out.exr").exists()


def sparse(path, header: bytes, size: int):
    """A file of ``size`` bytes that holds only ``header``: no disk is spent on the rest."""
    with open(path, "wb") as fh:
        fh.write(header)
        fh.truncate(size)
    return path


def test_merl_header_whose_cell_count_wraps_in_int64(tmp_path):
    # 2^21 * 2^21 * 2^22 = 2^64 cells: 0 in int64 arithmetic, so a size check would pass.
    path = tmp_path / "x.binary"
    path.write_bytes(struct.pack("<3i", 2097152, 2097152, 4194304))
    refused(path, "18,446,744,073,709,551,616 cells", "8,388,608")


def test_sparse_merl_with_a_valid_header_is_refused_without_allocating(tmp_path):
    shape = (1024, 1024, 512)  # a 12 GiB table whose file size matches its header
    path = sparse(tmp_path / "big.binary", struct.pack("<3i", *shape), merl_io.merl_size(shape))
    tracemalloc.start()
    refused(path, "536,870,912 cells")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 50e6, f"peak {peak / 1e6:.0f} MB"


def test_sparse_aniso_over_moonrays_limit_is_refused(tmp_path):
    shape = (90, 360, 90, 360)
    path = sparse(tmp_path / "big.bsdf", struct.pack("<5i", *shape, 0), aniso_io.aniso_size(shape))
    refused(path, "1,049,760,000 cells", "715,827,882")


def test_merl_whose_every_cell_is_below_the_horizon(tmp_path):
    path = tmp_path / "dark.binary"
    path.write_bytes(struct.pack("<3i", 2, 2, 4) + np.full(3 * 16, -1.0, "<f8").tobytes())
    refused(path, "below-horizon marker", "no BRDF value")


def test_merl_with_nan(tmp_path):
    values = np.ones(3 * 16)
    values[5] = np.nan
    path = tmp_path / "nan.binary"
    path.write_bytes(struct.pack("<3i", 2, 2, 4) + values.astype("<f8").tobytes())
    refused(path, "NaN")


@pytest.fixture
def good_exr(tmp_path):
    path = tmp_path / "good.exr"
    write_exr_table(path, tabulate_iso(example_model("kes"), 2, shape=(8, 8, 16), show_progress=False))
    return path


def rewritten(good, out, edit_header=None, channels_edit=None):
    import OpenEXR

    f = OpenEXR.File(str(good), separate_channels=True)
    header = {k: v for k, v in f.header().items() if k.startswith("kescl:") or k == "compression"}
    if edit_header:
        edit_header(header)
    channels = {c: ch.pixels.copy() for c, ch in f.channels().items()}
    if channels_edit:
        channels_edit(channels)
    OpenEXR.File(header, channels).write(str(out))
    return out


def test_exr_without_kescl_axes(good_exr, tmp_path):
    path = rewritten(good_exr, tmp_path / "noaxes.exr", lambda h: h.pop("kescl:axes"))
    refused(path, "kescl:axes is missing")


def test_exr_with_missing_scanlines(good_exr, tmp_path):
    raw = good_exr.read_bytes()
    path = tmp_path / "cut.exr"
    path.write_bytes(raw[: len(raw) - len(raw) // 3])  # header intact, the last blocks gone
    refused(path, "scanlines cannot be decoded")


def test_exr_with_a_wrong_channel_set(good_exr, tmp_path):
    path = rewritten(good_exr, tmp_path / "alpha.exr",
                     channels_edit=lambda c: c.update({"A": np.ones_like(c["R"])}))
    refused(path, "the channels are A, B, G, R", "exactly R, G and B")


def test_exr_with_sizes_as_strings(good_exr, tmp_path):
    path = rewritten(good_exr, tmp_path / "str.exr", lambda h: h.update({"kescl:nThetaH": "8"}))
    refused(path, "kescl:nThetaH", "not integers")


def test_sparse_aniso_with_a_valid_header_is_scanned_in_bounded_memory(tmp_path):
    """A 1.9 GB sparse table under MoonRay's limit: read slab by slab (no mapping left
    resident), refused because it holds no value at all."""
    import subprocess
    import sys

    shape = (90, 360, 45, 90)
    path = sparse(tmp_path / "zeros.bsdf", struct.pack("<5i", *shape, 1), aniso_io.aniso_size(shape))
    code = ("import resource, sys\n"
            "from kescl.errors import KesclError\n"
            "from kescl.io.aniso import read_aniso\n"
            "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "try:\n    read_aniso(sys.argv[1])\nexcept KesclError as e:\n    print(e)\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)\n")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                         timeout=300).stdout.splitlines()
    assert "every cell holds 0" in out[0] and str(path) in out[0]
    # the growth of the peak while reading (ru_maxrss is in KiB): one slab, not the file
    assert int(out[1]) < 300_000, f"peak RSS grew by {int(out[1]) / 1024:.0f} MB"
