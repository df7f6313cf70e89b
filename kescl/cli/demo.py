"""`kescl demo`: the main job end to end on the built-in virtual OGM (kescl.demo does the work)."""

from __future__ import annotations

import click

from kescl.cli.base import force_option, main
from kescl.errors import KesclError


@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False))
@force_option
def demo(out_dir, force):
    """Run the main job end to end on the built-in virtual OGM device; writes into OUT_DIR."""
    from pathlib import Path

    from kescl.demo import run_demo

    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise KesclError(f"{out_dir} is a file; the demo writes into a folder.")
    if folder.is_dir() and any(folder.iterdir()) and not force:
        raise KesclError(f"{out_dir} is not empty and the demo would replace files in it; choose a new "
                         f"folder or pass --force.")
    written = run_demo(out_dir)
    click.echo(f"demo done: {len(written)} files in {out_dir}")
