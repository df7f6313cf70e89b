"""Command-line interface: a thin click layer over the library.

Each module below adds its commands to :data:`main`; heavy imports (pyopencl,
pxr, matplotlib) happen inside the commands so `kescl --help` stays fast.
"""

from kescl.cli.base import main
from kescl.cli import tables  # noqa: F401  tabulate, convert, info, models, eval
from kescl.cli import capture  # noqa: F401  capture, ogm-sim, import-csv, export-csv
from kescl.cli import fit  # noqa: F401  fit, score, fit-batch
from kescl.cli import view  # noqa: F401  render, plot, report
from kescl.cli import usd  # noqa: F401  export-usd, bake
from kescl.cli import bench  # noqa: F401  bench tabulate|fit|render
from kescl.cli import demo  # noqa: F401  demo

__all__ = ["main"]
