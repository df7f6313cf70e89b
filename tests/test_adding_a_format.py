"""Adding a table format is one module, one spec page and one registry entry.

The test writes a small format (an isotropic table as text) as a module and
its spec page into a folder, adds its one `Format` entry to
`kescl.io.registry.FORMATS` before the command line loads (as an entry in the
tuple would be), changes nothing else, and sees `tabulate`, `convert` and
`info` write, read, detect and describe it, in real `kescl` processes.
"""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from kescl.io.exr import read_exr_table
from kescl.presets import example_text

MODULE = '''
"""A text table (spec: text-table.md): a magic line, the shape, one line of r g b per cell."""

from pathlib import Path

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import atomic_write
from kescl.io.header import starts_with
from kescl.tables import IsoTable

MAGIC = b"kescl-text-table 1\\n"
MAX_CELLS = 1 << 20


def sniff(path: Path) -> bool:
    return starts_with(path, MAGIC)


def read(path: Path) -> IsoTable:
    if not sniff(path):
        raise KesclError(f"{path}: not a text table (the magic line is missing).")
    if Path(path).stat().st_size > 100 * MAX_CELLS:
        raise KesclError(f"{path}: larger than a text table of {MAX_CELLS} cells can be.")
    lines = Path(path).read_bytes().split(b"\\n")
    try:
        shape = tuple(int(w) for w in lines[1].split())
    except ValueError:
        raise KesclError(f"{path}: line 2 is not three integers (the shape).") from None
    if len(shape) != 3 or min(shape) < 1 or np.prod(shape, dtype=object) > MAX_CELLS:
        raise KesclError(f"{path}: line 2 gives the shape {shape}; a text table has three sizes "
                         f"of at least 1 and at most {MAX_CELLS} cells.")
    cells = [l for l in lines[2:] if l]
    if len(cells) != np.prod(shape):
        raise KesclError(f"{path}: {len(cells)} cell lines for the shape {shape}; the file is truncated.")
    below = np.array([c == b"-" for c in cells])
    rgb = np.array([[0.0, 0.0, 0.0] if c == b"-" else [float(v) for v in c.split()] for c in cells])
    return IsoTable(rgb=rgb.reshape(shape + (3,)), valid=~below.reshape(shape), meta={"format": "text"})


def write(path, table: IsoTable) -> None:
    rgb = np.asarray(table.rgb, dtype=np.float64).reshape(-1, 3)
    valid = np.asarray(table.valid).reshape(-1)
    with atomic_write(path, "wb") as fh:
        fh.write(MAGIC + " ".join(map(str, table.shape)).encode() + b"\\n")
        fh.write("".join(f"{r!r} {g!r} {b!r}\\n" if ok else "-\\n"
                         for (r, g, b), ok in zip(rgb.tolist(), valid)).encode())


def describe(path: Path) -> str:
    t = read(path)
    return f"{path}: text table, dimensions (theta_h, theta_d, phi_d) {t.shape}, {int(t.valid.sum())} cells above the horizon"
'''

SPEC = """# Text table

Line 1 `kescl-text-table 1`; line 2 the sizes theta_h, theta_d, phi_d; then
one line per cell in C order (phi_d fastest): `r g b` in 1/sr, or `-` for a
cell below the horizon. At most 2^20 cells.
"""

# The one registry entry, made before the command line is imported.
DRIVER = """
import sys
sys.path.insert(0, sys.argv.pop(1))
import text_table
from kescl.io import registry
registry.FORMATS += (registry.Format(
    "text", "text table", (".ktab",), sys.argv.pop(1), (registry.ISO,), sniff=text_table.sniff,
    read=text_table.read, write=lambda p, t, o: text_table.write(p, t), describe=text_table.describe),)
from kescl.cli import main
main()
"""

SHAPE = (6, 6, 12)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("format")
    (root / "text_table.py").write_text(MODULE)
    (root / "text-table.md").write_text(SPEC)
    (root / "driver.py").write_text(textwrap.dedent(DRIVER))
    (root / "model.json").write_text(example_text("ggx-aniso.json"))
    return root


def kescl(folder, *args):
    return subprocess.run([sys.executable, str(folder / "driver.py"), str(folder), str(folder / "text-table.md"),
                           *map(str, args)], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def tabulated(folder):
    out = kescl(folder, "tabulate", folder / "model.json", "-o", folder / "t.ktab",
                "--shape", ",".join(map(str, SHAPE)), "--azimuths", "4")
    assert out.returncode == 0, out.stderr
    return folder / "t.ktab"


def load(folder, path):
    sys.path.insert(0, str(folder))
    try:
        import text_table
        return text_table.read(path)
    finally:
        sys.path.remove(str(folder))


def test_tabulate_writes_the_model_into_it(folder, tabulated):
    from kescl.models import load_model
    from kescl.tabulate import tabulate_iso

    got = load(folder, tabulated)
    want = tabulate_iso(load_model(folder / "model.json"), 4, shape=SHAPE, show_progress=False)
    np.testing.assert_array_equal(got.valid, want.valid)
    np.testing.assert_array_equal(got.rgb[got.valid], np.asarray(want.rgb, np.float64)[want.valid])
    named = kescl(folder, "tabulate", folder / "model.json", "-o", folder / "n.ktab", "--format", "text",
                  "--shape", ",".join(map(str, SHAPE)), "--azimuths", "4")
    assert named.returncode == 0, named.stderr
    assert (folder / "n.ktab").read_bytes() == tabulated.read_bytes()


def test_convert_takes_it_both_ways(folder, tabulated, tmp_path):
    out = kescl(folder, "convert", tabulated, tmp_path / "t.exr")
    assert out.returncode == 0, out.stderr
    exr = read_exr_table(tmp_path / "t.exr")
    table = load(folder, tabulated)
    np.testing.assert_array_equal(exr.valid, table.valid)
    np.testing.assert_array_equal(np.asarray(exr.rgb, np.float64)[exr.valid], table.rgb[table.valid])
    back = kescl(folder, "convert", tmp_path / "t.exr", tmp_path / "back.ktab")
    assert back.returncode == 0, back.stderr
    assert (tmp_path / "back.ktab").read_bytes() == tabulated.read_bytes()


def test_info_tells_it_by_content(folder, tabulated, tmp_path):
    out = kescl(folder, "info", tabulated)
    assert out.returncode == 0, out.stderr
    assert f"text table, dimensions (theta_h, theta_d, phi_d) {SHAPE}" in out.stdout
    misnamed = tmp_path / "t.binary"
    misnamed.write_bytes(tabulated.read_bytes())
    out = kescl(folder, "info", misnamed)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "the content is a text table" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    truncated = tmp_path / "cut.ktab"
    truncated.write_bytes(tabulated.read_bytes()[:-40])
    out = kescl(folder, "info", truncated)
    assert out.returncode != 0 and "truncated" in out.stderr and "Traceback" not in out.stderr
