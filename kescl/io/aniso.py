"""MoonRay's anisotropic BSDF tables (spec: formats/merl-aniso.md).

Layout, as MoonRay's AnisotropicBsdfTable reads it: five little-endian int32
(sizes of theta_h, phi_h, theta_d, phi_d, then the reciprocity flag 0 or 1),
then float32 RGB triples (interleaved, unscaled BRDF in 1/sr) in C order
theta_h, phi_h, theta_d, phi_d with phi_d fastest. Cells whose wi or wo lie
below the horizon hold 0 (MoonRay's table has no marker, and a negative value
would leak into its interpolated lookups).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterable

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import atomic_write
from kescl.io.header import checked_header, dims_fit, header_words
from kescl.tables import AnisoTable, check_shape

HEADER_BYTES = 20
CELL_BYTES = 12  # three float32
# MoonRay's getFloatCount() is 3 * cells in an int: above this it overflows, so no
# MoonRay build reads a larger table. kescl writes and reads no larger one either.
MAX_CELLS = (2**31 - 1) // 3  # 715,827,882 cells, an 8.6 GB file
# MoonRay's index maps shrink each axis by this so the upper edge stays in range.
MOONRAY_INDEX_EPSILON = 1e-3
MOONRAY_HALF_VECTOR_EPSILON = 1e-6  # MoonRay returns black when h_z is below this


def aniso_size(shape) -> int:
    return HEADER_BYTES + CELL_BYTES * math.prod(int(n) for n in shape)


def sniff(path: Path) -> bool:
    """True when the five-word header (flag 0 or 1) and the file's size agree as this format's do."""
    words = header_words(path, 5)
    if words is None or words[4] not in (0, 1) or not dims_fit(words[:4], MAX_CELLS):
        return False
    return path.stat().st_size == aniso_size(words[:4])


def _header(shape, reciprocal: bool) -> bytes:
    return np.asarray(tuple(shape) + (int(bool(reciprocal)),), dtype="<i4").tobytes()


def check_moonray_shape(shape, reciprocal: bool, where: str) -> tuple[int, int, int, int]:
    """The shape, after refusing what MoonRay's reader cannot hold (more than MAX_CELLS cells)."""
    shape = check_shape(shape, reciprocal)
    cells = math.prod(shape)
    if cells > MAX_CELLS:
        raise KesclError(f"{where}: {' x '.join(map(str, shape))} is {cells:,} cells, and MoonRay counts "
                         f"the table's floats (3 per cell) in a 32-bit int, so it reads at most "
                         f"{MAX_CELLS:,} cells; choose a smaller --shape.")
    return shape


def write_aniso_slabs(path: str | os.PathLike, shape, reciprocal: bool, slabs: Iterable) -> None:
    """Stream a table to ``path``: ``slabs`` yields, per theta_h bin in order, an iterable of its
    phi_h bins (each (n_td, n_pd, 3)), so memory stays bounded whatever the resolution."""
    shape = check_moonray_shape(shape, reciprocal, str(path))
    with atomic_write(path, "wb") as fh:
        fh.write(_header(shape, reciprocal))
        for slab in slabs:
            for values in slab:
                fh.write(np.ascontiguousarray(values, dtype="<f4").data)


def write_aniso_table(path: str | os.PathLike, table: AnisoTable) -> None:
    """Write an in-memory (or memory-mapped) table, one theta_h slab at a time."""
    shape = check_moonray_shape(table.shape, table.reciprocal, str(path))
    check_values(table.rgb, str(path))
    with atomic_write(path, "wb") as fh:
        fh.write(_header(shape, table.reciprocal))
        for slab in table.rgb:
            fh.write(np.ascontiguousarray(slab, dtype="<f4").data)


def read_aniso_header(path: str | os.PathLike) -> tuple[tuple[int, int, int, int], bool]:
    """(shape, reciprocal) of an anisotropic table, after checking the file's size against it."""
    path = Path(path)

    def check_flag(words):
        if words[4] not in (0, 1):
            raise KesclError(f"{path}: the reciprocity flag is {words[4]}, not 0 or 1; the file is "
                             "damaged or not an anisotropic table.")

    words = checked_header(path, HEADER_BYTES // 4, 4, "an anisotropic table", aniso_size, MAX_CELLS,
                           hint=" (a MERL .binary has three)", check=check_flag)
    return tuple(words[:4]), bool(words[4])


def check_values(rgb: np.ndarray, where: str) -> None:
    """Refuse NaN, Inf and negative values, one theta_h slab at a time (large tables are mapped)."""
    for i, slab in enumerate(rgb):
        if not np.all(np.isfinite(slab)):
            raise KesclError(f"{where}: the table holds NaN or Inf values (theta_h index {i}); "
                             "it is damaged.")
        if np.any(slab < 0):
            raise KesclError(f"{where}: the table holds negative values (theta_h index {i}), which "
                             "no BRDF has; it is damaged or not an anisotropic table.")


def read_aniso(path: str | os.PathLike) -> AnisoTable:
    """Read an anisotropic table; rgb is a read-only float32 memory map (tables reach 6 GB)."""
    shape, reciprocal = read_aniso_header(path)
    rgb = np.memmap(path, dtype="<f4", mode="r", offset=HEADER_BYTES, shape=shape + (3,))
    check_values(rgb, str(path))
    return AnisoTable(rgb=rgb, reciprocal=reciprocal, meta={"format": "aniso", "path": str(path)})


def describe(path: Path) -> str:
    t = read_aniso(path)
    valid = t.valid
    lines = [f"{path}: anisotropic 4D BRDF table, MoonRay layout ({path.stat().st_size:,} bytes)",
             f"  dimensions (theta_h, phi_h, theta_d, phi_d): {t.shape}",
             f"  reciprocal: {'yes (phi_d over 0..180 deg)' if t.reciprocal else 'no (phi_d over 0..360 deg)'}",
             f"  cells above the horizon: {int(valid.sum()) * t.shape[1]:,} of {math.prod(t.shape):,}"]
    # channel statistics over a few phi_h bins: the whole table can be 6 GB
    ks = np.unique(np.linspace(0, t.shape[1] - 1, min(8, t.shape[1])).astype(int))
    sample = np.concatenate([np.asarray(t.rgb[:, k])[valid] for k in ks])
    lines.append(f"  channel statistics over {len(ks)} phi_h bins:")
    lines += [f"  {name}: min {sample[:, c].min():.4g}, max {sample[:, c].max():.4g}, "
              f"mean {sample[:, c].mean():.4g} 1/sr" for c, name in enumerate("RGB")]
    return "\n".join(lines)


def moonray_indices(table: AnisoTable, wi, wo):
    """MoonRay's integer bin indices (i, k, j, m) of direction pairs, and where h is usable.

    The index maps are MoonRay's: i = int(sqrt(theta_h / (pi/2)) (n - 1e-3)),
    k = int(phi_h / 2pi (n - 1e-3)) after phi_h += 2pi when negative, and so on;
    indices are clamped to the table (MoonRay asserts instead).
    """
    from kescl import geometry as geo

    wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
    wo = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
    s = wi + wo
    norm = np.linalg.norm(s, axis=-1)
    usable = (norm > 0) & (s[:, 2] >= MOONRAY_HALF_VECTOR_EPSILON * np.maximum(norm, 1e-300))
    with np.errstate(invalid="ignore", divide="ignore"):  # unusable pairs are masked below
        th, ph, td, pd = (np.nan_to_num(a) for a in geo.dirs_to_half_diff(wi, wo))
    n_th, n_ph, n_td, n_pd = table.shape
    span = np.pi if table.reciprocal else 2.0 * np.pi
    ph = np.where(ph < 0, ph + 2.0 * np.pi, ph)
    pd = np.where(pd < 0, pd + span, pd)
    eps = MOONRAY_INDEX_EPSILON
    idx = [np.sqrt(np.maximum(th, 0.0) / (0.5 * np.pi)) * (n_th - eps),
           ph / (2.0 * np.pi) * (n_ph - eps),
           td / (0.5 * np.pi) * (n_td - eps),
           pd / span * (n_pd - eps)]
    idx = [np.clip(x.astype(np.int64), 0, n - 1) for x, n in zip(idx, table.shape)]
    return tuple(idx), usable


def lookup(table: AnisoTable, wi, wo) -> np.ndarray:
    """MoonRay's piecewise-constant getBsdf: (N, 3) in 1/sr at unit direction pairs (N, 3).

    Pairs whose half vector is at or below the surface return 0, as MoonRay does.
    """
    (i, k, j, m), usable = moonray_indices(table, wi, wo)
    rgb = np.asarray(table.rgb[i, k, j, m], dtype=np.float64)
    return np.where(usable[:, None], rgb, 0.0)
