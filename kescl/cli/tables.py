"""Table commands: tabulate, convert, info, eval, bench, demo."""

from __future__ import annotations

import json
import sys

import click
import numpy as np

from kescl.cli.base import main
from kescl.errors import KesclError
from kescl.tabulate import DEFAULT_AZIMUTHS


def exr_options(command):
    """--pixel-type and --compression, shared by the commands that write EXR tables."""
    command = click.option("--compression", type=click.Choice(["zip", "piz"]), default="zip",
                           show_default=True, help="EXR compression.")(command)
    return click.option("--pixel-type", type=click.Choice(["float", "half"]), default="float",
                        show_default=True, help="EXR pixel type.")(command)


@main.command()
@click.argument("model_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Table to write (.binary MERL, .bsdf anisotropic, .exr).")
@click.option("--format", "fmt", type=click.Choice(["merl", "aniso", "exr", "exr-aniso"]),
              default=None, help="Table format; default: from the output's extension "
              "(.exr is the isotropic EXR table; exr-aniso the 4D one).")
@click.option("--shape", default=None,
              help="Resolution: N_TH,N_TD,N_PD (isotropic; default 90,90,180) or "
                   "N_TH,N_PH,N_TD,N_PD (anisotropic; default MoonRay's 90,360,90,180).")
@click.option("--azimuths", default=None, type=int,
              help="Fabric rotations averaged over [0, 180) deg to make an anisotropic model isotropic "
                   "(default: as many as the model's lobe needs; `kescl info MODEL` says how many).")
@click.option("--precision", type=click.Choice(["float32", "float64"]), default="float32",
              show_default=True, help="Kernel precision.")
@click.option("--non-reciprocal", is_flag=True,
              help="Anisotropic table over phi_d in [0, 360) deg (reciprocity flag 0).")
@exr_options
def tabulate(model_file, output, fmt, shape, azimuths, precision, non_reciprocal, pixel_type,
             compression):
    """Evaluate MODEL_FILE densely with OpenCL and write a BRDF table.

    The MERL table is the canonical 90 theta_h x 90 theta_d x 180 phi_d grid,
    sampled at bin centres (formats/merl.md); cells below the horizon are
    skipped and stored as the format's negative marker. The anisotropic table
    (formats/merl-aniso.md) is MoonRay's 4D layout, written slab by slab with
    only the cells that symmetry leaves distinct computed. EXR tables are
    described in formats/exr-table.md.
    """
    from kescl.io.convert import format_of, parse_shape, tabulate_model
    from kescl.models import load_model

    fmt = fmt or format_of(output)
    if fmt not in ("merl", "aniso", "exr", "exr-aniso"):
        raise KesclError(f"tabulate writes tables, not '{fmt}'; use a .binary, .bsdf or .exr name.")
    aniso = fmt in ("aniso", "exr-aniso")
    dims = parse_shape(shape, 4 if aniso else 3, "an anisotropic table" if aniso else "an isotropic table")
    model = load_model(model_file)
    click.echo(tabulate_model(model, output, fmt, shape=dims, azimuths=azimuths, precision=precision,
                              reciprocal=not non_reciprocal, pixel_type=pixel_type,
                              compression=compression))


@main.command()
@click.argument("input_path", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("output_path", metavar="OUT", type=click.Path(dir_okay=False))
@click.option("--to", type=click.Choice(["merl", "aniso", "exr", "slices"]), default=None,
              help="Output format; default: from OUT's extension (.binary, .bsdf/.aniso, .exr).")
@click.option("--isotropize", is_flag=True,
              help="Accept averaging an anisotropic table over phi_h to write an isotropic one.")
@click.option("--allow-rounding", is_flag=True,
              help="Accept rounding float64 MERL values to float32 EXR pixels.")
@exr_options
@click.option("--phi-h-bins", default=360, show_default=True, type=int,
              help="phi_h resolution when an isotropic table becomes anisotropic.")
@click.option("--phi-d", "phi_d", default="90", show_default=True,
              help="Slices: comma-separated phi_d angles (deg).")
@click.option("--phi-h", "phi_h", default="0,45,90,135", show_default=True,
              help="Slices of an anisotropic table: comma-separated phi_h angles (deg).")
def convert(input_path, output_path, to, isotropize, allow_rounding, pixel_type, compression,
            phi_h_bins, phi_d, phi_h):
    """Convert a table between MERL .binary, the anisotropic .bsdf and EXR.

    Refuses conversions that would lose information unless told: anisotropic to
    MERL averages over the fabric rotation (--isotropize). `--to slices` writes
    theta_d x theta_h pictures at the chosen phi_d (and phi_h) for image viewers.
    """
    from kescl.io.convert import convert as convert_table

    click.echo(convert_table(input_path, output_path, to, isotropize_ok=isotropize,
                             allow_rounding=allow_rounding, pixel_type=pixel_type,
                             compression=compression, phi_h_bins=phi_h_bins,
                             phi_d_deg=_angles(phi_d, "--phi-d"), phi_h_deg=_angles(phi_h, "--phi-h")))


def _angles(text: str, option: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise KesclError(f"{option} '{text}' is not a comma-separated list of angles in degrees.") from None


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
def info(files):
    """Describe model files (.json), tables (.binary, ...) and captures (.capture)."""
    from kescl.info import describe

    for f in files:
        click.echo(describe(f))


@main.command("eval")
@click.argument("model_file", type=click.Path(dir_okay=False))
@click.option("--csv", "csv_path", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Directions: columns theta_i, phi_i, theta_o, phi_o in degrees ('-' for stdin).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output CSV (default: stdout).")
@click.option("--precision", type=click.Choice(["float32", "float64"]), default="float64",
              show_default=True)
def eval_cmd(model_file, csv_path, output, precision):
    """Evaluate MODEL_FILE at the directions of a CSV; writes the rows with r, g, b appended (1/sr)."""
    from kescl.cl.evaluate import evaluate
    from kescl.geometry import angles_to_dirs
    from kescl.io.dirs_csv import read_direction_csv, write_rows
    from kescl.models import load_model

    model = load_model(model_file)
    header, rows, angles = read_direction_csv(csv_path)
    wi, wo = angles_to_dirs(*np.radians(angles).T) if len(angles) else (np.zeros((0, 3)),) * 2
    f = evaluate(model, wi, wo, precision) if len(angles) else np.zeros((0, 3))
    write_rows(output, header + ["r", "g", "b"], rows, f)


@main.command()
@click.option("--models", default="kes,ggx-aniso", show_default=True,
              help="Comma-separated example models to time.")
@click.option("--azimuths", default=DEFAULT_AZIMUTHS, show_default=True, type=int)
@click.option("--precision", type=click.Choice(["float32", "float64"]), default="float32",
              show_default=True)
@click.option("--repeats", default=3, show_default=True, type=int, help="Kernel runs (best kept).")
@click.option("--render", "render_width", type=int, default=None, is_flag=False, flag_value=512,
              metavar="[WIDTH]", help="Time `kescl render` instead: one light over a WIDTH x WIDTH view "
                                      "(512 if bare) of each shape, against the NumPy reference.")
@click.option("--fit", "fit_capture", default=None, is_flag=False, flag_value="virtual", metavar="[CAPTURE]",
              help="Time fitting instead: every --optimizer choice and scipy's least_squares on CAPTURE "
                   "(a virtual reduced full capture if bare), one JSON line each (BENCHMARKS.md).")
@click.option("--fit-models", default="ggx-aniso", show_default=True, help="With --fit: the models to fit.")
@click.option("--peers", is_flag=True, help="Time the MERL job against plain Dr.Jit, Mitsuba 3 and NumPy "
              "instead, with the machine's FMA and sqrt/div ceiling (needs the `peers` extra).")
def bench(models, azimuths, precision, repeats, render_width, fit_capture, fit_models, peers):
    """Time OpenCL tabulation against the float64 NumPy reference; one JSON line per model."""
    from kescl.bench import bench_tabulation
    from kescl.presets import example_model

    if peers:
        from kescl.bench_peers import bench_peers_command
        bench_peers_command(lambda line: (click.echo(json.dumps(line)), sys.stdout.flush()), repeats)
        return

    if fit_capture is not None:
        from kescl.fit.bench import bench_fit_command
        emit = lambda line: (click.echo(json.dumps(line)), sys.stdout.flush())  # noqa: E731
        bench_fit_command(fit_capture, fit_models, emit)
        return

    for name in [m.strip() for m in models.split(",") if m.strip()]:
        model = example_model(name)
        if render_width is not None:
            from kescl.render import SHAPES, bench_render
            for shape in SHAPES:
                click.echo(json.dumps(bench_render(model, name, render_width, shape, precision=precision,
                                                   repeats=repeats)))
                sys.stdout.flush()
            continue
        line = bench_tabulation(model, name, precision, azimuths, repeats=repeats)
        click.echo(json.dumps(line))
        sys.stdout.flush()



@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False))
def demo(out_dir):
    """Run the main job end to end on the built-in virtual OGM device; writes into OUT_DIR."""
    from kescl.demo import run_demo

    written = run_demo(out_dir)
    click.echo(f"demo done: {len(written)} files in {out_dir}")
