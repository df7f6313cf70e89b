"""`kescl bench tabulate|fit|render`: each benchmark prints one JSON line per run (BENCHMARKS.md)."""

from __future__ import annotations

import json
import sys

import click

from kescl.cli.base import main
from kescl.tabulate import DEFAULT_AZIMUTHS


def _emit(line: dict) -> None:
    click.echo(json.dumps(line))
    sys.stdout.flush()          # a long benchmark shows each line as it finishes


def _names(text: str) -> list[str]:
    return [m.strip() for m in text.split(",") if m.strip()]


def _precision(command):
    return click.option("--precision", type=click.Choice(["float32", "float64"]), default="float32",
                        show_default=True, help="Kernel precision.")(command)


def _repeats(command):
    return click.option("--repeats", default=3, show_default=True, type=int,
                        help="Timed runs of each side after a warm-up; the best is kept.")(command)


@main.group()
def bench():
    """Time kescl against its references, in one run; one JSON line per result.

    \b
      kescl bench tabulate   the MERL table in OpenCL against the float64 NumPy reference
      kescl bench fit        every optimizer choice against scipy's least_squares
      kescl bench render     the preview renderer against its float64 NumPy twin
      kescl bench peers      the MERL job against Dr.Jit, Mitsuba 3 and NumPy, with the machine's ceiling
    """


@bench.command("tabulate")
@click.option("--models", default="kes,ggx-aniso", show_default=True,
              help="Comma-separated example models to time (`kescl models` lists them).")
@click.option("--azimuths", default=DEFAULT_AZIMUTHS, show_default=True, type=int,
              help="Fabric rotations averaged per cell, as `kescl tabulate --azimuths`.")
@_precision
@_repeats
def bench_tabulate(models, azimuths, precision, repeats):
    """OpenCL tabulation of the whole MERL job against the float64 NumPy reference on a cell subset."""
    from kescl.bench import bench_tabulation
    from kescl.presets import example_model

    for name in _names(models):
        _emit(bench_tabulation(example_model(name), name, precision, azimuths, repeats=repeats))


@bench.command("fit")
@click.argument("capture", required=False, default=None, type=click.Path(dir_okay=False))
@click.option("--models", default="ggx-aniso", show_default=True, help="Comma-separated models to fit.")
def bench_fit(capture, models):
    """Every --optimizer choice and scipy's least_squares fitting CAPTURE (default: a fresh
    reduced full capture of the virtual device): time and evaluations to reach the best loss."""
    from kescl.bench.fit import bench_fit_command

    bench_fit_command(capture or "virtual", models, _emit)


@bench.command("render")
@click.option("--models", default="kes,ggx-aniso", show_default=True,
              help="Comma-separated example models to render.")
@click.option("--width", default=512, show_default=True, type=int,
              help="Image width and height in pixels (4 samples per pixel, one light).")
@click.option("--shapes", default="sphere,swatch,drape", show_default=True, help="Comma-separated shapes.")
@_precision
@_repeats
def bench_render(models, width, shapes, precision, repeats):
    """`kescl render` on the device against its float64 NumPy twin for the same samples."""
    from kescl.bench.render import bench_render as run
    from kescl.presets import example_model

    for name in _names(models):
        model = example_model(name)
        for shape in _names(shapes):
            _emit(run(model, name, width, shape, precision=precision, repeats=repeats))


@bench.command("peers")
@click.option("--repeats", default=5, show_default=True, type=int,
              help="Interleaved timed runs of each contender after a warm-up; the best is kept.")
def bench_peers(repeats):
    """The MERL job (ggx-aniso) against plain Dr.Jit, Mitsuba 3's roughconductor and NumPy, in one
    process, warm and interleaved, with the machine's FMA and sqrt/div ceiling measured in the same
    run (needs the `peers` extra: pip install 'kescl[peers]'; Dr.Jit needs a libLLVM, e.g. Debian's
    libllvm19)."""
    from kescl.bench.peers import bench_peers_command

    bench_peers_command(_emit, repeats)
