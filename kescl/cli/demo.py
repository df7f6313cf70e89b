"""`kescl demo`: the main job end to end on the built-in virtual OGM (kescl.demo does the work)."""

from __future__ import annotations

import click

from kescl.cli.base import main


@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False))
def demo(out_dir):
    """Run the main job end to end on the built-in virtual OGM device; writes into OUT_DIR."""
    from kescl.demo import run_demo

    written = run_demo(out_dir)
    click.echo(f"demo done: {len(written)} files in {out_dir}")
