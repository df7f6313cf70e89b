"""One self-contained HTML page about a fitted fabric (`kescl report`).

The page holds the seed's figures (kescl.plots), the fit's provenance and its
error tables (model.provenance and kescl.fit.score_model against each
capture), and preview renders (kescl.render). Every image is embedded as a
data: URI and the style sheet is inline, so the file opens from disk in any
browser with no network, and can be mailed or archived as one file.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from kescl import __version__
from kescl.capture.file import utc_now
from kescl.fileio import atomic_write

PREVIEW_SIZE = 256
PREVIEW_SPP = 4
TURNTABLE_FRAMES = 4

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1100px; color: #1d1d1f; background: #fff; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
.meta { color: #555; font-size: 0.9em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f5; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.88em; }
.renders { display: flex; flex-wrap: wrap; gap: 1em; } .renders figure { margin: 0; }
pre { background: #f6f6f8; padding: 0.6em; overflow-x: auto; font-size: 0.8em; }
"""

FIGURE_CAPTIONS = {
    "specular.png": "Specular-plane BRDF against the deviation from the mirror direction for the four "
                    "orientations (seed Fig. 12).",
    "orientation.png": "Around the orientation circle at fixed deviations, before and after the four-leaf "
                       "correction (seed Figs. 17 and 24).",
    "hemisphere-weft.png": "Hemisphere, light from the weft (seed Figs. 13, 20-21).",
    "hemisphere-bias.png": "Hemisphere, light from the 45 degree bias (seed Figs. 14, 21).",
    "hemisphere-warp.png": "Hemisphere, light from the warp (seed Figs. 15, 20).",
    "plane.png": "In the plane of incidence at 30 and 45 degrees (seed Figs. 22-23).",
    "error-map.png": "log10(model / measured) over the outgoing hemisphere.",
}


def _png_uri(data: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _image_uri(rgb8: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb8).save(buf, format="PNG", optimize=True)
    return _png_uri(buf.getvalue())


def _esc(x) -> str:
    return html.escape(str(x))


def _num(v) -> str:
    if v is None:
        return "none"           # e.g. max_time_s: no time limit
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:.4g}" if isinstance(v, float) else _esc(v)


def _score_table(score: dict) -> str:
    head = ("<tr><th></th><th>samples</th><th>median rel. error</th><th>p90 rel. error</th>"
            "<th>RMS decades</th><th>rmse (1/sr)</th><th>log_rmse</th><th>rel_err</th></tr>")
    row = lambda name, e: (f"<tr><th>{_esc(name)}</th><td class=num>{e['samples']}</td>"
                           f"<td class=num>{e['median_rel_err']:.3g}</td><td class=num>{e['p90_rel_err']:.3g}</td>"
                           f"<td class=num>{e['rms_decades']:.3g}</td>"
                           f"<td class=num>{e['rmse']:.4g}</td><td class=num>{e['log_rmse']:.4g}</td>"
                           f"<td class=num>{e['rel_err']:.4g}</td></tr>")
    rows = [row("all", score)]
    rows += [row(f"ψ {k}°", e) for k, e in score.get("per_orientation", {}).items()]
    rows += [row(f"θi {k}°", e) for k, e in score.get("per_incidence", {}).items()]
    return f"<table>{head}{''.join(rows)}</table>"


def _value_html(v) -> str:
    """A provenance value: nested dicts as nested tables, lists of dicts as row tables, the rest inline."""
    if isinstance(v, dict):
        if not v:
            return "<i>none</i>"
        return "<table>" + "".join(f"<tr><th>{_esc(k)}</th><td>{_value_html(x)}</td></tr>"
                                   for k, x in v.items()) + "</table>"
    if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
        keys = list(dict.fromkeys(k for x in v for k in x))
        head = "".join(f"<th>{_esc(k)}</th>" for k in keys)
        body = "".join("<tr>" + "".join(f"<td>{_value_html(x.get(k, ''))}</td>" for k in keys) + "</tr>"
                       for x in v)
        return f"<table><tr>{head}</tr>{body}</table>"
    if isinstance(v, list):
        return _esc(", ".join(_num(x) for x in v)) if v else "<i>none</i>"
    return _num(v)


def _params_table(model) -> str:
    from kescl.info import parameter_rows

    rows = [f"<tr><th>{_esc(name)}</th><td>{_esc(text)}</td><td>{_esc(doc)}</td></tr>"
            for name, text, doc in parameter_rows(model)]
    return "<table><tr><th>parameter</th><th>value</th><th>meaning</th></tr>" + "".join(rows) + "</table>"


def _device(dev) -> str:
    """A capture's device record as a reader names it: maker, model and serial."""
    if not isinstance(dev, dict):
        return str(dev or "")
    return " ".join(str(dev[k]) if k != "serial" else f"serial {dev[k]}"
                    for k in ("maker", "model", "serial") if dev.get(k) is not None)


def _capture_table(captures, names) -> str:
    rows = []
    for cap, name in zip(captures, names):
        plan = cap.meta.get("plan")
        plan = plan.get("name") if isinstance(plan, dict) else plan
        rows.append(f"<tr><td>{_esc(name)}</td><td>{_esc(plan or '')}</td><td class=num>{cap.n}</td>"
                    f"<td>{_esc(_device(cap.meta.get('device')))}</td><td><code>{cap.content_hash()[:16]}…</code>"
                    f"</td></tr>")
    return ("<table><tr><th>capture</th><th>plan</th><th>samples</th><th>device</th>"
            "<th>samples sha256</th></tr>" + "".join(rows) + "</table>")


def _renders(model, size: int) -> list[tuple[str, str]]:
    """(caption, data URI) of the preview renders; one exposure for the turntable's tiles."""
    from kescl import render as R

    dye = R.SEED_DYE
    out = []
    for shape, tint, caption in (("sphere", None, "sphere"), ("swatch", None, "flat swatch"),
                                 ("drape", None, "drape: the weave follows the folds"),
                                 ("drape", dye, "drape dyed red (the seed's Fig. 25): tint "
                                  + " ".join(f"{c:g}" for c in dye))):
        res = R.render_layers(model, shape=shape, width=size, spp=PREVIEW_SPP, tint=tint)
        out.append((caption, _image_uri(R.tone_map(res.rgb, res.alpha, res.exposure))))
    results, psis = R.turntable(model, TURNTABLE_FRAMES, shape="sphere", width=size // 2, spp=PREVIEW_SPP)
    ev = results[0].exposure
    tiles = [R.tone_map(r.rgb, r.alpha, ev) for r in results]
    sheet = R.contact_sheet(tiles, [f"psi {math.degrees(p):.0f} deg" for p in psis], columns=TURNTABLE_FRAMES)
    out.append(("turntable over fabric orientation ψ", _image_uri(sheet)))
    return out


def stand_in_comparison(model, size: int = PREVIEW_SIZE // 2, fit=None) -> tuple[str, dict]:
    """Model and its analytic stand-in (the USD layer's standard_surface) side by side: (URI, metrics).

    Both are shaded on the same surface samples (kescl.render's host geometry)
    under one directional light with one exposure, each BRDF evaluated in float64:
    the model by its reference, the stand-in as MaterialX defines the network.
    """
    from kescl import render as R
    from kescl.materialx import standard_surface_brdf
    from kescl.standin import fit_surface

    fit = fit or fit_surface(model)
    tiles, labels = [], []
    for shape in ("sphere", "drape"):
        samples = R.surface_samples(shape, width=size, spp=1, fov=math.radians(R.DEFAULT_FOV_DEG))
        light = R.direction(*np.radians(R.DEFAULT_LIGHT_DEG[shape]))
        wi, wo = samples.local(light), samples.local_view()
        lit = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        images = []
        for brdf in (model.reference, lambda a, b: standard_surface_brdf(fit.inputs, a, b)):
            f = np.zeros((samples.n, 3))
            f[lit] = brdf(wi[lit], wo[lit]) * wi[lit, 2:3]
            images.append(samples.resolve(f))
        alpha = samples.coverage()
        ev = R.auto_exposure(images[0], alpha)
        tiles += [R.tone_map(img, alpha, ev) for img in images]
        labels += [f"{shape}: model", f"{shape}: stand-in"]
    return _image_uri(R.contact_sheet(tiles, labels, columns=4)), fit.metrics


def _stand_in_section(model) -> list[str]:
    uri, m = stand_in_comparison(model)
    return ["<h2>USD stand-in</h2>",
            "<p>The analytic MaterialX standard_surface that <code>kescl export-usd</code> writes for renderers "
            "without kescl's shader, beside the model, one light and one exposure per shape "
            "(formats/usd-material.md). Its error over the fit's direction set: median relative error "
            f"{m['median_rel']:.1%}, 90th percentile {m['p90_rel']:.1%}, RMS {m['rms_decades']:.3f} decades.</p>",
            f"<figure><img src='{uri}' alt='model and stand-in'><figcaption>model (left of each pair) and its "
            "stand-in (right)</figcaption></figure>"]


def write_report(capture, model, out_path, names=None, preview_size: int = PREVIEW_SIZE,
                 provenance: dict | None = None, figures_dir=None) -> Path:
    """Write the HTML report of ``model`` fitted to ``capture`` (a Capture or a list) to out_path.

    provenance: the fit's record (fit_model's second result); default: model.provenance, which
    load_model fills from the model file. figures_dir: keep the figures' PNG files there
    (default: drawn in a temporary folder, only embedded)."""
    from kescl.fit import score_model
    from kescl.plots import make_plots

    captures = list(capture) if isinstance(capture, (list, tuple)) else [capture]
    names = names or [c.meta.get("path") or f"capture {k + 1}" for k, c in enumerate(captures)]
    scores = [(n, score_model(model, c)) for n, c in zip(names, captures)]
    if len(captures) > 1:
        scores.append(("all captures together", score_model(model, captures)))
    skipped = []
    with tempfile.TemporaryDirectory() as tmp:
        drawn = make_plots(captures, model, figures_dir or tmp, skipped)
        figures = [(p.name, _png_uri(p.read_bytes())) for p in drawn]
    renders = _renders(model, preview_size)

    title = f"kescl report: {model.name} model of {', '.join(Path(str(n)).name for n in names)}"
    now = utc_now()
    parts = [f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>{_esc(title)}</title>",
             f"<style>{CSS}</style></head><body>",
             f"<h1>{_esc(title)}</h1>",
             f"<p class=meta>Written {now} by kescl {__version__}. Model: <b>{_esc(model.name)}</b>, "
             f"{_esc(model.summary)}. BRDF values in 1/sr, angles in degrees; fabric frame x = weft, "
             "y = warp, z = normal.</p>",
             "<h2>Preview renders</h2><div class=renders>"]
    parts += [f"<figure><img src='{uri}' alt='{_esc(cap)}'><figcaption>{_esc(cap)}</figcaption></figure>"
              for cap, uri in renders]
    parts += ["</div>", "<h2>Errors</h2>",
              "<p>The fitted model's error against each capture (kescl.fit.score_model; formats/losses.md): "
              "per orientation ψ (the half vector's azimuth mod 180, to the nearest of 0, 45, 90, 135) "
              "and per incidence θi. Median and 90th-percentile relative error |f − m| / m and RMS of "
              "log10(f / m) in decades count the (sample, channel) pairs measured above the floor "
              "given with each table; log_rmse is the square root of the fitting loss.</p>"]
    parts += [f"<h3>{_esc(n)}</h3><p class=meta>floor {s['floor']:.3g} 1/sr: {s['pairs_above_floor']} of "
              f"{3 * s['samples']} pairs above it</p>{_score_table(s)}" for n, s in scores]
    parts += _stand_in_section(model)
    parts += ["<h2>Figures</h2>"]
    parts += [f"<figure><img src='{uri}' alt='{_esc(name)}'><figcaption>{_esc(FIGURE_CAPTIONS.get(name, name))}"
              f"</figcaption></figure>" for name, uri in figures]
    if skipped:
        parts += ["<p>Not drawn:</p><ul>"] + [f"<li>{_esc(n)}: {_esc(w)}</li>" for n, w in skipped] + ["</ul>"]
    parts += ["<h2>Captures</h2>", _capture_table(captures, names),
              "<h2>Model parameters</h2>", _params_table(model),
              "<h2>Provenance</h2>", _value_html(provenance or getattr(model, "provenance", {}) or {}),
              "<details><summary>Model file (JSON)</summary><pre>",
              _esc(json.dumps(model.to_dict(), indent=1)), "</pre></details>",
              "</body></html>\n"]
    with atomic_write(out_path, "w") as fh:
        fh.write("\n".join(parts))
    return Path(out_path)
