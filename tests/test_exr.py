"""EXR tables and slices: exact round trips, self-describing headers, a second reader
(OpenImageIO), and refusal of malformed files."""

import numpy as np
import pytest

from kescl.errors import KesclError
from kescl.io.aniso import read_aniso, write_aniso_table
from kescl.io.exr import (BELOW_HORIZON, read_exr_table, table_header, write_exr_slices,
                          write_exr_table)
from kescl.io.merl import read_merl, write_merl
from kescl.models import model_from_dict
from kescl.presets import example_model
from kescl.tabulate import tabulate_iso
from kescl.tabulate_aniso import AnisoTable, tabulate_aniso

oiio = pytest.importorskip("OpenImageIO", reason="the test extra installs OpenImageIO")

ISO_SHAPE = (16, 16, 32)
ANISO_SHAPE = (8, 16, 8, 12)


@pytest.fixture(scope="module")
def iso():
    return tabulate_iso(example_model("kes"), 8, shape=ISO_SHAPE, show_progress=False)


@pytest.fixture(scope="module")
def aniso():
    params = dict(example_model("kes").to_dict()["params"])
    params["rho_135"] = [0.5 * v for v in params["rho_135"]]  # a twill: no mirror symmetry
    return tabulate_aniso(model_from_dict({"model": "kes", "params": params}), ANISO_SHAPE)


@pytest.mark.parametrize("compression", ["zip", "piz"])
def test_merl_exr_merl_is_byte_exact(tmp_path, iso, compression):
    write_merl(tmp_path / "a.binary", iso, nonstandard_size=True)
    write_exr_table(tmp_path / "a.exr", read_merl(tmp_path / "a.binary"), compression=compression)
    write_merl(tmp_path / "b.binary", read_exr_table(tmp_path / "a.exr"), nonstandard_size=True)
    assert (tmp_path / "a.binary").read_bytes() == (tmp_path / "b.binary").read_bytes()


@pytest.mark.parametrize("compression", ["zip", "piz"])
def test_aniso_exr_aniso_is_byte_exact(tmp_path, aniso, compression):
    write_aniso_table(tmp_path / "a.bsdf", aniso)
    write_exr_table(tmp_path / "a.exr", read_aniso(tmp_path / "a.bsdf"), compression=compression)
    back = read_exr_table(tmp_path / "a.exr")
    assert isinstance(back, AnisoTable) and back.reciprocal
    write_aniso_table(tmp_path / "b.bsdf", back)
    assert (tmp_path / "a.bsdf").read_bytes() == (tmp_path / "b.bsdf").read_bytes()


def test_half_pixels_round_to_half_and_refuse_overflow(tmp_path, iso):
    write_exr_table(tmp_path / "h.exr", iso, pixel_type="half")
    back = read_exr_table(tmp_path / "h.exr")
    np.testing.assert_array_equal(back.valid, iso.valid)
    v = iso.rgb[iso.valid]
    np.testing.assert_allclose(back.rgb[iso.valid], v, rtol=2 ** -10, atol=2 ** -24)
    hot = type(iso)(rgb=iso.rgb * 1e3, valid=iso.valid)
    with pytest.raises(KesclError, match="beyond half's largest value"):
        write_exr_table(tmp_path / "hot.exr", hot, pixel_type="half")
    assert not (tmp_path / "hot.exr").exists()


def test_header_describes_the_parameterisation(iso, aniso):
    h = table_header(aniso)
    assert h["kescl:format"] == "kescl-brdf-table" and h["kescl:kind"] == "anisotropic"
    assert h["kescl:axes"] == ["theta_h", "phi_h", "theta_d", "phi_d"]
    assert (h["kescl:nThetaH"], h["kescl:nPhiH"], h["kescl:nThetaD"], h["kescl:nPhiD"]) == ANISO_SHAPE
    for key in ("kescl:thetaHMapping", "kescl:phiHMapping", "kescl:thetaDMapping",
                "kescl:phiDMapping", "kescl:halfDiff", "kescl:frame", "kescl:units",
                "kescl:belowHorizon", "kescl:layout"):
        assert isinstance(h[key], str) and len(h[key]) > 10, key
    assert "sqrt" in h["kescl:thetaHMapping"] and "1/sr" in h["kescl:units"]
    assert table_header(iso)["kescl:belowHorizon"].startswith("-1")


def test_a_second_library_reads_the_table(tmp_path, iso, aniso):
    """OpenImageIO sees the same pixels and the kescl:* attributes."""
    write_exr_table(tmp_path / "iso.exr", iso, compression="piz")
    write_exr_table(tmp_path / "aniso.exr", aniso)
    for name, table in (("iso.exr", iso), ("aniso.exr", aniso)):
        inp = oiio.ImageInput.open(str(tmp_path / name))
        assert inp is not None, oiio.geterror()
        spec = inp.spec()
        assert spec.channelnames == ("R", "G", "B")
        assert spec.width == table.shape[-1] and spec.height == np.prod(table.shape[:-1])
        assert spec.getattribute("kescl:format") == "kescl-brdf-table"
        assert spec.getattribute("kescl:nThetaH") == table.shape[0]
        pixels = inp.read_image(0, 0, 0, 3, "float").reshape(table.shape + (3,))
        inp.close()
        if name == "iso.exr":
            want = np.where(iso.valid[..., None], iso.rgb, BELOW_HORIZON).astype(np.float32)
        else:
            want = aniso.rgb
        np.testing.assert_array_equal(pixels, want)


def test_slices_show_theta_h_by_theta_d(tmp_path, iso, aniso):
    names = write_exr_slices(tmp_path / "s.exr", aniso, phi_d_deg=(90.0, 20.0), phi_h_deg=(0.0, 90.0))
    assert len(names) == 4
    inp = oiio.ImageInput.open(str(tmp_path / "s.exr"))
    assert inp.spec().getattribute("oiio:subimages") == 4
    inp.seek_subimage(3, 0)
    spec = inp.spec()
    assert (spec.width, spec.height) == (ANISO_SHAPE[2], ANISO_SHAPE[0])  # x = theta_d, y = theta_h
    k, m = spec.getattribute("kescl:phiHBin"), spec.getattribute("kescl:phiDBin")
    assert (k, m) == (4, 1)  # 90 deg of 16 phi_h bins; 20 deg of 12 phi_d bins over 180
    np.testing.assert_array_equal(inp.read_image(3, 0, 0, 3, "float"), aniso.rgb[:, k, :, m])
    inp.close()
    write_exr_slices(tmp_path / "i.exr", iso, phi_d_deg=(45.0,))
    with pytest.raises(KesclError, match="slice image"):
        read_exr_table(tmp_path / "i.exr")
    with pytest.raises(KesclError, match="outside"):
        write_exr_slices(tmp_path / "x.exr", iso, phi_d_deg=(190.0,))


def test_tables_hold_no_nan_inf_or_negative_but_the_marker(tmp_path, iso, aniso):
    import OpenEXR

    write_exr_table(tmp_path / "i.exr", iso)
    write_exr_table(tmp_path / "a.exr", aniso)
    for name in ("i.exr", "a.exr"):
        ch = OpenEXR.File(str(tmp_path / name), separate_channels=True).channels()
        px = np.stack([ch[c].pixels for c in "RGB"], -1)
        assert np.all(np.isfinite(px))
        negative = px < 0
        assert np.all(px[negative] == BELOW_HORIZON) and (name == "i.exr") == negative.any()


# --- refusals --------------------------------------------------------------------

def rewrite(tmp_path, src, edit_header=None, edit_pixels=None, drop=None):
    import OpenEXR

    f = OpenEXR.File(str(src), separate_channels=True)
    header = {k: v for k, v in f.header().items() if k.startswith("kescl:") or k == "compression"}
    if edit_header:
        edit_header(header)
    channels = {c: ch.pixels.copy() for c, ch in f.channels().items() if c != drop}
    if edit_pixels:
        edit_pixels(channels)
    out = tmp_path / "bad.exr"
    OpenEXR.File(header, channels).write(str(out))
    return out


def test_malformed_exr_files_are_refused(tmp_path, iso):
    good = tmp_path / "good.exr"
    write_exr_table(good, iso)

    def raw_file(name, data):
        (tmp_path / name).write_bytes(data)
        return tmp_path / name

    cases = {
        "not an OpenEXR file": lambda: raw_file("junk.exr", b"not an image" * 10),
        "truncated or damaged": lambda: raw_file("cut.exr", good.read_bytes()[:400]),
        "not a kescl table": lambda: rewrite(tmp_path, good, lambda h: h.pop("kescl:format")),
        "version 7": lambda: rewrite(tmp_path, good, lambda h: h.update({"kescl:version": 7})),
        "need 32 x 128": lambda: rewrite(tmp_path, good, lambda h: h.update({"kescl:nThetaD": 8})),
        "missing or not integers": lambda: rewrite(tmp_path, good, lambda h: h.pop("kescl:nPhiD")),
        "the channels are G, R": lambda: rewrite(tmp_path, good, drop="B"),
        "NaN or Inf": lambda: rewrite(tmp_path, good, edit_pixels=lambda c: c["R"].__setitem__((3, 3), np.nan)),
        "negative values other than": lambda: rewrite(
            tmp_path, good, edit_pixels=lambda c: c["G"].__setitem__((0, 0), -0.25)),
    }
    for words, make in cases.items():
        path = make()
        with pytest.raises(KesclError) as err:
            read_exr_table(path)
        message = str(err.value)
        assert words in message and str(path) in message and message.endswith("."), (words, message)


def test_unknown_pixel_type_and_compression_are_refused(tmp_path, iso):
    with pytest.raises(KesclError, match="pixel type"):
        write_exr_table(tmp_path / "x.exr", iso, pixel_type="uint")
    with pytest.raises(KesclError, match="compression"):
        write_exr_table(tmp_path / "x.exr", iso, compression="dwaa")
