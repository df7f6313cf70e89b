"""Table commands: tabulate, convert, info, models, eval."""

from __future__ import annotations

import click
import numpy as np

from kescl.cli.base import force_option, main
from kescl.errors import KesclError
from kescl.tabulate import DEFAULT_AZIMUTHS


def _tabulation_names() -> list[str]:
    from kescl.io.registry import tabulations
    return list(tabulations())


def _output_format_names() -> list[str]:
    from kescl.io.registry import writable
    return [f.name for f in writable()]


def nonstandard_option(command):
    return click.option("--non-standard-size", "nonstandard_size", is_flag=True,
                        help="Allow a MERL .binary of another size than 90 x 90 x 180 (MERL readers "
                             "assume that size; `kescl info` marks such files).")(command)


def exr_options(command):
    """--pixel-type and --compression, shared by the commands that write EXR tables."""
    command = click.option("--compression", type=click.Choice(["zip", "piz"]), default="zip",
                           show_default=True, help="EXR compression.")(command)
    return click.option("--pixel-type", type=click.Choice(["float", "half"]), default="float",
                        show_default=True, help="EXR pixel type.")(command)


def grazing_cap_option(command):
    """--grazing-cap, shared by the commands whose outputs go to a renderer."""
    return click.option("--grazing-cap", default=None, metavar="auto|FLOOR",
                        help="Make a kes (paper-form) model renderable: floor cos(theta_i) cos(theta_o) "
                             "at FLOOR, or 'auto' for the smallest floor (and, if needed, specular "
                             "factor) that keeps the directional albedo <= 1 (formats/model.md).")(command)


def apply_grazing_cap(model, cap, what):
    """The model after --grazing-cap, with the cap note and any albedo warning on stderr."""
    from kescl.energy import for_renderer

    model, lines = for_renderer(model, cap, str(what))
    for line in lines:
        click.echo(line, err=True)
    return model


@main.command()
@click.argument("model_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Table to write (.binary MERL, .bsdf anisotropic, .exr).")
@click.option("--format", "fmt", type=click.Choice(_tabulation_names()),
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
@click.option("--sampling", type=click.Choice(["lower-edge", "centre"]), default="lower-edge",
              show_default=True,
              help="Anisotropic tables: sample each bin at its lower edge, where MoonRay's "
                   "interpolating lookups expect it, or at its centre (best for nearest-bin "
                   "lookups; recorded beside a .bsdf in NAME.bsdf.kescl.json).")
@nonstandard_option
@grazing_cap_option
@exr_options
@force_option
def tabulate(model_file, output, fmt, shape, azimuths, precision, non_reciprocal, sampling,
             nonstandard_size, pixel_type, compression, grazing_cap, force):
    """Evaluate MODEL_FILE densely with OpenCL and write a BRDF table.

    The MERL table is the canonical 90 theta_h x 90 theta_d x 180 phi_d grid,
    sampled at bin centres (formats/merl.md); cells below the horizon are
    skipped and stored as the format's negative marker. The anisotropic table
    (formats/merl-aniso.md) is MoonRay's 4D layout, written slab by slab with
    only the cells that symmetry leaves distinct computed. EXR tables are
    described in formats/exr-table.md.
    """
    from kescl.fileio import check_outputs
    from kescl.io.dispatch import parse_shape, tabulate_model, tabulation_for
    from kescl.io.registry import ANISO
    from kescl.models import load_model

    check_outputs([output], [model_file], force=force)
    _, kind = tabulation_for(output, fmt)
    aniso = kind == ANISO
    dims = parse_shape(shape, 4 if aniso else 3, "an anisotropic table" if aniso else "an isotropic table")
    model = load_model(model_file)
    model = apply_grazing_cap(model, grazing_cap, model_file)
    click.echo(tabulate_model(model, output, fmt, shape=dims, azimuths=azimuths, precision=precision,
                              reciprocal=not non_reciprocal, pixel_type=pixel_type,
                              compression=compression, nonstandard_size=nonstandard_size,
                              sampling=sampling))


@main.command()
@click.argument("input_path", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("output_path", metavar="OUT", type=click.Path(dir_okay=False))
@click.option("--to", type=click.Choice(_output_format_names()), default=None,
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
@force_option
@nonstandard_option
def convert(input_path, output_path, to, isotropize, allow_rounding, pixel_type, compression,
            phi_h_bins, phi_d, phi_h, nonstandard_size, force):
    """Convert a table between MERL .binary, the anisotropic .bsdf and EXR.

    Refuses conversions that would lose information unless told: anisotropic to
    MERL averages over the fabric rotation (--isotropize). `--to slices` writes
    theta_d x theta_h pictures at the chosen phi_d (and phi_h) for image viewers.
    """
    from kescl.fileio import check_outputs
    from kescl.io.dispatch import convert as convert_table

    check_outputs([output_path], [input_path], force=force)
    click.echo(convert_table(input_path, output_path, to, isotropize_ok=isotropize,
                             allow_rounding=allow_rounding, pixel_type=pixel_type,
                             compression=compression, phi_h_bins=phi_h_bins,
                             phi_d_deg=_angles(phi_d, "--phi-d"), phi_h_deg=_angles(phi_h, "--phi-h"),
                             nonstandard_size=nonstandard_size))


def _angles(text: str, option: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise KesclError(f"{option} '{text}' is not a comma-separated list of angles in degrees.") from None


@main.command("import-brdf")
@click.argument("input_path", metavar="IN", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Capture file to write (NAME.capture).")
def import_brdf(input_path, output):
    """Read a measured BRDF or a table into a capture for `kescl fit`.

    IN is any file kescl reads: an RGL tensor file (formats/rgl.md; e.g. an RGB
    material from the RGL database, read at its own incidence nodes up to 80
    degrees, where it is exact) or a MERL, anisotropic or EXR table (read at
    incidence 5..80 degrees and four fabric azimuths); 160 views each.
    """
    from kescl.io.dispatch import to_capture

    cap = to_capture(input_path, output)
    click.echo(f"kescl import-brdf: wrote {output}: {cap.n} samples", err=True)


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
def info(files):
    """Describe model files (.json), tables (.binary, ...) and captures (.capture)."""
    from kescl.info import describe

    for f in files:
        click.echo(describe(f))


@main.command("models")
def models_cmd():
    """List the models kescl fits and tabulates, one line each (name, parameters, what it is)."""
    from kescl.models import MODELS

    width = max(map(len, MODELS))
    for name, cls in MODELS.items():
        click.echo(f"{name:{width}s}  {len(cls.schema):2d} parameters  {cls.summary}")


@main.command("eval")
@click.argument("model_file", type=click.Path(dir_okay=False))
@click.option("--csv", "csv_path", required=True, type=click.Path(dir_okay=False, allow_dash=True),
              help="Directions: columns theta_i, phi_i, theta_o, phi_o in degrees ('-' for stdin).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output CSV (default: stdout).")
@click.option("--precision", type=click.Choice(["float32", "float64"]), default="float64",
              show_default=True)
@force_option
def eval_cmd(model_file, csv_path, output, precision, force):
    """Evaluate MODEL_FILE at the directions of a CSV; writes the rows with r, g, b appended (1/sr)."""
    from kescl.cl.evaluate import evaluate
    from kescl.fileio import check_outputs
    from kescl.geometry import angles_to_dirs
    from kescl.io.dirs_csv import read_direction_csv, write_rows
    from kescl.models import load_model

    check_outputs([output], [model_file, csv_path], force=force)
    model = load_model(model_file)
    header, rows, angles = read_direction_csv(csv_path)
    wi, wo = angles_to_dirs(*np.radians(angles).T) if len(angles) else (np.zeros((0, 3)),) * 2
    f = evaluate(model, wi, wo, precision) if len(angles) else np.zeros((0, 3))
    write_rows(output, header + ["r", "g", "b"], rows, f)
