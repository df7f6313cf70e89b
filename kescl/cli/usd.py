"""USD commands: export-usd, bake."""

from __future__ import annotations

import click

from kescl.cli.base import force_option, main
from kescl.cli.tables import apply_grazing_cap, grazing_cap_option


@main.command("export-usd")
@click.argument("model_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="USD layer to write (.usda, .usd or .usdc), or a .usdz package holding the layer, "
                   "the model file and the tables.")
@click.option("--tint", nargs=3, type=float, default=None, metavar="R G B",
              help="Recolour the diffuse term (linear RGB in [0, 1]), as the seed dyes its black fabric red.")
@click.option("--tables", default="merl,exr", show_default=True,
              help="Tables to make beside the layer and reference: comma-separated merl, exr, aniso, "
                   "exr-aniso; 'none' for none (a .usdz holds exr, exr-aniso; default exr).")
@click.option("--aniso-shape", default=None,
              help="Resolution N_TH,N_PH,N_TD,N_PD of an aniso table (default MoonRay's 90,360,90,180).")
@click.option("--name", default=None, help="Material name (default: the model file's name).")
@grazing_cap_option
@force_option
def export_usd(model_file, output, tint, tables, aniso_shape, name, grazing_cap, force):
    """Write a UsdShade Material for MODEL_FILE (formats/usd-material.md).

    MaterialX standard_surface (and OpenPBR Surface by variant) with anisotropic
    GGX fitted to the model, a UsdPreviewSurface fallback, and kescl's own
    shader carrying the model and its tables by relative paths.
    """
    from pathlib import Path

    from kescl.fileio import check_outputs, commit_together
    from kescl.io.dispatch import parse_shape
    from kescl.models import load_model
    from kescl.usd import export_material, table_paths, write_tables

    out = Path(output)
    package = out.suffix.lower() == ".usdz"     # the tables go inside it, not beside
    if package and click.get_current_context().get_parameter_source("tables").name == "DEFAULT":
        tables = "exr"                          # the default kinds a package can hold
    kinds = tuple(k.strip() for k in tables.split(",") if k.strip() and k.strip() != "none")
    planned = {} if package else table_paths(out.resolve().parent, out.stem, kinds)
    check_outputs([out, *planned.values()], [model_file], force=force)
    model = apply_grazing_cap(load_model(model_file), grazing_cap, model_file)
    from kescl.standin import fit_surface
    from kescl.usd import export_usdz

    fit = fit_surface(model)
    shape = parse_shape(aniso_shape, 4, "an anisotropic table")
    if package:
        export_usdz(model, out, kinds, tint, model_path=model_file, name=name, fit=fit,
                    aniso_shape=shape, show_progress=True)
        # USD's notation for a file inside a package
        paths = {k: f"{out}[{p.name}]" for k, p in table_paths(Path("."), out.stem, kinds).items()}
    else:
        with commit_together():                 # the layer and its tables appear together or not at all
            paths = write_tables(model, out.resolve().parent, out.stem, kinds, aniso_shape=shape,
                                 show_progress=True)
            export_material(model, out, paths, tint, model_path=model_file, name=name, fit=fit)
    if fit.warning():
        click.echo(f"kescl: warning: {fit.warning()}", err=True)
    m = fit.metrics
    click.echo(f"stand-in (standard_surface, lobes {', '.join(['specular', *fit.lobes])}): median relative "
               f"error {m['median_rel']:.1%}, p90 {m['p90_rel']:.1%}, RMS {m['rms_decades']:.3f} decades")
    made = ", ".join(str(p) for p in paths.values())
    click.echo(f"wrote {out} (material for model '{model.name}'" + (f"; tables {made})" if made else ")"))


@main.command()
@click.argument("scene", type=click.Path(dir_okay=False))
@click.option("--out-dir", default=None, type=click.Path(file_okay=False),
              help="Where the materials' files go (default: SCENE's name + .kescl beside it).")
@click.option("--purpose", default="full", show_default=True, type=click.Choice(["full", "preview", "allPurpose"]),
              help="Material purpose of the bindings to follow; falls back to allPurpose bindings as "
                   "USD's ComputeBoundMaterial does.")
@click.option("--include-purpose", "include_purposes", multiple=True, type=click.Choice(["guide", "proxy"]),
              help="Also bake materials of geometry with this render purpose (default: only default and render).")
@click.option("--allow-outside", is_flag=True,
              help="Read model files outside the scene's folder tree (refused by default).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler for the per-material work (e.g. tcp://host:8786); default: in this "
                   "process for a few materials, an embedded LocalCluster for many.")
@click.option("--workers", default=None, type=click.IntRange(min=1),
              help="Worker processes of the embedded LocalCluster (default: Dask's choice).")
@grazing_cap_option
def bake(scene, out_dir, purpose, include_purposes, allow_outside, scheduler, workers, grazing_cap):
    """Make tables and shader inputs for the kescl materials SCENE renders.

    Writes SCENE.baked.usda, which sublayers SCENE and fills the materials in;
    a rerun remakes only materials whose model file or options changed. Every
    material is listed: made, up to date, failed or skipped, with the reason.
    --grazing-cap applies to the materials whose model has the cap (kes); the
    others are baked as they are.
    """
    import sys

    from kescl.bake import bake as bake_scene

    report = bake_scene(scene, out_dir, show_progress=True, purpose=purpose,
                        include_purposes=include_purposes, allow_outside=allow_outside,
                        scheduler=scheduler, workers=workers, grazing_cap=grazing_cap)
    for line in report.lines():
        click.echo(line)
    if report.failed:
        names = ", ".join(m for m, _ in report.failed)
        rest = "the others are in the baked layer" if report.layer else "nothing was written"
        click.echo(f"kescl: error: {scene}: {len(report.failed)} material(s) failed to bake ({names}, "
                   f"listed above); {rest}.", err=True)
        sys.exit(1)


@main.command("usd-plugin-path")
@click.option("--env", "as_env", is_flag=True,
              help="Print the environment settings (sh syntax) that make any USD process find the shader.")
def usd_plugin_path(as_env):
    """Print the folder of kescl's USD plugin (plugInfo.json + the kescl_fabric shader definition).

    Point PXR_PLUGINPATH_NAME and Sdr's filesystem discovery at it
    (formats/usd-material.md) and validators and renderer plugins find kescl_fabric
    without importing kescl.
    """
    from kescl.usdplugin import plugin_environment, plugin_path

    if not as_env:
        click.echo(str(plugin_path()))
        return
    for name, value in plugin_environment().items():
        extra = f"${{{name}:+:${name}}}"   # keep what was there (all three are ':'-separated)
        click.echo(f"export {name}=\"{value}{extra}\"")
