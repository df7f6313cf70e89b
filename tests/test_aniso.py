"""The anisotropic 4D table (MoonRay's layout): bytes against formats/merl-aniso.md,
values against the model at the bins' sample directions, symmetry filling,
MoonRay's lookup, bounded memory, and refusal of malformed files."""

import struct
import tracemalloc

import numpy as np
import pytest

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.io.aniso import (HEADER_BYTES, aniso_size, lookup, moonray_indices, read_aniso,
                            write_aniso_table)
from kescl.models import MODELS, model_from_dict
from kescl.presets import example_model
from models_common import KES_GRID_VARIANTS, variant_model, write_aniso
from kescl.tables import CENTRE, LOWER_EDGE, SAMPLINGS
from kescl.tabulate_aniso import (MOONRAY_SHAPE, AnisoTable, aniso_bin_centers, cell_directions,
                                  symmetry_plan, symmetry_savings, tabulate_aniso,
                                  tabulate_aniso_reference)

SHAPE = (8, 16, 8, 12)
FLOAT32_REL = 1e-5  # kernel (float32) against the float64 reference, above 1e-6 of the peak


def twill():
    """A bias-asymmetric KES fabric (rho_45 != rho_135): no mirror symmetry."""
    params = dict(example_model("kes").to_dict()["params"])
    params["rho_135"] = [0.5 * v for v in params["rho_135"]]
    return model_from_dict({"model": "kes", "params": params})


def all_cells(shape):
    return [a.ravel() for a in np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")]


def assert_matches_reference(values, model, shape, reciprocal=True, sampling=LOWER_EDGE):
    """values (n_cells, 3) in C order against the reference at every cell's sample directions."""
    ref = tabulate_aniso_reference(model, *all_cells(shape), shape=shape, reciprocal=reciprocal,
                                   sampling=sampling)
    floor = 1e-6 * ref.max()
    big = ref > floor
    rel = np.abs(values - ref)[big] / ref[big]
    assert rel.max() < FLOAT32_REL, f"max rel err {rel.max():.3g}"
    assert np.all(np.abs(values - ref)[~big] <= floor)
    assert np.all(values[ref == 0] == 0)


def test_file_bytes_follow_the_spec(tmp_path):
    """Header words, size, and every cell at the spec's offset equal the model there."""
    model = twill()
    path = tmp_path / "t.bsdf"
    stats = write_aniso(path, model, SHAPE, show_progress=False)
    raw = path.read_bytes()
    n_th, n_ph, n_td, n_pd = SHAPE
    assert len(raw) == 20 + 12 * n_th * n_ph * n_td * n_pd == aniso_size(SHAPE) == stats["bytes"]
    assert struct.unpack("<5i", raw[:20]) == (n_th, n_ph, n_td, n_pd, 1)
    # offset of (i, k, j, m, c): 20 + 4 * (3 * (((i * n_ph + k) * n_td + j) * n_pd + m) + c)
    i, k, j, m = all_cells(SHAPE)
    cell = ((i * n_ph + k) * n_td + j) * n_pd + m
    floats = np.frombuffer(raw, dtype="<f4", offset=20)
    values = np.stack([floats[3 * cell + c] for c in range(3)], axis=1).astype(np.float64)
    assert_matches_reference(values, model, SHAPE)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_example_is_finite_positive_and_zero_below_the_horizon(name):
    table = tabulate_aniso(example_model(name), SHAPE)
    assert np.all(np.isfinite(table.rgb)) and np.all(table.rgb >= 0) and table.rgb.max() > 0
    below = ~table.valid
    assert below.any()
    assert np.all(table.rgb.transpose(0, 2, 3, 1, 4)[below] == 0)


@pytest.mark.parametrize("model_fn", [lambda: example_model("kes"), twill,
                                      lambda: example_model("ggx-aniso")],
                         ids=["kes-mirror", "kes-twill", "ggx-aniso"])
@pytest.mark.parametrize("reciprocal", [True, False])
@pytest.mark.parametrize("sampling", SAMPLINGS)
def test_symmetry_filled_cells_equal_the_model(model_fn, reciprocal, sampling):
    """Copied cells (2-fold turn, mirror, reciprocity) hold what the model gives there,
    for both sample conventions (their mirror maps differ: n - 1 - k vs (n - k) mod n)."""
    model = model_fn()
    table = tabulate_aniso(model, SHAPE, reciprocal=reciprocal, sampling=sampling)
    assert_matches_reference(table.rgb.reshape(-1, 3).astype(np.float64), model, SHAPE, reciprocal,
                             sampling)


@pytest.mark.parametrize("name, params", KES_GRID_VARIANTS)
def test_kes_grid_programs_match_the_model_in_the_anisotropic_table(name, params):
    """Every switch of the KES grid kernels (leaf, grazing cap, masking) at every cell, in the
    table whose phi_h bins are single rotations (both halves of the turn)."""
    model = variant_model(name, params)
    table = tabulate_aniso(model, SHAPE)
    assert_matches_reference(table.rgb.reshape(-1, 3).astype(np.float64), model, SHAPE)


def test_symmetry_skips_what_it_should():
    n_ph, n_pd = MOONRAY_SHAPE[1], MOONRAY_SHAPE[3]
    assert len(symmetry_plan(example_model("kes"), MOONRAY_SHAPE, sampling=CENTRE).computed) == n_ph // 4
    # lower edges: phi_h = 0 and 90 deg are their own mirror images, one more orbit
    assert len(symmetry_plan(example_model("kes"), MOONRAY_SHAPE).computed) == n_ph // 4 + 1
    assert len(symmetry_plan(twill(), MOONRAY_SHAPE).computed) == n_ph // 2
    odd = (4, 7, 4, 6)
    plan = symmetry_plan(example_model("kes"), odd, sampling=CENTRE)  # no 2-fold skip: odd phi_h
    assert len(plan.computed) == 4 and plan.flip.sum() == 3
    non_recip = symmetry_plan(twill(), MOONRAY_SHAPE, reciprocal=False)
    assert non_recip.phi_d_computed == n_pd // 2
    saved = symmetry_savings(example_model("kes"))
    assert saved["cells"] == np.prod(MOONRAY_SHAPE) and saved["fraction"] < 0.2


def test_float64_kernel_agrees_to_1e_10():
    model = twill()
    table = tabulate_aniso(model, SHAPE, precision="float64")
    ref = tabulate_aniso_reference(model, *all_cells(SHAPE), shape=SHAPE)
    big = ref > 1e-9 * ref.max()
    assert np.max(np.abs(table.rgb.reshape(-1, 3) - ref)[big] / ref[big]) < 1e-10


@pytest.mark.parametrize("reciprocal", [True, False])
def test_moonray_lookup_at_bin_centres_returns_the_bin(reciprocal):
    """MoonRay's index maps send every bin's centre directions back to that bin."""
    model = twill()
    table = tabulate_aniso(model, SHAPE, reciprocal=reciprocal, sampling=CENTRE)
    cells = all_cells(SHAPE)
    wi, wo = cell_directions(*cells, shape=SHAPE, reciprocal=reciprocal, sampling=CENTRE)
    (i, k, j, m), usable = moonray_indices(table, wi, wo)
    assert usable.all()
    for got, want in zip((i, k, j, m), cells):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(lookup(table, wi, wo), table.rgb[tuple(cells)])


def test_moonray_lower_edges_drop_a_bin():
    """A constant lookup at MoonRay's own sampling point reads the bin below (its 1e-3 shrink);
    its interpolating lookups put sample i at index i exactly, which is what they want."""
    n = 90
    lower_edge = (np.arange(1, n) / n) ** 2 * (0.5 * np.pi)  # MoonRay's getThetaH(i)
    index = (np.sqrt(lower_edge / (0.5 * np.pi)) * (n - 1e-3)).astype(int)
    assert np.all(index == np.arange(1, n) - 1)


def test_interpolated_lookup_is_at_least_as_accurate_as_constant():
    """On a lower-edge table (the .bsdf default) MoonRay's interpolating lookups beat its
    constant one at random pairs; on a centre table quadrilinear would be the worst."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "acc", Path(__file__).parent.parent / "examples" / "moonray_lookup_accuracy.py")
    acc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(acc)
    err = acc.lookup_errors(example_model("kes"), (32, 64, 32, 32), n_pairs=3000)
    lower = {interp: err[LOWER_EDGE, interp][0] for interp in ("constant", "linear-phi-h", "quadrilinear")}
    assert lower["quadrilinear"] <= lower["linear-phi-h"] <= lower["constant"], lower
    assert lower["quadrilinear"] < 0.25 * lower["constant"], lower
    assert err[CENTRE, "quadrilinear"][0] > err[CENTRE, "constant"][0]  # why the default moved


def test_quadrilinear_lookup_at_sample_points_returns_the_sample():
    """MoonRay's interpolation weights put lower-edge sample i at index i: a lookup at a
    sample point's own directions gives its value back (within the 1e-3 shrink)."""
    model = twill()
    table = tabulate_aniso(model, SHAPE)
    i, k, j, m = (a[::7] for a in all_cells(SHAPE))
    inner = (i > 0) & (j > 0) & (i < SHAPE[0] - 1) & (j < SHAPE[2] - 1) & (k > 0) & (m > 0)
    i, k, j, m = i[inner], k[inner], j[inner], m[inner]
    wi, wo = cell_directions(i, k, j, m, shape=SHAPE)
    got = lookup(table, wi, wo, "quadrilinear")
    want = table.rgb[i, k, j, m].astype(np.float64)
    assert np.median(np.abs(got - want) / np.maximum(want, 1e-6)) < 0.02


def test_lookup_black_rule_is_moonrays():
    """Black when |wi + wo|^2 <= 1e-6 or h_z < FLT_EPSILON, usable just above."""
    table = AnisoTable(rgb=np.ones(SHAPE + (3,), np.float32))
    eps = float(np.finfo(np.float32).eps)
    def pair(hz):  # a unit half vector with this z, wi = wo = h
        h = np.array([[np.sqrt(1 - hz * hz), 0.0, hz]])
        return h, h
    assert np.all(lookup(table, *pair(0.5 * eps)) == 0)
    assert np.all(lookup(table, *pair(2.0 * eps)) == 1)
    wi = np.array([[0.0, 1.0, 0.0]])
    wo = np.array([[0.0, -1.0, 4e-4]])  # |wi + wo|^2 = 1.6e-7
    assert np.all(lookup(table, wi, wo, "quadrilinear") == 0)


def test_centre_sampling_is_recorded_beside_the_file(tmp_path):
    from kescl.io.aniso import sidecar_path

    centre = tabulate_aniso(twill(), SHAPE, sampling=CENTRE)
    path = tmp_path / "c.bsdf"
    write_aniso_table(path, centre)
    assert sidecar_path(path).exists() and read_aniso(path).sampling == CENTRE
    write_aniso_table(path, tabulate_aniso(twill(), SHAPE))   # lower edges: the record goes
    assert not sidecar_path(path).exists() and read_aniso(path).sampling == LOWER_EDGE
    sidecar_path(path).write_text("{not json")
    with pytest.raises(KesclError, match="not a kescl sampling record"):
        read_aniso(path)


def test_lookup_returns_black_for_a_half_vector_below_the_surface():
    table = AnisoTable(rgb=np.ones(SHAPE + (3,), np.float32))
    wi = np.array([[0.0, 0.6, -0.8]])
    wo = np.array([[0.0, -0.6, -0.8]])
    assert np.all(lookup(table, wi, wo) == 0)


def test_read_back_is_exact(tmp_path):
    table = tabulate_aniso(twill(), SHAPE)
    write_aniso_table(tmp_path / "a.bsdf", table)
    back = read_aniso(tmp_path / "a.bsdf")
    assert back.shape == SHAPE and back.reciprocal
    np.testing.assert_array_equal(back.rgb, table.rgb)
    write_aniso_table(tmp_path / "b.bsdf", back)
    assert (tmp_path / "a.bsdf").read_bytes() == (tmp_path / "b.bsdf").read_bytes()


def test_writer_memory_stays_bounded(tmp_path):
    """The streaming writer never holds the table: traced peak far below the file size."""
    shape = (12, 360, 45, 90)
    model = example_model("kes")
    tabulate_aniso(model, (1, 4, 2, 2))  # build the program first (compiler allocations)
    tracemalloc.start()
    stats = write_aniso(tmp_path / "big.bsdf", model, shape, show_progress=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert (tmp_path / "big.bsdf").stat().st_size == stats["bytes"] > 200e6
    assert peak < stats["bytes"] / 8, f"peak {peak / 1e6:.0f} MB"


# --- refusals --------------------------------------------------------------------

def good_file(tmp_path):
    path = tmp_path / "good.bsdf"
    write_aniso_table(path, tabulate_aniso(example_model("kes"), (2, 4, 2, 4)))
    return path


def damaged(tmp_path, edit):
    raw = bytearray(good_file(tmp_path).read_bytes())
    raw = edit(raw)
    path = tmp_path / "bad.bsdf"
    path.write_bytes(bytes(raw))
    return path


@pytest.mark.parametrize("edit, words", [
    (lambda b: b[:12], "too short"),
    (lambda b: b[:-4], "truncated"),
    (lambda b: b + b"\0" * 12, "longer than its header says"),
    (lambda b: struct.pack("<5i", 2, 4, 0, 4, 1) + b[20:], "not all positive"),
    (lambda b: struct.pack("<5i", 2, 4, 2, 4, 7) + b[20:], "reciprocity flag is 7"),
    (lambda b: b[:HEADER_BYTES] + struct.pack("<f", float("nan")) + b[24:], "NaN or Inf"),
    (lambda b: b[:HEADER_BYTES] + struct.pack("<f", -0.5) + b[24:], "negative values"),
])
def test_malformed_files_are_refused_with_a_sentence(tmp_path, edit, words):
    path = damaged(tmp_path, edit)
    with pytest.raises(KesclError) as err:
        read_aniso(path)
    message = str(err.value)
    assert words in message and str(path) in message and message.endswith(".")


def test_a_merl_file_is_not_read_as_anisotropic(tmp_path):
    from kescl.io.merl import write_merl
    from kescl.tabulate import tabulate_iso

    path = tmp_path / "t.binary"
    write_merl(path, tabulate_iso(example_model("kes"), 2, shape=(4, 4, 8), show_progress=False),
               nonstandard_size=True)
    with pytest.raises(KesclError, match="not all positive|truncated|longer|of another format"):
        read_aniso(path)


def test_bad_shapes_are_refused():
    with pytest.raises(KesclError, match="four positive integers"):
        tabulate_aniso(example_model("kes"), (4, 4, 4))
    with pytest.raises(KesclError, match="even phi_d"):
        tabulate_aniso(example_model("kes"), (4, 4, 4, 5), reciprocal=False)


def test_bin_centres_follow_the_merl_theta_h_map():
    th, ph, td, pd = aniso_bin_centers(MOONRAY_SHAPE)
    mth, mtd, mpd = geo.merl_bin_centers()
    np.testing.assert_array_equal(th, mth)
    np.testing.assert_array_equal(td, mtd)
    np.testing.assert_allclose(pd, mpd, rtol=1e-15)
    np.testing.assert_allclose(np.degrees(ph[:2]), [0.5, 1.5])
