"""MERL .binary: byte layout against formats/merl.md, round trip, lookup at bin
sample directions, refusal of malformed files."""

import numpy as np
import pytest

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.io.merl import BELOW_HORIZON, SCALES, lookup, merl_size, read_merl, write_merl
from kescl.presets import example_model
from kescl.tabulate import IsoTable, tabulate_iso


@pytest.fixture(scope="module")
def satin_table():
    return tabulate_iso(example_model("kes"), 16, show_progress=False)


def test_byte_layout_matches_the_spec(tmp_path, satin_table):
    path = tmp_path / "t.binary"
    write_merl(path, satin_table)
    raw = path.read_bytes()
    assert len(raw) == 34_992_012 == merl_size()
    assert np.frombuffer(raw[:12], "<i4").tolist() == [90, 90, 180]
    planes = np.frombuffer(raw[12:], "<f8").reshape(3, 90, 90, 180)
    i, j, k = 40, 20, 100  # a valid cell: value / scale per channel, phi_d fastest
    assert satin_table.valid[i, j, k]
    np.testing.assert_array_equal(planes[:, i, j, k], satin_table.rgb[i, j, k] / SCALES)
    flat = k + j * 180 + i * 180 * 90
    assert np.frombuffer(raw[12 + 8 * flat: 20 + 8 * flat], "<f8")[0] == planes[0, i, j, k]
    assert np.all(planes[:, ~satin_table.valid] == BELOW_HORIZON)
    assert np.all(planes[:, satin_table.valid] >= 0) and np.all(np.isfinite(planes))


def test_round_trip_is_exact(tmp_path, satin_table):
    path = tmp_path / "t.binary"
    write_merl(path, satin_table)
    back = read_merl(path)
    np.testing.assert_array_equal(back.valid, satin_table.valid)
    np.testing.assert_allclose(back.rgb, satin_table.rgb, rtol=2e-16)


def test_lookup_at_bin_sample_directions_reads_back_each_bin(tmp_path, satin_table):
    path = tmp_path / "t.binary"
    write_merl(path, satin_table)
    table = read_merl(path)
    th, td, pd = geo.merl_bin_centers()
    rng = np.random.default_rng(3)
    i, j, k = np.nonzero(table.valid)
    sel = rng.choice(len(i), 5000, replace=False)
    i, j, k = i[sel], j[sel], k[sel]
    wi, wo = geo.half_diff_to_dirs(th[i], rng.uniform(-np.pi, np.pi, len(i)), td[j], pd[k])
    ti, pi_ = geo.vec_to_sph(wi)
    to, po = geo.vec_to_sph(wo)
    np.testing.assert_array_equal(lookup(table, ti, pi_, to, po), table.rgb[i, j, k])


def test_below_horizon_lookup_is_negative(satin_table):
    # theta_i = 80 deg, theta_o = 80 deg, opposite azimuths with a large theta_h: a masked cell
    got = lookup(satin_table, np.radians(85), 0.0, np.radians(85), np.radians(100))
    th, _, td, pd = geo.angles_to_half_diff(np.radians(85), 0.0, np.radians(85), np.radians(100))
    flat = geo.merl_flat_index(th, td, pd)
    if not satin_table.valid.reshape(-1)[flat]:
        assert np.all(got < 0)


@pytest.mark.parametrize("damage", ["truncate", "extend", "header", "short", "nan"])
def test_malformed_files_are_refused(tmp_path, satin_table, damage):
    path = tmp_path / "t.binary"
    write_merl(path, satin_table)
    raw = bytearray(path.read_bytes())
    if damage == "truncate":
        raw = raw[:-8]
        msg = "truncated"
    elif damage == "extend":
        raw += b"\0" * 8
        msg = "longer than its header says"
    elif damage == "header":
        raw[:12] = np.array([90, -1, 180], "<i4").tobytes()
        msg = "header dimensions"
    elif damage == "short":
        raw = raw[:7]
        msg = "too short"
    else:
        raw[12:20] = np.array([np.nan], "<f8").tobytes()
        msg = "NaN or Inf"
    path.write_bytes(bytes(raw))
    with pytest.raises(KesclError, match=msg):
        read_merl(path)


def test_reads_a_database_style_file(tmp_path):
    """The original database stores raw values with the same scales and negative invalid cells."""
    rng = np.random.default_rng(0)
    raw = rng.uniform(0, 2000, (3, 90, 90, 180))
    raw[:, 89, 89, :] = -1.0
    path = tmp_path / "db.binary"
    path.write_bytes(np.array([90, 90, 180], "<i4").tobytes() + raw.astype("<f8").tobytes())
    t = read_merl(path)
    assert not t.valid[89, 89].any() and t.valid[:89].all()
    np.testing.assert_allclose(t.rgb[10, 20, 30], raw[:, 10, 20, 30] * SCALES)


def test_writer_leaves_no_partial_file(tmp_path):
    bad = IsoTable(rgb=np.zeros((2, 2, 2, 3)), valid=np.ones((2, 2, 2), bool))
    path = tmp_path / "t.binary"
    path.write_bytes(b"old")

    class Boom(Exception):
        pass

    import kescl.io.merl as merl

    real = merl.np.ascontiguousarray
    def fail(*a, **k):
        raise Boom()
    merl.np.ascontiguousarray = fail
    try:
        with pytest.raises(Boom):
            write_merl(path, bad, nonstandard_size=True)
    finally:
        merl.np.ascontiguousarray = real
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["t.binary"]


GOLDEN = __import__("pathlib").Path(__file__).parent.parent / "formats" / "golden" / "merl-2x2x4.binary"


def golden_table():
    """The table formats/golden/merl-2x2x4.binary was written from (see formats/merl.md)."""
    idx = np.arange(16).reshape(2, 2, 4)
    rgb = np.stack([idx / 1500.0, idx * 2.3 / 1500.0, np.full((2, 2, 4), 0.5)], axis=-1)
    valid = np.ones((2, 2, 4), bool)
    valid[1, 1, 0] = False
    rgb[~valid] = 0.0
    return IsoTable(rgb=rgb, valid=valid)


def test_golden_file_bytes(tmp_path):
    raw = GOLDEN.read_bytes()
    assert len(raw) == 12 + 3 * 8 * 16
    assert np.frombuffer(raw[:12], "<i4").tolist() == [2, 2, 4]
    planes = np.frombuffer(raw[12:], "<f8").reshape(3, 16)
    want_r = np.arange(16.0)
    want_r[12] = -1.0  # cell (1, 1, 0) is below the horizon
    np.testing.assert_allclose(planes[0], want_r, rtol=1e-15)
    np.testing.assert_allclose(planes[2, :12], 0.5 * 1500 / 1.66, rtol=1e-15)
    path = tmp_path / "g.binary"
    write_merl(path, golden_table(), nonstandard_size=True)
    assert path.read_bytes() == raw
    back = read_merl(GOLDEN)
    np.testing.assert_array_equal(back.valid, golden_table().valid)
    np.testing.assert_allclose(back.rgb, golden_table().rgb, rtol=1e-15)


def test_horizon_rule_a_cell_counts_when_any_part_is_above():
    """Grazing pairs above the surface never read "Below horizon" where the model is non-zero
    (with the centre rule 27 of 4,999 did), and a partly-above cell's sample point is above the
    horizon and inside its own bin."""
    from kescl.cl.evaluate import evaluate
    from kescl.tabulate import tabulate_iso

    model = example_model("kes")
    table = tabulate_iso(model, 4, show_progress=False)
    rng = np.random.default_rng(11)
    n = 5000
    ti, to = np.radians(rng.uniform(70, 89.9, n)), np.radians(rng.uniform(70, 89.9, n))
    pi_, po = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    wi, wo = geo.angles_to_dirs(ti, pi_, to, po)
    f = evaluate(model, wi, wo)
    marked = np.all(lookup(table, ti, pi_, to, po) < 0, axis=1) & np.any(f > 0, axis=1)
    assert marked.sum() == 0
    edge = geo.merl_above_horizon() & ~geo.above_horizon_mask(*geo.merl_bin_centers())
    i, j, k = np.nonzero(edge)
    assert len(i) > 10_000
    th, td, pd = geo.merl_sample_angles(i, j, k)
    a, b = np.cos(th) * np.cos(td), np.sin(th) * np.sin(td) * np.abs(np.cos(pd))
    assert np.all(a - b > 0)
    np.testing.assert_array_equal(geo.merl_theta_h_index(th), i)
    np.testing.assert_array_equal(geo.merl_theta_d_index(td), j)
    np.testing.assert_array_equal(geo.merl_phi_d_index(pd), k)
    assert np.all(table.valid[edge]) and np.all(table.rgb[edge] > 0)
