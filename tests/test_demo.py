"""`kescl demo`: the main job end to end, as the README's first command runs it."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from kescl.capture import read_capture
from kescl.io.aniso import read_aniso
from kescl.io.exr import read_exr_table
from kescl.io.merl import read_merl
from kescl.models import load_model


def test_demo_writes_every_output(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "kescl", "demo", str(out)], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "demo done" in p.stdout
    assert read_capture(out / "satin-specular.capture").n == 116
    assert read_capture(out / "satin-full.capture").n == 5392
    model = load_model(out / "satin-kes.json")
    assert model.name == "kes" and model.provenance["fit"]["mode"] == "seed"
    merl = read_merl(out / "satin-kes.binary")
    assert merl.valid.sum() == 1_114_044  # cells any part of which is above the horizon and np.all(np.isfinite(merl.rgb))
    exr = read_exr_table(out / "satin-kes.exr")
    np.testing.assert_allclose(exr.rgb, merl.rgb.astype(np.float32), rtol=0, atol=0)
    aniso = read_aniso(out / "satin-kes.bsdf")
    assert aniso.rgb.shape[:4] == (18, 36, 18, 36)
    # the README's 53 MB (the EXR table compresses less since the fit keeps the diffuse: 3.0 -> 7.9 MB)
    assert sum(f.stat().st_size for f in out.rglob("*")) < 55e6
    from pxr import Usd, UsdShade
    stage = Usd.Stage.Open(str(out / "satin.usda"))
    assert stage.GetDefaultPrim() and any(UsdShade.Material(p) for p in stage.Traverse())
    for name in ("preview-sphere.png", "preview-drape.png", "figures/specular.png"):
        assert (out / name).stat().st_size > 5000
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 5 and "http" not in html.split("<body", 1)[1][:200]
    # every file the demo says it wrote exists
    printed = [line.strip() for line in p.stdout.splitlines() if line.strip().startswith(str(out))]
    assert len(printed) >= 10 and all(Path(f).exists() for f in printed)
    assert json.loads((out / "satin-kes.json").read_text())["format"] == "kescl-model"
    # what goes to a renderer is energy-conserving; the fitted paper form is not
    from kescl.energy import energy
    from kescl.render import MerlTableBRDF
    assert energy(model).max_albedo > 1
    render = load_model(out / "satin-kes-render.json")
    assert render.provenance["grazing_cap"] == render.params["cos_floor"] > model.params["cos_floor"]
    assert energy(render).max_albedo <= 1.0
    assert energy(MerlTableBRDF(merl)).max_albedo <= 1.0 + 1e-2  # the table itself, nearest-bin lookup
    assert "albedo reaches" not in p.stderr
