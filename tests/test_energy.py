"""Energy of a model and its tables: `kescl info` reports albedo and peak, tabulate /
export-usd / bake warn in one line when the albedo exceeds 1, --grazing-cap makes the
paper form renderable and records itself (kescl/energy.py, formats/model.md "Energy")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kescl import geometry as geo
from kescl.cli import main
from kescl.energy import albedo_warning, directional_albedo, energy, renderable
from kescl.models import load_model

EXAMPLES = Path(__file__).parent.parent / "examples"
PRESETS = sorted(p.name for p in EXAMPLES.glob("*.json"))


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("name", PRESETS)
def test_info_reports_albedo_and_peak(name):
    res = run("info", EXAMPLES / name)
    assert res.exit_code == 0, res.output
    e = energy(load_model(EXAMPLES / name))
    assert f"directional albedo: max {e.max_albedo:.4g}" in res.output
    assert f"peak value {e.peak:.4g} 1/sr" in res.output


@pytest.mark.parametrize("name", ["kes-microfacet-satin.json", "ggx-aniso.json"])
def test_the_half_vector_rule_agrees_with_a_direct_quadrature(name):
    """directional_albedo integrates over h; models_common.directional_albedo by the midpoint
    rule over wo (a different rule, fine enough for these smooth lobes)."""
    from models_common import directional_albedo as over_wo

    model = load_model(EXAMPLES / name)
    for t in (0.0, 30.0, 60.0):
        got = directional_albedo(model, geo.sph_to_vec(np.radians(t), 0.3))
        np.testing.assert_allclose(got, over_wo(model, np.radians(t), 0.3, 512, 1024), rtol=2e-3)


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_above_one_warns_and_no_other(name, tmp_path):
    model = load_model(EXAMPLES / name)
    over = energy(model).max_albedo > 1.0
    res = run("tabulate", EXAMPLES / name, "-o", tmp_path / "t.binary", "--shape", "8,8,16", "--azimuths", 2,
              "--non-standard-size")
    assert res.exit_code == 0, res.output
    warned = [line for line in res.output.splitlines() if "albedo reaches" in line]
    assert len(warned) == (1 if over else 0), res.output
    assert (albedo_warning(model, name) is not None) == over
    if over and model.name == "kes":
        assert "--grazing-cap auto" in warned[0]


def test_grazing_cap_makes_the_paper_form_renderable_and_is_recorded(tmp_path):
    src = EXAMPLES / "kes-satin.json"
    res = run("tabulate", src, "-o", tmp_path / "t.exr", "--shape", "8,8,16", "--azimuths", 2,
              "--grazing-cap", "auto")
    assert res.exit_code == 0, res.output
    assert "albedo reaches" not in res.output and "grazing cap cos_floor" in res.output
    from kescl.io.exr import read_exr_header
    header = read_exr_header(tmp_path / "t.exr")
    capped, note = renderable(load_model(src), "auto")
    assert header["kescl:grazingCap"] == pytest.approx(note["grazing_cap"])
    assert energy(capped).max_albedo <= 1.0
    assert capped.provenance["grazing_cap"] == capped.params["cos_floor"] > 1e-4
    # a number is used as it is; a model without the cap is refused in one sentence
    fixed, _ = renderable(load_model(src), 0.5)
    assert fixed.params["cos_floor"] == 0.5
    res = run("tabulate", EXAMPLES / "ggx-aniso.json", "-o", tmp_path / "g.binary", "--grazing-cap", "auto")
    assert res.exit_code != 0 and "applies to the kes model" in res.output and "Traceback" not in res.output


def test_export_usd_and_bake_warn(tmp_path):
    res = run("export-usd", EXAMPLES / "kes-satin.json", "-o", tmp_path / "m.usda", "--tables", "none")
    assert res.exit_code == 0, res.output
    assert sum("albedo reaches" in line for line in res.output.splitlines()) == 1
    pytest.importorskip("pxr")
    from test_bake import small_scene

    small_scene(tmp_path)
    res = run("bake", tmp_path / "scene.usda")
    assert res.exit_code == 0, res.output
    warned = [line for line in res.output.splitlines() if "albedo reaches" in line]
    assert warned and all("cos_floor" in line for line in warned)
