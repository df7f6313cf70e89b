"""Converting between the table formats kescl reads and writes (`kescl convert`).

Formats: MERL isotropic ``.binary`` (formats/merl.md), the anisotropic 4D
table ``.bsdf`` / ``.aniso`` (formats/merl-aniso.md) and the EXR table
``.exr`` (formats/exr-table.md), plus EXR slice images (write only). A
conversion that would lose information is refused unless the option that
accepts the loss is given, and the report says what was lost:

* anisotropic -> isotropic averages over the fabric rotation phi_h (``isotropize``);
* float64 MERL values that float32 cannot hold exactly -> EXR (``allow_rounding``);
* half pixels are rounding by request and are reported as such.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.tabulate import IsoTable
from kescl.tabulate_aniso import AnisoTable, aniso_bin_centers

SUFFIXES = {".binary": "merl", ".bsdf": "aniso", ".aniso": "aniso", ".exr": "exr"}
FORMATS = ("merl", "aniso", "exr", "slices")
DEFAULT_PHI_H_BINS = 360


def format_of(path: str | os.PathLike, to: str | None = None) -> str:
    """The format named by ``to``, else by the file's suffix."""
    if to:
        if to not in FORMATS:
            raise KesclError(f"unknown table format '{to}'; choose from {', '.join(FORMATS)}.")
        return to
    suffix = Path(path).suffix.lower()
    try:
        return SUFFIXES[suffix]
    except KeyError:
        raise KesclError(f"cannot tell the table format of '{path}' from its extension; use "
                         f"{', '.join(sorted(SUFFIXES))} or --to.") from None


def read_table(path: str | os.PathLike):
    """Any table kescl reads, by suffix: an IsoTable or an AnisoTable."""
    from kescl.io.aniso import read_aniso
    from kescl.io.exr import read_exr_table
    from kescl.io.merl import read_merl

    fmt = format_of(path)
    if not Path(path).exists():
        raise KesclError(f"{path}: no such file.")
    return {"merl": read_merl, "aniso": read_aniso, "exr": read_exr_table}[fmt](path)


def isotropize(table: AnisoTable) -> IsoTable:
    """The rotation average of an anisotropic table (midpoint rule over its phi_h bins).

    A non-reciprocal table's phi_d and phi_d + pi halves are averaged too, so the
    result spans phi_d over [0, pi) as the MERL format does.
    """
    n_th, _, n_td, n_pd = table.shape
    n_iso = n_pd if table.reciprocal else n_pd // 2
    rgb = np.empty((n_th, n_td, n_iso, 3))
    for i, slab in enumerate(table.rgb):  # one theta_h slab at a time (tables are mapped)
        mean = np.asarray(slab, dtype=np.float64).mean(axis=0)
        rgb[i] = mean if table.reciprocal else 0.5 * (mean[:, :n_iso] + mean[:, n_iso:])
    th, td, pd = geo.merl_bin_centers((n_th, n_td, n_iso))
    valid = geo.above_horizon_mask(th, td, pd)
    rgb[~valid] = 0.0
    meta = {**table.meta, "isotropized_from": table.meta.get("path", "anisotropic table")}
    return IsoTable(rgb=rgb, valid=valid, meta=meta)


def anisotropize(table: IsoTable, n_phi_h: int = DEFAULT_PHI_H_BINS) -> AnisoTable:
    """An isotropic table as a (reciprocal) anisotropic one: the same at every phi_h.

    The result is a read-only broadcast view, so it costs no memory until written.
    """
    if n_phi_h < 1:
        raise KesclError(f"--phi-h-bins must be at least 1, got {n_phi_h}.")
    n_th, n_td, n_pd = table.shape
    rgb = np.where(table.valid[..., None], table.rgb, 0.0).astype(np.float32)
    view = np.broadcast_to(rgb[:, None], (n_th, n_phi_h, n_td, n_pd, 3))
    return AnisoTable(rgb=view, reciprocal=True, meta=dict(table.meta))


def _float32_exact(rgb: np.ndarray) -> bool:
    """True when float32 holds every value to within the float64 rounding of a MERL read."""
    r32 = rgb.astype(np.float32).astype(np.float64)
    return bool(np.all(np.abs(r32 - rgb) <= 4.0 * np.spacing(np.abs(rgb))))


def convert(src: str | os.PathLike, dst: str | os.PathLike, to: str | None = None, *,
            isotropize_ok: bool = False, allow_rounding: bool = False, pixel_type: str = "float",
            compression: str = "zip", phi_h_bins: int = DEFAULT_PHI_H_BINS,
            phi_d_deg=(90.0,), phi_h_deg=(0.0, 45.0, 90.0, 135.0)) -> str:
    """Convert table ``src`` to ``dst`` (format by ``to`` or suffix); returns a one-line report."""
    from kescl.io.aniso import write_aniso_table
    from kescl.io.exr import write_exr_slices, write_exr_table
    from kescl.io.merl import write_merl

    src, dst = Path(src), Path(dst)
    out_fmt = format_of(dst, to)
    if src.resolve() == dst.resolve():
        raise KesclError(f"{dst}: the output would overwrite the input; choose another name.")
    table = read_table(src)
    aniso_in = isinstance(table, AnisoTable)
    kind = "anisotropic" if aniso_in else "isotropic"
    notes = []

    if out_fmt == "merl" and aniso_in:
        if not isotropize_ok:
            raise KesclError(f"{src} is anisotropic and a MERL table is isotropic: converting "
                             "averages the BRDF over the fabric's rotation phi_h, losing the "
                             "anisotropy; add --isotropize to accept that.")
        n_phi_h = table.shape[1]
        table = isotropize(table)
        notes.append(f"averaged over {n_phi_h} phi_h bins")
    if out_fmt == "aniso" and not aniso_in:
        geometric = aniso_bin_centers((table.shape[0], 1) + table.shape[1:])
        mask = geo.above_horizon_mask(geometric[0], geometric[2], geometric[3])
        marked = int((mask & ~table.valid).sum())
        table = anisotropize(table, phi_h_bins)
        notes.append(f"the isotropic table repeated over {phi_h_bins} phi_h bins")
        if marked:
            notes.append(f"{marked:,} cells the source marks invalid above the horizon hold 0")
    if out_fmt in ("exr", "slices") and pixel_type == "float" and not aniso_in:
        if not _float32_exact(table.rgb[table.valid]):
            if not allow_rounding:
                raise KesclError(f"{src} holds float64 values that float32 EXR pixels cannot hold "
                                 "exactly; add --allow-rounding to round them to float32.")
            notes.append("float64 values rounded to float32")
    if out_fmt in ("exr", "slices") and pixel_type == "half":
        notes.append("values rounded to half")

    if out_fmt == "merl":
        write_merl(dst, table)
    elif out_fmt == "aniso":
        write_aniso_table(dst, table)
    elif out_fmt == "exr":
        write_exr_table(dst, table, pixel_type, compression)
    else:
        parts = write_exr_slices(dst, table, phi_d_deg, phi_h_deg, pixel_type, compression)
        notes.append(f"{len(parts)} slice(s): {'; '.join(parts)}")
    shape = "x".join(map(str, table.shape))
    report = f"wrote {dst} ({out_fmt}, {shape}) from {src} ({kind})"
    return report + (": " + ", ".join(notes) if notes else "")



TABULATE_FORMATS = ("merl", "aniso", "exr", "exr-aniso")


def parse_shape(text: str | None, n: int, what: str):
    """'90,360,90,180' -> (90, 360, 90, 180); None -> None."""
    if text is None:
        return None
    try:
        dims = tuple(int(x) for x in str(text).replace("x", ",").split(","))
    except ValueError:
        raise KesclError(f"--shape '{text}' is not {n} comma-separated integers.") from None
    if len(dims) != n:
        raise KesclError(f"--shape for {what} takes {n} integers, got {len(dims)} ('{text}').")
    return dims


def tabulate_model(model, path: str | os.PathLike, fmt: str | None = None, *, shape=None,
                   azimuths: int | None = None, precision: str = "float32", reciprocal: bool = True,
                   pixel_type: str = "float", compression: str = "zip",
                   show_progress: bool = True) -> str:
    """Tabulate ``model`` into ``path`` in format ``fmt`` (default: by suffix); returns a report.

    ``merl`` and ``exr`` are isotropic tables (the rotation average over
    ``azimuths`` turns), ``aniso`` streams the 4D table, ``exr-aniso`` is the
    4D table as EXR (built in memory: mind the size at full resolution).
    """
    from kescl.io.aniso import write_aniso
    from kescl.io.exr import write_exr_table
    from kescl.io.merl import write_merl
    from kescl.tabulate import tabulate_iso
    from kescl.tabulate_aniso import MOONRAY_SHAPE, symmetry_savings, tabulate_aniso

    fmt = fmt or format_of(path)
    if fmt not in TABULATE_FORMATS:
        raise KesclError(f"tabulate writes {', '.join(TABULATE_FORMATS)}, not '{fmt}'.")
    if fmt in ("merl", "exr"):  # azimuths None: the count the model's lobe needs
        table = tabulate_iso(model, azimuths, precision, shape=tuple(shape or geo.MERL_SHAPE),
                             show_progress=show_progress)
        if fmt == "merl":
            write_merl(path, table)
        else:
            write_exr_table(path, table, pixel_type, compression)
        return (f"wrote {path} ({fmt}, isotropic {'x'.join(map(str, table.shape))}, "
                f"{int(table.valid.sum()):,} cells above the horizon, {table.meta['n_azimuth']} rotations averaged)")
    shape = tuple(shape or MOONRAY_SHAPE)
    if fmt == "aniso":
        stats = write_aniso(path, model, shape, reciprocal, precision, show_progress)
    else:
        write_exr_table(path, tabulate_aniso(model, shape, reciprocal, precision, show_progress),
                        pixel_type, compression)
        stats = symmetry_savings(model, shape, reciprocal)
    return (f"wrote {path} ({fmt}, anisotropic {'x'.join(map(str, shape))}, "
            f"{stats['computed']:,} of {stats['cells']:,} cells computed "
            f"({100 * stats['fraction']:.1f}%), the rest by symmetry or below the horizon)")
