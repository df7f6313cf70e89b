"""Viewing commands: render, plot, report."""

from __future__ import annotations

import math
from pathlib import Path

import click

from kescl.cli.base import force_option, main
from kescl.errors import KesclError
from kescl.render import (DEFAULT_ENV_LIGHTS, DEFAULT_FOV_DEG, DEFAULT_LIGHT_DEG, DEFAULT_VIEW_DEG,
                          MAX_FOV_DEG, SHAPES)


def _direction(angles, what: str):
    from kescl.render import direction

    theta, phi = angles
    if not 0.0 <= theta <= 180.0:
        raise KesclError(f"--{what} theta = {theta:g} degrees must lie in [0, 180] (from the world zenith).")
    return direction(math.radians(theta), math.radians(phi))


@main.command()
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="PNG to write (tone-mapped sRGB); with --turntable, a contact sheet.")
@click.option("--shape", type=click.Choice(SHAPES), default="sphere", show_default=True,
              help="A sphere, a flat swatch, or a draped cloth whose weave follows its folds.")
@click.option("--width", type=click.IntRange(1, 8192), default=512, show_default=True, help="Pixels.")
@click.option("--height", type=click.IntRange(1, 8192), default=None, help="Pixels [default: the width].")
@click.option("--light", nargs=2, type=float, default=None, metavar="THETA PHI",
              help="Light direction in degrees (theta from the world zenith, phi from +x toward +y; the "
                   "swatch's weft is +x) [default: "
                   + ", ".join(f"{k} {t:g} {p:g}" for k, (t, p) in DEFAULT_LIGHT_DEG.items()) + "].")
@click.option("--light-rgb", nargs=3, type=click.FloatRange(min=0), default=(1.0, 1.0, 1.0),
              show_default=True, metavar="R G B",
              help="The light's irradiance at normal incidence (0 0 0: environment only).")
@click.option("--camera", nargs=2, type=float, default=DEFAULT_VIEW_DEG, show_default=True, metavar="THETA PHI",
              help="Camera direction from the object, degrees, as --light.")
@click.option("--fov", type=click.FloatRange(0, MAX_FOV_DEG), default=DEFAULT_FOV_DEG, show_default=True,
              help="Vertical field of view in degrees; 0 for an orthographic camera.")
@click.option("--orientation", type=float, default=0.0, show_default=True,
              help="Fabric orientation: the weft's angle in degrees from the shape's weft direction.")
@click.option("--tint", nargs=3, type=click.FloatRange(0, 1), default=None, metavar="R G B",
              help="Dye: adds a Lambertian term of this albedo (the seed's black fabric, dyed).")
@click.option("--spp", type=click.IntRange(1, 256), default=4, show_default=True,
              help="Samples per pixel (anti-aliasing).")
@click.option("--env", type=click.Path(dir_okay=False), default=None,
              help="Environment map: a lat-long EXR, row 0 at the zenith, phi = 0 at the left edge.")
@click.option("--env-lights", type=click.IntRange(1, 4096), default=DEFAULT_ENV_LIGHTS, show_default=True,
              help="Directional lights the environment map becomes (median cut).")
@click.option("--env-scale", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Multiplies the environment's radiance.")
@click.option("--exposure", type=float, default=None,
              help="Exposure in stops [default: auto, keyed on the light: a white card facing it reads white, a dye as its colour; a surface brighter than that card is exposed down].")
@click.option("--exr", "exr_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the linear radiance (and coverage as A) to this EXR.")
@click.option("--turntable", type=click.IntRange(1, 72), default=None, metavar="N",
              help="Render N fabric orientations over 0..180 degrees into a contact sheet.")
@click.option("--frames", is_flag=True, help="With --turntable: also write each frame (OUTPUT-NNN.png).")
@click.option("--precision", type=click.Choice(["float32", "float64"]), default="float32", show_default=True)
@force_option
def render(source, output, shape, width, height, light, light_rgb, camera, fov, orientation, tint, spp,
           env, env_lights, env_scale, exposure, exr_path, turntable, frames, precision, force):
    """Render a model (.json) or a table (MERL .binary, anisotropic, .exr) on a sphere, swatch or drape.

    Direct lighting by one directional light and, optionally, an environment
    map, shaded by OpenCL with the model's own kernel or the table's lookup,
    so a table can be checked by eye against its model (render both with the
    same --exposure).

    \b
    Examples:
      kescl render satin.json -o preview.png
      kescl render satin.binary -o table.png --exposure 2
      kescl render satin.json -o drape.png --shape drape --tint 0.6 0.05 0.08
      kescl render satin.json -o turn.png --turntable 8 --width 160
    """
    from kescl import render as R
    from kescl.fileio import check_outputs, commit_together

    if exr_path and turntable is not None:
        raise KesclError("--exr writes one image; leave it out with --turntable.")
    stem = Path(output)
    frame_paths = [stem.with_name(f"{stem.stem}-{k:03d}.png") for k in range(turntable or 0)] if frames else []
    check_outputs([output, exr_path, *frame_paths], [source, env], force=force)
    if Path(output).suffix.lower() != ".png":  # the container always matches the name
        raise KesclError(f"{output}: render writes PNG images, so the name must end in .png, not "
                         f"'{Path(output).suffix}'; for linear radiance add --exr NAME.exr.")
    if exr_path and Path(exr_path).suffix.lower() != ".exr":
        raise KesclError(f"{exr_path}: --exr writes an OpenEXR image, so the name must end in .exr.")
    scene = dict(shape=shape, width=width, height=height, view_dir=_direction(camera, "camera"),
                 light_dir=None if light is None else _direction(light, "light"), fov=math.radians(fov),
                 spp=spp, light_rgb=light_rgb, env=env, env_lights=env_lights, env_scale=env_scale,
                 tint=tint, precision=precision)
    src = R.load_source(source)
    note = f"kescl render {Path(source).name}: {shape}, {src.name}"
    if turntable is None:
        res = R.render_layers(src, orientation=math.radians(orientation), **scene)
        ev = res.exposure if exposure is None else exposure
        with commit_together():               # the PNG and the EXR appear together or not at all
            R.save_png(res.rgb, output, res.alpha, ev, note=note)
            if exr_path:
                R.save_exr(res.rgb, exr_path, res.alpha)
        click.echo(f"wrote {output} ({res.rgb.shape[1]} x {res.rgb.shape[0]}, {shape}, {src.name}, "
                   f"exposure {ev:+.2f} EV, {res.seconds:.2f} s)" + (f" and {exr_path}" if exr_path else ""))
        return
    results, psis = R.turntable(src, turntable, **scene)
    first = results[0]
    ev = first.exposure if exposure is None else exposure  # one exposure for all
    tiles = [R.tone_map(r.rgb, r.alpha, ev) for r in results]
    labels = [f"psi {math.degrees(p):.1f} deg" for p in psis]
    with commit_together():
        R.save_png(R.contact_sheet(tiles, labels), output, note=note + ", turntable")
        for path, tile, label in zip(frame_paths, tiles, labels):
            R.save_png(tile, path, note=f"{note}, {label}")
    click.echo(f"wrote {output} ({turntable} orientations, {shape}, {src.name}, exposure {ev:+.2f} EV, "
               f"{sum(r.seconds for r in results):.2f} s)")


def _captures_and_model(files):
    """Split FILES into captures (read) and at most one model file (.json)."""
    from kescl.capture import read_capture
    from kescl.models import load_model

    models = [f for f in files if Path(f).suffix.lower() == ".json"]
    if len(models) > 1:
        raise KesclError(f"give at most one model file, got {len(models)}: {', '.join(models)}.")
    captures = []
    for f in files:
        if f not in models:
            cap = read_capture(f)
            cap.meta.setdefault("path", f)
            captures.append(cap)
    if not captures:
        raise KesclError("give at least one capture file (NAME.capture) before the model file.")
    return captures, (load_model(models[0]) if models else None)


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for the PNG figures (created if missing).")
@force_option
def plot(files, out_dir, force):
    """Draw the seed paper's figures for CAPTURE... [MODEL.json] into a folder.

    Figures follow the seed's: the specular plane against deviation for the
    four orientations (Fig. 12), the orientation circle before and after the
    four-leaf correction (Figs. 17, 24), the hemisphere for light from the
    weft, bias and warp (Figs. 13-15, 20-21), the plane of incidence
    (Figs. 22-23) and an error map. Each is drawn when the captures hold the
    samples it needs (a specular and a full capture together give all).

    \b
    Example:
      kescl plot satin.capture satin-full.capture satin.json -o figures/
    """
    from kescl.fileio import check_outputs, commit_together
    from kescl.plots import FIGURES, make_plots

    check_outputs([Path(out_dir) / name for name in FIGURES], files, force=force)
    captures, model = _captures_and_model(files)
    skipped = []
    with commit_together():
        written = make_plots(captures, model, out_dir, skipped)
    for p in written:
        click.echo(f"wrote {p}")
    for name, why in skipped:
        click.echo(f"skipped {name}: {why}")


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="HTML file to write (self-contained: images embedded, no network needed).")
@click.option("--preview-size", type=click.IntRange(32, 1024), default=256, show_default=True,
              help="Pixels across each preview render.")
@force_option
def report(files, output, preview_size, force):
    """Write one HTML page about CAPTURE... MODEL.json: figures, errors, provenance, previews.

    \b
    Example:
      kescl report satin.capture satin-full.capture satin.json -o satin.html
    """
    from kescl.fileio import check_outputs
    from kescl.report import write_report

    check_outputs([output], files, force=force)
    captures, model = _captures_and_model(files)
    if model is None:
        raise KesclError("a report needs the fitted model file (MODEL.json) after the captures.")
    write_report(captures, model, output, names=[c.meta["path"] for c in captures], preview_size=preview_size)
    click.echo(f"wrote {output} ({Path(output).stat().st_size / 1e6:.1f} MB)")
