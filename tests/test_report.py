"""`kescl report`: one self-contained HTML page, checked in a real headless browser.

The browser is Debian's chromium (apt package ``chromium``). It loads the page
from disk with every host name unresolvable, so the page can only show what
it carries itself, and screenshots it; the screenshot must show the page's
images, not a blank or broken page. Without chromium the test fails with the
install command: it never skips.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from test_plots import full_capture, seed_model, specular_capture  # noqa: F401  (fixtures)

pytest.importorskip("pyopencl")

BROWSERS = ("chromium", "chromium-browser")
WINDOW = (1200, 2200)


def browser() -> str:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("no headless browser: the report test needs Debian's chromium "
                "(apt-get install -y chromium) on PATH")


def screenshot(page, out) -> np.ndarray:
    from PIL import Image

    cmd = [browser(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--host-resolver-rules=MAP * ~NOTFOUND",       # no network: the page must carry everything
           f"--window-size={WINDOW[0]},{WINDOW[1]}", f"--screenshot={out}", page.resolve().as_uri()]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.exists(), f"chromium wrote no screenshot (exit {res.returncode}): {res.stderr[-2000:]}"
    with Image.open(out) as im:
        return np.asarray(im.convert("RGB"))


def check_page(path, model, score_rmse):
    text = path.read_text()
    sources = re.findall(r"""src=['"]([^'"]*)['"]""", text)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)
    assert not re.search(r"""(?:src|href)=['"]?(?:https?:|//)""", text), "the page refers to the network"
    assert "<link" not in text and "<script" not in text
    assert f"{score_rmse:.4g}" in text                  # the error table holds score_model's numbers
    assert model.name in text


def ink(img) -> float:
    """Share of pixels that are not page white."""
    return float(np.any(img < 235, axis=2).mean())


def render_backdrop(img) -> int:
    """Pixels of the preview renders' backdrop colour (text edges have it too, but few)."""
    from kescl.render import tone_map

    backdrop = tone_map(np.zeros((1, 1, 3)), alpha=np.zeros((1, 1)))[0, 0].astype(int)
    return int(np.all(np.abs(img.astype(int) - backdrop) <= 2, axis=2).sum())


def check_screenshot(page, tmp_path):
    """The page shows, and its embedded images decoded: the renders' backdrop is on screen, and
    it is not when the same page has every image source emptied (broken images, alt text)."""
    img = screenshot(page, tmp_path / "shot.png")
    assert img.shape[:2] == (WINDOW[1], WINDOW[0])
    assert ink(img) > 0.03, "the page screenshot is (nearly) blank"
    assert (np.ptp(img.astype(int), axis=2) > 80).sum() > 2000, "no coloured figure ink"
    control = tmp_path / "control.html"
    control.write_text(re.sub(r"src='data:[^']*'", "src=''", page.read_text()))
    shown, bare = render_backdrop(img), render_backdrop(screenshot(control, tmp_path / "control.png"))
    assert shown > 5000 and shown > 8 * bare, f"the preview renders did not appear ({shown} vs {bare})"


def test_report_is_self_contained_and_renders_in_a_headless_browser(tmp_path, specular_capture, seed_model):
    from kescl.fit import score_model
    from kescl.report import write_report

    page = write_report(specular_capture, seed_model, tmp_path / "report.html", preview_size=96)
    check_page(page, seed_model, score_model(seed_model, specular_capture)["rmse"])
    text = page.read_text()
    assert "KES curves of the specular capture" in text          # the provenance
    assert text.count("<img") == 5 + 2 + 1                        # 5 renders, 2 figures, the USD stand-in
    assert "hemisphere-weft.png" in text                          # named among those not drawn
    check_screenshot(page, tmp_path)


def test_report_shows_values_as_words_not_python_reprs(tmp_path, specular_capture, seed_model):
    """No 'None', 'True' or dict repr on the page: a missing limit reads 'none', a device its name."""
    from kescl.report import write_report

    specular_capture.meta["device"] = {"maker": "Murakami", "model": "OGM-3", "serial": "7", "protocol": 1}
    prov = {"fit": {"max_time_s": None, "free": True, "optimizer": {"name": "LN_BOBYQA"}}}
    text = write_report(specular_capture, seed_model, tmp_path / "r.html", preview_size=32,
                        provenance=prov).read_text()
    page = re.sub(r"<pre>.*?</pre>", "", text, flags=re.S)      # the model file's JSON aside
    assert "Murakami OGM-3 serial 7" in page and "{'" not in page
    assert not re.search(r">(None|True|False)<", page)
    assert "<th>max_time_s</th><td>none</td>" in page and "<th>free</th><td>yes</td>" in page


def test_cli_report(tmp_path, specular_capture):
    from click.testing import CliRunner

    from kescl.cli import main
    from kescl.models import save_model
    from kescl.presets import example_model

    save_model(tmp_path / "m.json", example_model("ggx-aniso"))
    out = tmp_path / "r.html"
    res = CliRunner().invoke(main, ["report", specular_capture.meta["path"], str(tmp_path / "m.json"), "-o",
                                    str(out), "--preview-size", "48"])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000
    res = CliRunner().invoke(main, ["report", specular_capture.meta["path"], "-o", str(tmp_path / "r2.html")])
    assert res.exit_code == 1 and "needs the fitted model" in res.output


@pytest.mark.slow
def test_capture_fit_plot_report_end_to_end(tmp_path):
    """The whole path on the virtual OGM: specular and reduced full captures, a seed-mode fit, every
    figure, the report, the browser."""
    from kescl.capture import capture_sim
    from kescl.fit import fit_model, score_model
    from kescl.plots import make_plots
    from kescl.report import write_report

    caps = []
    for plan, reduced in (("specular", False), ("full", True)):
        path = tmp_path / f"{plan}.capture"
        cap = capture_sim(plan, path, seed=0, reduced=reduced)
        cap.meta["path"] = str(path)
        caps.append(cap)
    model, provenance = fit_model(caps, "kes", progress=False, names=[c.meta["path"] for c in caps])
    skipped = []
    assert len(make_plots(caps, model, tmp_path / "figs", skipped)) == 7 and not skipped
    page = write_report(caps, model, tmp_path / "report.html", provenance=provenance)
    check_page(page, model, score_model(model, caps[0])["rmse"])
    assert provenance["fit"]["optimizer"]["name"] in page.read_text()
    check_screenshot(page, tmp_path)
