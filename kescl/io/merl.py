"""MERL isotropic .binary tables (spec: formats/merl.md).

Layout, as the canonical reader (BRDFRead.cpp) reads it: three little-endian
int32 dimensions (theta_h, theta_d, phi_d; 90, 90, 180), then the red, green
and blue planes of float64, each in C order with phi_d fastest. A stored value
times the channel scale (1/1500, 1.15/1500, 1.66/1500) is the BRDF in 1/sr.
Cells with wi or wo below the horizon hold BELOW_HORIZON (a negative number:
the canonical reader reports "Below horizon" for negative values).

Every MERL reader hard-codes 90 x 90 x 180, so kescl writes another shape only
when asked to (``nonstandard_size``), and ``kescl info`` says so of such files.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.fileio import atomic_write
from kescl.io.header import checked_header, dims_fit, header_words
from kescl.tables import IsoTable

SCALES = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
BELOW_HORIZON = -1.0
HEADER_BYTES = 12
# The largest table kescl reads: 8,388,608 cells (5.7 x the standard 1,458,000),
# a 201 MB file; the reader holds about four times that in memory.
MAX_CELLS = 1 << 23


def merl_size(shape=geo.MERL_SHAPE) -> int:
    return HEADER_BYTES + 3 * 8 * math.prod(int(n) for n in shape)


def is_standard(shape) -> bool:
    return tuple(shape) == geo.MERL_SHAPE


def check_size(path, shape, nonstandard_size: bool = False) -> None:
    """Refuse a shape other than 90 x 90 x 180 unless ``nonstandard_size``: every MERL
    reader assumes the standard one and would misread the file."""
    if not is_standard(shape) and not nonstandard_size:
        raise KesclError(f"{path}: a MERL .binary is {' x '.join(map(str, geo.MERL_SHAPE))} for every "
                         f"MERL reader, and this table is {' x '.join(map(str, shape))}; add "
                         "--non-standard-size to write it anyway.")


def write_merl(path: str | os.PathLike, table: IsoTable, nonstandard_size: bool = False) -> None:
    """Write a table (rgb in 1/sr, valid mask) as a MERL .binary, atomically (see check_size)."""
    shape = table.shape
    check_size(path, shape, nonstandard_size)
    planes = np.moveaxis(table.rgb, -1, 0) / SCALES[:, None, None, None]
    planes = np.where(table.valid[None], planes, BELOW_HORIZON)
    with atomic_write(path, "wb") as fh:
        fh.write(np.asarray(shape, dtype="<i4").tobytes())
        for plane in planes:
            fh.write(np.ascontiguousarray(plane, dtype="<f8").tobytes())


def sniff(path: Path) -> bool:
    """True when the file's three-word header and its size agree as a MERL .binary's do."""
    words = header_words(path, 3)
    if words is None or not dims_fit(words, MAX_CELLS):
        return False
    return path.stat().st_size == merl_size(words)


def read_merl_header(path: str | os.PathLike) -> tuple[int, int, int]:
    """The dimensions of a MERL .binary, after checking the file's size against them."""
    return tuple(checked_header(Path(path), 3, 3, "a MERL .binary", merl_size, MAX_CELLS))


def read_merl(path: str | os.PathLike) -> IsoTable:
    """Read a MERL .binary (kescl's or the original database's) into rgb (1/sr) and a valid mask."""
    dims = read_merl_header(path)
    raw = np.fromfile(path, dtype="<f8", offset=HEADER_BYTES).reshape((3,) + dims)
    if not np.all(np.isfinite(raw)):
        raise KesclError(f"{path}: the table holds NaN or Inf values; it is damaged.")
    valid = np.all(raw >= 0.0, axis=0)
    if not valid.any():
        raise KesclError(f"{path}: every cell holds the below-horizon marker (a negative value), so "
                         "the table has no BRDF value at all; it is damaged or empty.")
    rgb = np.moveaxis(raw, 0, -1) * SCALES
    rgb[~valid] = 0.0
    return IsoTable(rgb=rgb, valid=valid, meta={"format": "merl", "path": str(path)})


def describe(path: Path) -> str:
    t = read_merl(path)
    v = t.rgb[t.valid]
    standard = ("standard" if is_standard(t.shape) else
                f"NON-STANDARD: every MERL reader expects {geo.MERL_SHAPE} and misreads this file")
    lines = [f"{path}: MERL isotropic BRDF table ({path.stat().st_size:,} bytes)",
             f"  dimensions (theta_h, theta_d, phi_d): {t.shape} ({standard})",
             f"  cells above the horizon: {int(t.valid.sum()):,} of {t.valid.size:,}"]
    for c, name in enumerate("RGB"):
        lines.append(f"  {name}: min {v[:, c].min():.4g}, max {v[:, c].max():.4g}, "
                     f"mean {v[:, c].mean():.4g} 1/sr")
    return "\n".join(lines)


def lookup(table: IsoTable, theta_i, phi_i, theta_o, phi_o) -> np.ndarray:
    """The canonical reader's lookup_brdf_val: nearest bin by its index maps, (N, 3) in 1/sr.

    Below-horizon cells return the stored negative marker scaled, as that reader does.
    """
    if table.shape != geo.MERL_SHAPE:
        raise KesclError(f"the canonical MERL lookup needs a {geo.MERL_SHAPE} table, "
                         f"this one is {table.shape}.")
    th, _, td, pd = geo.angles_to_half_diff(theta_i, phi_i, theta_o, phi_o)
    flat = geo.merl_flat_index(th, td, pd)
    rgb = table.rgb.reshape(-1, 3)[flat]
    marker = BELOW_HORIZON * SCALES
    return np.where(table.valid.reshape(-1)[flat][..., None], rgb, marker)
