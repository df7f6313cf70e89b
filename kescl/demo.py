"""`kescl demo OUTDIR`: the main job end to end on the built-in virtual OGM.

The seed's method, in the order a user would run it: a specular capture
(Step 1, 116 samples) and a reduced full capture (Step 2, for the
correction), the seed-mode fit (Steps 3-5), a score against the full
capture, then every output kescl makes: the MERL table, a small anisotropic
table, EXR tables, the USD material, preview renders and the
report. Each step is one library call, the same ones the CLI commands make.
"""

from __future__ import annotations

import time
from pathlib import Path

import click

FABRIC = "satin"
# A small anisotropic table: 18 theta_h x 36 phi_h x 18 theta_d x 36 phi_d (5-degree theta and
# 10-degree phi bins, 5 MB). MoonRay's default resolution is 6.3 GB; `kescl tabulate --format
# aniso` writes it.
ANISO_SHAPE = (18, 36, 18, 36)


def _step(n: int, total: int, text: str) -> None:
    click.echo(f"[{n}/{total}] {text}")


def run_demo(out_dir: str | Path, seed: int = 0) -> list[Path]:
    """Capture, fit, tabulate, export and report into ``out_dir``; returns the files written."""
    from kescl.capture import capture_sim
    from kescl.energy import for_renderer
    from kescl.fit import fit_model, score_model
    from kescl.models import save_model
    from kescl.render import SEED_DYE, render_layers, save_png
    from kescl.report import write_report
    from kescl.usd import export_material, write_tables

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    total = 8
    t0 = time.perf_counter()
    written: list[Path] = []

    _step(1, total, "specular capture on the virtual OGM (seed Step 1: 4 orientations x 29 poses)")
    spec_path = out / f"{FABRIC}-specular.capture"
    spec = capture_sim("specular", spec_path, seed=seed, fabric=FABRIC)
    written.append(spec_path)

    _step(2, total, "reduced full capture (seed Step 2, for the four-leaf correction)")
    full_path = out / f"{FABRIC}-full.capture"
    full = capture_sim("full", full_path, seed=seed + 1, fabric=FABRIC, reduced=True)
    written.append(full_path)

    _step(3, total, "seed-mode fit of the extended-KES model (curves from the specular capture, "
                    "diffuse and the four-leaf correction with nlopt on both captures)")
    # rho_s = 1 keeps the measured curves exact on the specular plane (Step 3's
    # promise); left free, the fit raises it to ~1.4 to make up off the plane for
    # the paper form's missing Fresnel term, and the plane's fit is lost
    # (specular-capture log-RMSE 0.0004 -> 0.026, full 0.031 -> 0.029: BENCHMARKS.md).
    model, provenance = fit_model([spec, full], "kes", mode="seed", seed=seed,
                                  names=[spec_path.name, full_path.name], fix={"specular": 1.0})
    model_path = out / f"{FABRIC}-kes.json"
    save_model(model_path, model, provenance)
    model.provenance = provenance
    written.append(model_path)

    for name, cap in ((spec_path.name, spec), (full_path.name, full)):
        score = score_model(model, cap)
        click.echo(f"      error on {name} (a training capture): median {100 * score['median_rel_err']:.1f} %, "
                   f"90th percentile {100 * score['p90_rel_err']:.1f} %, RMS {score['rms_decades']:.3f} decades "
                   f"(values above {score['floor']:.2g} 1/sr)")

    # The paper form's 1/(cos i cos o) gains energy at grazing (albedo >> 1): what
    # goes to a renderer (tables, USD, previews) is its renderable variant, the
    # grazing cap (kescl/energy.py); the fitted paper form stays for the figures.
    render_model, lines = for_renderer(model, "auto", model_path.name)
    for line in lines:
        click.echo(f"      {line}")
    render_path = out / f"{FABRIC}-kes-render.json"
    save_model(render_path, render_model, render_model.provenance)
    written.append(render_path)

    _step(4, total, "MERL, EXR and a small (5 MB) anisotropic table of the renderable model (OpenCL)")
    fitted, model = model, render_model  # steps 4-6 use the renderable model
    tables = write_tables(model, out, f"{FABRIC}-kes", kinds=("merl", "exr", "aniso"),
                          aniso_shape=ANISO_SHAPE, show_progress=True)
    written += [Path(p) for p in tables.values()]

    _step(5, total, "USD material (MaterialX standard_surface, OpenPBR, UsdPreviewSurface, kescl shader)")
    usd_path = export_material(model, out / f"{FABRIC}.usda", tables=tables, tint=SEED_DYE,
                               model_path=render_path)
    written.append(Path(usd_path))

    _step(6, total, "preview renders")
    for shape in ("sphere", "drape"):
        png = out / f"preview-{shape}.png"
        res = render_layers(model, shape=shape, width=384, tint=SEED_DYE)
        save_png(res.rgb, png, res.alpha, res.exposure)  # grey backdrop, exposure keyed on the light
        written.append(png)

    model = fitted  # the fitted paper form again
    _step(7, total, "the seed's figures and the report")
    figures = out / "figures"
    report = write_report([spec, full], model, out / "report.html",
                          names=[spec_path.name, full_path.name], figures_dir=figures)
    written += sorted(figures.glob("*.png")) + [Path(report)]

    _step(8, total, f"done in {time.perf_counter() - t0:.0f} s; wrote:")
    for p in written:
        click.echo(f"      {p}")
    return written
