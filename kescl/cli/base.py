"""The click group every command hangs from, and the one place errors become sentences."""

from __future__ import annotations

import sys

import click

from kescl import __version__
from kescl.errors import KesclError


class KesclGroup(click.Group):
    """Turn library errors into one sentence and a non-zero exit, never a traceback."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KesclError as exc:
            click.echo(f"kescl: error: {exc}", err=True)
            sys.exit(1)
        except FileNotFoundError as exc:
            click.echo(f"kescl: error: {exc.filename or exc}: no such file; check the path.", err=True)
            sys.exit(1)
        except PermissionError as exc:
            click.echo(f"kescl: error: {exc.filename or exc}: permission denied.", err=True)
            sys.exit(1)
        except OSError as exc:            # anything a reader did not turn into a sentence itself
            where = f"{exc.filename}: " if exc.filename else ""
            click.echo(f"kescl: error: {where}{(exc.strerror or str(exc)).lower()}.", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("kescl: interrupted; files being written were left untouched.", err=True)
            sys.exit(130)


def force_option(command):
    """--force, shared by every command that writes files (the overwrite policy, kescl.fileio)."""
    return click.option("--force", is_flag=True,
                        help="Replace existing output files (an input is never replaced).")(command)


@click.group(cls=KesclGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="kescl")
def main():
    """kescl: BRDF tables and materials for anisotropic cloth.

    Capture a fabric on an OGM gonioreflectometer (or the built-in virtual one),
    fit the extended-KES model, and write MERL tables, anisotropic tables, EXR
    and USD materials. Run `kescl COMMAND --help` for each command.
    """
