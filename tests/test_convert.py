"""`kescl convert` and `kescl tabulate` for every table format: lossless paths are exact,
lossy ones are refused until accepted, errors are one sentence with no traceback."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.cli import main
from kescl.io.aniso import read_aniso, write_aniso_table
from models_common import write_aniso
from kescl.io.dispatch import convert
from kescl.io.registry import read_table
from kescl.tables import anisotropize, isotropize
from kescl.io.merl import read_merl, write_merl
from kescl.presets import example_model
from kescl.tabulate import IsoTable, tabulate_iso
from kescl.tabulate_aniso import tabulate_aniso

ANISO_SHAPE = (8, 16, 8, 12)
ISO_SHAPE = (8, 8, 12)
EXAMPLE = Path(__file__).parent.parent / "examples" / "kes-satin.json"


def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.output


@pytest.fixture
def files(tmp_path):
    model = example_model("kes")
    write_aniso(tmp_path / "a.bsdf", model, ANISO_SHAPE, show_progress=False)
    write_merl(tmp_path / "m.binary", tabulate_iso(model, 8, shape=ISO_SHAPE, show_progress=False),
               nonstandard_size=True)
    return tmp_path


def values(table):
    return np.asarray(table.rgb, dtype=np.float64)


@pytest.mark.parametrize("src, chain", [
    ("a.bsdf", ["b.exr", "c.bsdf", "d.exr", "e.bsdf"]),
    ("m.binary", ["b.exr", "c.binary", "d.exr", "e.binary"]),
])
def test_lossless_chains_are_exact(files, src, chain):
    prev = files / src
    for name in chain:
        code, out = run("convert", prev, files / name, "--non-standard-size")
        assert code == 0, out
        prev = files / name
    assert (files / src).read_bytes() == (files / chain[-1]).read_bytes()


def test_aniso_to_merl_needs_isotropize(files):
    code, out = run("convert", files / "a.bsdf", files / "x.binary")
    assert code == 1 and "--isotropize" in out and "averages" in out
    assert "Traceback" not in out and out.count("\n") == 1
    assert not (files / "x.binary").exists()
    code, out = run("convert", files / "a.bsdf", files / "x.binary", "--isotropize")
    assert code == 1 and "--non-standard-size" in out and "8 x 8 x 12" in out
    assert not (files / "x.binary").exists()
    code, out = run("convert", files / "a.bsdf", files / "x.binary", "--isotropize",
                    "--non-standard-size")
    assert code == 0 and "averaged over 16 phi_h bins" in out
    # EXR holding an anisotropic table is refused the same way
    run("convert", files / "a.bsdf", files / "a.exr")
    code, out = run("convert", files / "a.exr", files / "y.binary")
    assert code == 1 and "--isotropize" in out


def test_isotropized_table_is_the_rotation_average(files):
    """16 phi_h bins over 360 deg = tabulate_iso's 8 midpoint rotations over 180 deg (centre
    sampling); a lower-edge table is resampled to the centres by linear interpolation."""
    from kescl.tables import CENTRE

    model = example_model("kes")
    from kescl import geometry as geo

    iso = isotropize(tabulate_aniso(model, ANISO_SHAPE, sampling=CENTRE))
    direct = tabulate_iso(model, 8, shape=(8, 8, 12), show_progress=False)
    np.testing.assert_array_equal(iso.valid, direct.valid)
    centre_up = geo.above_horizon_mask(*geo.merl_bin_centers((8, 8, 12)))
    np.testing.assert_allclose(iso.rgb[centre_up], direct.rgb[centre_up], rtol=2e-6, atol=1e-12)
    assert np.all(iso.rgb[~centre_up] == 0)  # a centre table has no value where its centre is below
    fine = (32, 64, 32, 48)  # interpolation error shrinks with the bins
    resampled = isotropize(tabulate_aniso(model, fine))
    ref = tabulate_iso(model, 32, shape=(32, 32, 48), show_progress=False)
    # (the grazing theta_d spike of the last bin cannot be interpolated, so the median)
    seen = ref.valid[..., None] & (ref.rgb > 0)
    rel = np.abs(resampled.rgb - ref.rgb)[seen] / ref.rgb[seen]
    assert np.median(rel) < 0.03, np.median(rel)


def test_isotropic_to_aniso_and_back_is_exact(files):
    code, out = run("convert", files / "m.binary", files / "m.bsdf", "--phi-h-bins", "6")
    assert code == 0, out
    table = read_aniso(files / "m.bsdf")
    assert table.shape == (8, 6, 8, 12)
    merl = read_merl(files / "m.binary")
    for k in range(6):
        np.testing.assert_array_equal(table.rgb[:, k], merl.rgb.astype(np.float32))
    code, out = run("convert", files / "m.bsdf", files / "back.binary", "--isotropize",
                    "--non-standard-size")
    assert code == 0
    assert (files / "back.binary").read_bytes() == (files / "m.binary").read_bytes()


def test_float64_values_need_allow_rounding_for_exr(tmp_path):
    rng = np.random.default_rng(3)
    table = tabulate_iso(example_model("kes"), 4, shape=ISO_SHAPE, show_progress=False)
    noisy = IsoTable(rgb=table.rgb * (1 + 1e-12 * rng.random(table.rgb.shape)), valid=table.valid)
    write_merl(tmp_path / "f64.binary", noisy, nonstandard_size=True)
    code, out = run("convert", tmp_path / "f64.binary", tmp_path / "f.exr")
    assert code == 1 and "--allow-rounding" in out
    code, out = run("convert", tmp_path / "f64.binary", tmp_path / "f.exr", "--allow-rounding")
    assert code == 0 and "rounded to float32" in out


def test_to_option_and_slices(files):
    code, out = run("convert", files / "a.bsdf", files / "slices.exr", "--to", "slices",
                    "--phi-d", "45,135", "--phi-h", "0,90")
    assert code == 0 and "4 slice(s)" in out
    code, out = run("convert", files / "a.bsdf", files / "copy.aniso", "--to", "aniso")
    assert code == 0
    assert (files / "copy.aniso").read_bytes() == (files / "a.bsdf").read_bytes()
    code, out = run("convert", files / "a.bsdf", files / "x.txt")
    assert code == 1 and "extension" in out and "--to" in out
    code, out = run("convert", files / "missing.bsdf", files / "x.exr")
    assert code == 1 and "no such file" in out


def test_tabulate_writes_every_format(tmp_path):
    model = example_model("kes")
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "t.bsdf", "--shape", "8,16,8,12")
    assert code == 0 and "lower edges" in out and "26.6%" in out
    write_aniso(tmp_path / "lib.bsdf", model, ANISO_SHAPE, show_progress=False)
    assert (tmp_path / "t.bsdf").read_bytes() == (tmp_path / "lib.bsdf").read_bytes()
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "t.exr", "--shape", "8,8,12",
                    "--azimuths", "8", "--compression", "piz")
    assert code == 0, out
    iso = read_table(tmp_path / "t.exr")
    direct = tabulate_iso(model, 8, shape=ISO_SHAPE, show_progress=False)
    np.testing.assert_array_equal(iso.rgb, direct.rgb)
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "a.exr", "--format", "exr-aniso",
                    "--shape", "8,16,8,12", "--pixel-type", "half")
    assert code == 0, out
    np.testing.assert_allclose(read_table(tmp_path / "a.exr").rgb,
                               tabulate_aniso(model, ANISO_SHAPE).rgb, rtol=2 ** -10)
    assert read_table(tmp_path / "a.exr").sampling == "lower-edge"
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "c.bsdf", "--shape", "8,16,8,12",
                    "--sampling", "centre")
    assert code == 0 and "centres" in out and read_table(tmp_path / "c.bsdf").sampling == "centre"
    code, out = run("convert", tmp_path / "c.bsdf", tmp_path / "c.exr")
    assert code == 0 and read_table(tmp_path / "c.exr").sampling == "centre"
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "m.binary", "--shape", "8,8,12",
                    "--non-standard-size")
    assert code == 0 and read_merl(tmp_path / "m.binary").shape == ISO_SHAPE
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "n.bsdf", "--non-reciprocal",
                    "--shape", "4,8,4,8")
    assert code == 0 and read_aniso(tmp_path / "n.bsdf").reciprocal is False
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "bad.bsdf", "--shape", "8,8,12")
    assert code == 1 and "4 integers" in out


def test_convert_refuses_to_overwrite_its_input(files):
    with pytest.raises(Exception, match="overwrite the input"):
        convert(files / "a.bsdf", files / "a.bsdf")


def test_anisotropize_is_a_view(files):
    merl = read_merl(files / "m.binary")
    view = anisotropize(merl, 360)
    assert view.rgb.shape == ISO_SHAPE[:1] + (360,) + ISO_SHAPE[1:] + (3,)
    assert view.rgb.base is not None and view.rgb.strides[1] == 0
    write_aniso_table(files / "wide.bsdf", view)
    assert read_aniso(files / "wide.bsdf").shape[1] == 360


def test_info_describes_aniso_exr_and_slices(files):
    run("convert", files / "a.bsdf", files / "a.exr")
    run("convert", files / "a.bsdf", files / "s.exr", "--to", "slices")
    code, out = run("info", files / "a.bsdf", files / "a.exr", files / "s.exr")
    assert code == 0, out
    assert "anisotropic 4D BRDF table" in out and "(8, 16, 8, 12)" in out
    assert "kescl EXR anisotropic BRDF table" in out and "slice image" in out


# --- strict outputs: every case refused with one sentence ---------------------------------

def one_sentence_error(code, out, *words):
    # a warning about the model (e.g. its albedo) may come first, on its own line
    out = "".join(line for line in out.splitlines(keepends=True) if not line.startswith("warning:"))
    assert code == 1 and "Traceback" not in out and out.count("\n") == 1, out
    assert out.rstrip().endswith(".")
    for w in words:
        assert w in out, out


def test_tabulate_refuses_a_nonstandard_merl_before_computing(tmp_path):
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "small.binary", "--shape", "30,30,60")
    one_sentence_error(code, out, "90 x 90 x 180", "30 x 30 x 60", "--non-standard-size")
    assert list(tmp_path.iterdir()) == []


def test_info_flags_a_nonstandard_merl(files):
    code, out = run("info", files / "m.binary")
    assert code == 0 and "NON-STANDARD" in out
    write_merl(files / "std.binary", tabulate_iso(example_model("kes"), 1, show_progress=False))
    code, out = run("info", files / "std.binary")
    assert code == 0 and "(standard)" in out and "NON-STANDARD" not in out


def test_slices_must_go_to_an_exr_name(files):
    code, out = run("convert", files / "a.bsdf", files / "sl.png", "--to", "slices")
    one_sentence_error(code, out, "sl.png", ".exr")
    assert not (files / "sl.png").exists()


def test_an_extension_that_contradicts_the_format_is_refused(files):
    code, out = run("convert", files / "a.bsdf", files / "x.binary", "--to", "aniso")
    one_sentence_error(code, out, ".bsdf or .aniso")
    code, out = run("tabulate", EXAMPLE, "-o", files / "t.bsdf", "--format", "merl")
    one_sentence_error(code, out, ".binary")


def test_tabulate_hints_name_its_own_option(files):
    code, out = run("tabulate", EXAMPLE, "-o", files / "t.dat")
    one_sentence_error(code, out, "--format")
    assert "--to" not in out


def test_content_and_name_must_agree(files):
    """A MERL file renamed .bsdf is told by its content, and the mismatch is refused."""
    (files / "renamed.bsdf").write_bytes((files / "m.binary").read_bytes())
    for cmd in (["info", files / "renamed.bsdf"], ["convert", files / "renamed.bsdf", files / "o.exr"]):
        code, out = run(*cmd)
        one_sentence_error(code, out, "renamed.bsdf", "MERL", "rename")
    (files / "m.dat").write_bytes((files / "m.binary").read_bytes())  # no table suffix: content decides
    assert isinstance(read_table(files / "m.dat"), IsoTable)


def test_moonray_cannot_read_more_than_715_million_cells(tmp_path):
    code, out = run("tabulate", EXAMPLE, "-o", tmp_path / "nr.bsdf", "--non-reciprocal",
                    "--shape", "90,360,90,360")
    one_sentence_error(code, out, "1,049,760,000 cells", "715,827,882", "32-bit")
    assert list(tmp_path.iterdir()) == []


def test_render_refuses_a_name_its_container_does_not_match(tmp_path):
    code, out = run("render", EXAMPLE, "-o", tmp_path / "z.jpg", "--width", "8")
    one_sentence_error(code, out, "z.jpg", ".png")
    code, out = run("render", EXAMPLE, "-o", tmp_path / "z.png", "--width", "8", "--exr", tmp_path / "z.tif")
    one_sentence_error(code, out, "z.tif", ".exr")
    assert list(tmp_path.iterdir()) == []


def test_import_brdf_reads_a_table_into_a_capture(files):
    """Any table becomes a capture for `kescl fit`: the samples hold the table's own lookup."""
    from kescl.capture.file import read_capture
    from kescl.tables import table_brdf

    code, out = run("import-brdf", files / "a.bsdf", "-o", files / "a.capture")
    assert code == 0, out
    cap = read_capture(files / "a.capture")
    assert cap.n > 1000 and cap.meta["source"]["kind"] == "aniso"
    wi, wo = cap.directions()
    np.testing.assert_allclose(cap.value, table_brdf(read_aniso(files / "a.bsdf"))(wi, wo), rtol=1e-6)
