"""MoonRay's anisotropic BSDF tables (spec: formats/merl-aniso.md).

Layout, as MoonRay's AnisotropicBsdfTable reads it: five little-endian int32
(sizes of theta_h, phi_h, theta_d, phi_d, then the reciprocity flag 0 or 1),
then float32 RGB triples (interleaved, unscaled BRDF in 1/sr) in C order
theta_h, phi_h, theta_d, phi_d with phi_d fastest. Cells whose wi or wo lie
below the horizon hold 0 (MoonRay's table has no marker, and a negative value
would leak into its interpolated lookups).

Values are sampled at the bins' lower edges, MoonRay's convention; a table
sampled at the centres says so in a small JSON file beside it (NAME.kescl.json),
since the five header words have no room and MoonRay reads no other.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Iterable

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import atomic_write, read_bounded
from kescl.io.header import checked_header, dims_fit, header_words
from kescl.tables import LOWER_EDGE, SAMPLINGS, AnisoTable, check_sampling, check_shape

HEADER_BYTES = 20
CELL_BYTES = 12  # three float32
# MoonRay's getFloatCount() is 3 * cells in an int: above this it overflows, so no
# MoonRay build reads a larger table. kescl writes and reads no larger one either.
MAX_CELLS = (2**31 - 1) // 3  # 715,827,882 cells, an 8.6 GB file
# MoonRay's index maps shrink each axis by this so the upper edge stays in range.
MOONRAY_INDEX_EPSILON = 1e-3
# MoonRay's black rule: no half vector when |wi + wo|^2 <= 0.001^2
# (computeNormalizedHalfVector), and black when h_z < sEpsilon (FLT_EPSILON).
MOONRAY_HALF_VECTOR_MIN_SQ = 1e-6
MOONRAY_HALF_VECTOR_EPSILON = float(np.finfo(np.float32).eps)
SIDECAR_SUFFIX = ".kescl.json"  # beside a centre-sampled table: MoonRay's header has no room
SIDECAR_FORMAT = "kescl-aniso-sampling"
SIDECAR_MAX_BYTES = 4096        # a sampling record is a one-line JSON object
SCAN_BYTES = 1 << 24            # the value scan reads the file in pieces of this size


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


def sidecar_path(path: str | os.PathLike) -> Path:
    return Path(str(path) + SIDECAR_SUFFIX)


def _write_sidecar(path: str | os.PathLike, sampling: str) -> None:
    """Record a centre-sampled table beside it; a lower-edge table (MoonRay's convention,
    the format's default) has none, and a stale one would mislabel it, so it goes."""
    side = sidecar_path(path)
    if sampling == LOWER_EDGE:
        side.unlink(missing_ok=True)
        return
    with atomic_write(side, "w") as fh:
        json.dump({"format": SIDECAR_FORMAT, "version": 1, "sampling": sampling,
                   "spec": "formats/merl-aniso.md"}, fh)
        fh.write("\n")


def read_sampling(path: str | os.PathLike) -> str:
    """Where the table at ``path`` was sampled: its sidecar's word, else MoonRay's lower edge."""
    side = sidecar_path(path)
    if not side.exists() and not side.is_symlink():
        return LOWER_EDGE
    try:  # bounded: a sidecar that is a device or a huge file must not be read to its end
        record = json.loads(read_bounded(side, SIDECAR_MAX_BYTES, "a sampling record").decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        record = None
    if not isinstance(record, dict) or record.get("format") != SIDECAR_FORMAT \
            or record.get("sampling") not in SAMPLINGS:
        raise KesclError(f"{side}: not a kescl sampling record (a JSON object with format "
                         f"'{SIDECAR_FORMAT}' and sampling {' or '.join(SAMPLINGS)}); remove it "
                         "if the table beside it follows MoonRay's lower-edge convention.")
    return record["sampling"]


def write_aniso_slabs(path: str | os.PathLike, shape, reciprocal: bool, slabs: Iterable,
                      sampling: str = LOWER_EDGE) -> None:
    """Stream a table to ``path``: ``slabs`` yields, per theta_h bin in order, an iterable of its
    phi_h bins (each (n_td, n_pd, 3)), so memory stays bounded whatever the resolution."""
    shape = check_moonray_shape(shape, reciprocal, str(path))
    check_sampling(sampling)
    with atomic_write(path, "wb") as fh:
        fh.write(_header(shape, reciprocal))
        for slab in slabs:
            for values in slab:
                fh.write(np.ascontiguousarray(values, dtype="<f4").data)
    _write_sidecar(path, sampling)


def write_aniso_table(path: str | os.PathLike, table: AnisoTable) -> None:
    """Write an in-memory (or memory-mapped) table, one theta_h slab at a time."""
    shape = check_moonray_shape(table.shape, table.reciprocal, str(path))
    check_values(table.rgb, str(path))
    with atomic_write(path, "wb") as fh:
        fh.write(_header(shape, table.reciprocal))
        for slab in table.rgb:
            fh.write(np.ascontiguousarray(slab, dtype="<f4").data)
    _write_sidecar(path, table.sampling)


def read_aniso_header(path: str | os.PathLike) -> tuple[tuple[int, int, int, int], bool]:
    """(shape, reciprocal) of an anisotropic table, after checking the file's size against it."""
    path = Path(path)

    def check_flag(words):
        if words[4] not in (0, 1):
            raise KesclError(f"{path}: the reciprocity flag is {words[4]}, not 0 or 1; the file is "
                             "damaged or not an anisotropic table.")

    words = checked_header(path, HEADER_BYTES // 4, 4, "an anisotropic table", aniso_size, MAX_CELLS,
                           hint=" (a MERL .binary has three)", check=check_flag)
    try:  # the shapes kescl's own tables may have (the writer's rule)
        shape = check_shape(words[:4], bool(words[4]))
    except KesclError as exc:
        raise KesclError(f"{path}: {exc}") from None
    return shape, bool(words[4])


def check_values(rgb: np.ndarray, where: str, first: int = 0) -> None:
    """Refuse NaN, Inf and negative values, one theta_h slab at a time (large tables are mapped);
    ``first`` is the theta_h index of rgb[0], for the message."""
    for i, slab in enumerate(rgb, start=first):
        if not np.all(np.isfinite(slab)):
            raise KesclError(f"{where}: the table holds NaN or Inf values (theta_h index {i}); "
                             "it is damaged.")
        if np.any(slab < 0):
            raise KesclError(f"{where}: the table holds negative values (theta_h index {i}), which "
                             "no BRDF has; it is damaged or not an anisotropic table.")


def _scan_file(path: Path, shape) -> None:
    """check_values over the file in pieces of SCAN_BYTES by plain reads: a memory map would
    keep every page it touched resident, up to the whole 6 GB table, and one theta_h slab
    can be as large. A table that is 0 everywhere (no BRDF value at all: an empty or sparse
    file) is refused too."""
    slab_floats = math.prod(shape[1:]) * 3
    piece = SCAN_BYTES // CELL_BYTES * 3            # floats per read, whole cells
    lit = False
    with open(path, "rb") as fh:
        fh.seek(HEADER_BYTES)
        for i in range(shape[0]):
            for start in range(0, slab_floats, piece):
                values = np.frombuffer(fh.read(4 * min(piece, slab_floats - start)), dtype="<f4")
                check_values(values[None], f"{path}", first=i)
                lit = lit or bool(values.any())
    if not lit:
        raise KesclError(f"{path}: every cell holds 0, so the table has no BRDF value at all; it "
                         "is empty or damaged.")


def read_aniso(path: str | os.PathLike) -> AnisoTable:
    """Read an anisotropic table; rgb is a read-only float32 memory map (tables reach 6 GB)."""
    shape, reciprocal = read_aniso_header(path)
    _scan_file(Path(path), shape)
    rgb = np.memmap(path, dtype="<f4", mode="r", offset=HEADER_BYTES, shape=shape + (3,))
    return AnisoTable(rgb=rgb, reciprocal=reciprocal, meta={"format": "aniso", "path": str(path)},
                      sampling=read_sampling(path))


def describe(path: Path) -> str:
    t = read_aniso(path)
    valid = t.valid
    lines = [f"{path}: anisotropic 4D BRDF table, MoonRay layout ({path.stat().st_size:,} bytes)",
             f"  dimensions (theta_h, phi_h, theta_d, phi_d): {t.shape}",
             f"  reciprocal: {'yes (phi_d over 0..180 deg)' if t.reciprocal else 'no (phi_d over 0..360 deg)'}",
             f"  sampled at: {'bin lower edges (MoonRay)' if t.sampling == LOWER_EDGE else 'bin centres (' + sidecar_path(path).name + ')'}",
             f"  cells above the horizon: {int(valid.sum()) * t.shape[1]:,} of {math.prod(t.shape):,}"]
    # channel statistics over a few phi_h bins: the whole table can be 6 GB
    ks = np.unique(np.linspace(0, t.shape[1] - 1, min(8, t.shape[1])).astype(int))
    sample = np.concatenate([np.asarray(t.rgb[:, k])[valid] for k in ks])
    lines.append(f"  channel statistics over {len(ks)} phi_h bins:")
    lines += [f"  {name}: min {sample[:, c].min():.4g}, max {sample[:, c].max():.4g}, "
              f"mean {sample[:, c].mean():.4g} 1/sr" for c, name in enumerate("RGB")]
    return "\n".join(lines)


def moonray_fractional_indices(table: AnisoTable, wi, wo):
    """MoonRay's floating-point bin indices (u_th, u_ph, u_td, u_pd) of direction pairs, and
    where the pair is usable (MoonRay's black rule).

    The index maps are MoonRay's: u_th = sqrt(theta_h / (pi/2)) (n - 1e-3),
    u_ph = phi_h / 2pi (n - 1e-3) after phi_h += 2pi when negative, u_td and u_pd
    likewise. Black: |wi + wo|^2 <= 1e-6 (computeNormalizedHalfVector fails) or
    h_z < FLT_EPSILON. Indices are clipped to [0, n - 1e-3] (MoonRay asserts instead).
    """
    from kescl import geometry as geo

    wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
    wo = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
    s = wi + wo
    length_sq = np.einsum("ij,ij->i", s, s)
    with np.errstate(invalid="ignore", divide="ignore"):  # unusable pairs are masked below
        h_z = s[:, 2] / np.sqrt(length_sq)
        usable = (length_sq > MOONRAY_HALF_VECTOR_MIN_SQ) & (h_z >= MOONRAY_HALF_VECTOR_EPSILON)
        th, ph, td, pd = (np.nan_to_num(a) for a in geo.dirs_to_half_diff(wi, wo))
    n_th, n_ph, n_td, n_pd = table.shape
    span = np.pi if table.reciprocal else 2.0 * np.pi
    ph = np.where(ph < 0, ph + 2.0 * np.pi, ph)
    pd = np.where(pd < 0, pd + span, pd)
    eps = MOONRAY_INDEX_EPSILON
    u = [np.sqrt(np.maximum(th, 0.0) / (0.5 * np.pi)) * (n_th - eps),
         ph / (2.0 * np.pi) * (n_ph - eps),
         td / (0.5 * np.pi) * (n_td - eps),
         pd / span * (n_pd - eps)]
    return [np.clip(x, 0.0, n - eps) for x, n in zip(u, table.shape)], usable


def moonray_indices(table: AnisoTable, wi, wo):
    """MoonRay's integer bin indices (i, k, j, m) of direction pairs, and where the pair is
    usable: the truncated :func:`moonray_fractional_indices`."""
    u, usable = moonray_fractional_indices(table, wi, wo)
    idx = [np.clip(x.astype(np.int64), 0, n - 1) for x, n in zip(u, table.shape)]
    return tuple(idx), usable


INTERPOLATIONS = ("constant", "linear-phi-h", "quadrilinear")


def lookup(table: AnisoTable, wi, wo, interp: str = "constant") -> np.ndarray:
    """MoonRay's getBsdf: (N, 3) in 1/sr at unit direction pairs (N, 3).

    ``interp`` is MoonRay's Interpolation: "constant" reads the bin the pair falls
    in; "linear-phi-h" blends bin k and k + 1 (wrapping) by the fractional phi_h
    index; "quadrilinear" blends all 16 neighbours, the next theta_h and theta_d
    bins clamped to the last, the next phi_h and phi_d bins wrapping to 0. The
    weights treat sample k as sitting at index k exactly: the lower edge of its
    bin. Unusable pairs (see :func:`moonray_fractional_indices`) return 0.
    """
    if interp not in INTERPOLATIONS:
        raise KesclError(f"interpolation '{interp}' is not one of {', '.join(INTERPOLATIONS)}.")
    u, usable = moonray_fractional_indices(table, wi, wo)
    n_th, n_ph, n_td, n_pd = table.shape
    base = [np.clip(x.astype(np.int64), 0, n - 1) for x, n in zip(u, table.shape)]
    if interp == "constant":
        rgb = np.asarray(table.rgb[tuple(base)], dtype=np.float64)
        return np.where(usable[:, None], rgb, 0.0)
    frac = [x - b for x, b in zip(u, base)]
    nxt = [np.minimum(base[0] + 1, n_th - 1), (base[1] + 1) % n_ph,
           np.minimum(base[2] + 1, n_td - 1), (base[3] + 1) % n_pd]
    blended = [1] if interp == "linear-phi-h" else [0, 1, 2, 3]
    out = np.zeros((len(usable), 3))
    for corner in range(1 << len(blended)):
        idx, weight = list(base), np.ones(len(usable))
        for bit, axis in enumerate(blended):
            if corner >> bit & 1:
                idx[axis] = nxt[axis]
                weight = weight * frac[axis]
            else:
                weight = weight * (1.0 - frac[axis])
        out += weight[:, None] * np.asarray(table.rgb[tuple(idx)], dtype=np.float64)
    return np.where(usable[:, None], out, 0.0)
