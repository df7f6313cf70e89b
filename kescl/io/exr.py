"""BRDF tables as OpenEXR images, and 2D slices for image viewers (spec: formats/exr-table.md).

A table file is one scanline part with channels R, G, B (float32 or half).
The table's C-order array is the image: the fastest axis (phi_d) runs along x,
every other axis down the image (theta_h slowest), so a viewer shows a column
of theta_d x phi_d blocks, one per theta_h (and phi_h) bin. ``kescl:*`` header
attributes describe the whole parameterisation, so the file explains itself.

An isotropic table marks cells below the horizon with -1 in all three
channels (the MERL convention, kept so MERL -> EXR -> MERL is exact); an
anisotropic table stores them as 0, as MoonRay's format does.

A slice file is a multi-part image, one part per (phi_h, phi_d) choice, each
a theta_d (x) by theta_h (y) picture of the BRDF with 0 below the horizon.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
from pathlib import Path

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError
from kescl.fileio import atomic_write
from kescl.tables import (CENTRE, SAMPLINGS, AnisoTable, IsoTable, aniso_sample_angles,
                          check_shape)

FORMAT = "kescl-brdf-table"
SLICE_FORMAT = "kescl-brdf-slices"
VERSION = 1
BELOW_HORIZON = -1.0  # isotropic tables only
HALF_MAX = 65504.0
PIXEL_TYPES = ("float", "half")
COMPRESSIONS = ("zip", "piz")
AXES = {"isotropic": ("theta_h", "theta_d", "phi_d"),
        "anisotropic": ("theta_h", "phi_h", "theta_d", "phi_d")}
SIZE_ATTRS = {"theta_h": "kescl:nThetaH", "phi_h": "kescl:nPhiH",
              "theta_d": "kescl:nThetaD", "phi_d": "kescl:nPhiD"}


def _compression(name: str):
    import OpenEXR

    try:
        return {"zip": OpenEXR.ZIP_COMPRESSION, "piz": OpenEXR.PIZ_COMPRESSION}[name]
    except KeyError:
        raise KesclError(f"EXR compression '{name}' is not offered; choose "
                         f"{' or '.join(COMPRESSIONS)}.") from None


def _pixels(values: np.ndarray, pixel_type: str, where: str) -> np.ndarray:
    if pixel_type == "float":
        return np.ascontiguousarray(values, dtype=np.float32)
    if pixel_type == "half":
        peak = float(np.max(values, initial=0.0))
        if peak > HALF_MAX:
            raise KesclError(f"{where}: the table peaks at {peak:.6g} 1/sr, beyond half's largest "
                             f"value {HALF_MAX:g}; write it as float.")
        return np.ascontiguousarray(values, dtype=np.float16)
    raise KesclError(f"EXR pixel type '{pixel_type}' is not offered; choose float or half.")


def _mapping_attrs(kind: str, reciprocal: bool, sampling: str = CENTRE) -> dict:
    # bin i of n sits at index variable u = i + 0.5 (centres) or u = i (lower edges)
    u = (lambda i: f"({i} + 0.5)") if sampling == CENTRE else (lambda i: i)
    attrs = {
        "kescl:thetaHMapping": f"bin i of n samples theta_h = ({u('i')} / n)^2 * 90 deg; a direction "
                               "pair looks up i = floor(sqrt(theta_h / 90 deg) * n) (MERL, MoonRay)",
        "kescl:thetaDMapping": f"bin j of n samples theta_d = {u('j')} / n * 90 deg",
        "kescl:phiDMapping": (f"bin m of n samples phi_d = {u('m')} / n * 180 deg; phi_d and "
                              "phi_d + 180 deg are the same cell (reciprocity)") if reciprocal else
                             f"bin m of n samples phi_d = {u('m')} / n * 360 deg",
        "kescl:halfDiff": "Rusinkiewicz: h = normalize(wi + wo), theta_h = acos(h_z), phi_h = "
                          "atan2(h_y, h_x); d = wi rotated by -phi_h about z, then by -theta_h about "
                          "y; theta_d = acos(d_z), phi_d = atan2(d_y, d_x)",
        "kescl:frame": "fabric frame: x = weft, y = warp, z = surface normal",
        "kescl:units": "BRDF in 1/sr, not multiplied by any cosine",
        "kescl:reciprocal": int(bool(reciprocal)),
    }
    if kind == "anisotropic":
        attrs["kescl:phiHMapping"] = (f"bin k of n samples phi_h = {u('k')} / n * 360 deg, from "
                                      "the weft toward the warp")
        attrs["kescl:sampling"] = sampling
    return attrs


def table_kind(table) -> str:
    if isinstance(table, AnisoTable):
        return "anisotropic"
    if isinstance(table, IsoTable):
        return "isotropic"
    raise TypeError(f"not a kescl table: {type(table).__name__}")


def table_header(table, pixel_type: str = "float", compression: str = "zip") -> dict:
    """The EXR header (kescl:* attributes included) describing ``table``."""
    import OpenEXR

    kind = table_kind(table)
    reciprocal = table.reciprocal if kind == "anisotropic" else True
    axes = AXES[kind]
    header = {
        "compression": _compression(compression),
        "type": OpenEXR.scanlineimage,
        "kescl:format": FORMAT,
        "kescl:version": VERSION,
        "kescl:kind": kind,
        "kescl:axes": list(axes),
        "kescl:layout": (f"C-order array ({', '.join(axes)}, RGB): image x = {axes[-1]} index, "
                         f"image y = flat index of ({', '.join(axes[:-1])}), {axes[0]} slowest"),
        "kescl:belowHorizon": ("-1 in R, G and B" if kind == "isotropic" else
                               "0 (cells whose wi or wo is below the surface)"),
        "kescl:spec": "formats/exr-table.md",
        **{SIZE_ATTRS[a]: int(n) for a, n in zip(axes, table.shape)},
        **_mapping_attrs(kind, reciprocal, getattr(table, "sampling", CENTRE)),
    }
    source = table.meta.get("model") or table.meta.get("source")
    if source:
        header["kescl:source"] = str(source)
    if "grazing_cap" in table.meta:  # the model was made renderable (kescl/energy.py)
        header["kescl:grazingCap"] = float(table.meta["grazing_cap"])
        header["kescl:specularFactor"] = [float(x) for x in table.meta["specular_factor"]]
    if table.meta.get("n_azimuth"):  # an isotropic table's rotation average (provenance)
        header["kescl:azimuths"] = int(table.meta["n_azimuth"])
    header["comment"] = (f"kescl {kind} BRDF table {'x'.join(map(str, table.shape))} "
                         f"({', '.join(axes)}), RGB in 1/sr; see the kescl:* attributes")
    return header


def write_exr_table(path: str | os.PathLike, table, pixel_type: str = "float",
                    compression: str = "zip") -> None:
    """Write an IsoTable or AnisoTable as an EXR table image, atomically."""
    import OpenEXR

    kind = table_kind(table)
    header = table_header(table, pixel_type, compression)
    if kind == "isotropic":
        values = np.where(table.valid[..., None], table.rgb, BELOW_HORIZON)
    else:
        values = table.rgb
    n_x = table.shape[-1]
    image = _pixels(np.asarray(values).reshape(-1, n_x, 3), pixel_type, str(path))
    channels = {c: np.ascontiguousarray(image[..., n]) for n, c in enumerate("RGB")}
    with atomic_write(path, "wb") as fh:
        OpenEXR.File(header, channels).write(fh)


def _open(path: Path, header_only: bool = False):
    import OpenEXR

    if not path.exists():
        raise KesclError(f"{path}: no such file.")
    try:
        ok = OpenEXR.isOpenExrFile(str(path))
    except Exception:
        ok = False
    if not ok:
        raise KesclError(f"{path}: not an OpenEXR file (the magic number is missing).")
    try:
        with _quiet():
            f = OpenEXR.File(str(path), separate_channels=True, header_only=header_only)
    except Exception as exc:
        raise KesclError(f"{path}: the EXR file cannot be read ({exc}); it is truncated or damaged.") from None
    if not f.parts:  # the binding reports undecodable scanlines by printing and dropping the part
        raise KesclError(f"{path}: the EXR file's scanlines cannot be decoded (some are missing or "
                         "damaged); it is truncated or damaged.")
    return f


def read_rgb_image(path: str | os.PathLike) -> np.ndarray:
    """Any scanline EXR's R, G, B channels (or Y as grey) as float64 (H, W, 3), decoded quietly
    and refused in one sentence when it cannot be (an environment map, for `render --env`)."""
    path = Path(path)
    with _quiet():
        channels = _open(path).channels()
    if all(c in channels for c in "RGB"):
        planes = [channels[c].pixels for c in "RGB"]
    elif "Y" in channels:
        planes = [channels["Y"].pixels] * 3
    else:
        raise KesclError(f"{path}: the EXR image has no R, G, B (or Y) channels.")
    return np.stack(planes, axis=-1).astype(np.float64)


@contextlib.contextmanager
def _quiet():
    """Silence what OpenEXR prints (Python's stdout, and the C library's stderr) while it
    decodes: kescl reports a failure as its own one sentence instead."""
    sys.stdout.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


EXR_MAGIC = b"\x76\x2f\x31\x01"
# The largest EXR table kescl reads: as many cells as MoonRay's anisotropic table
# holds at most (its reader's 32-bit float count); float32 RGB, 8.6 GB.
MAX_CELLS = (2**31 - 1) // 3


def sniff(path: Path) -> str | None:
    """The kescl:format of a kescl EXR file (FORMAT or SLICE_FORMAT), else None; never raises."""
    try:
        with open(path, "rb") as fh:
            if fh.read(4) != EXR_MAGIC:
                return None
        import OpenEXR

        fmt = OpenEXR.File(str(path), header_only=True).header().get("kescl:format")
    except Exception:  # a damaged file is simply not recognised; its reader says why
        return None
    return fmt if fmt in (FORMAT, SLICE_FORMAT) else None


def read_exr_header(path: str | os.PathLike) -> dict:
    """The header of a kescl EXR (table or slices), after checking it is one."""
    path = Path(path)
    header = _open(path, header_only=True).header()
    fmt = header.get("kescl:format")
    if fmt not in (FORMAT, SLICE_FORMAT):
        raise KesclError(f"{path}: an EXR image, but not a kescl table (no kescl:format attribute); "
                         "kescl reads only the EXR tables it describes in formats/exr-table.md.")
    if header.get("kescl:version") != VERSION:
        raise KesclError(f"{path}: kescl EXR version {header.get('kescl:version')!r} is not supported "
                         f"(this kescl reads version {VERSION}).")
    if fmt == SLICE_FORMAT and header.get("kescl:tableKind") not in AXES:
        raise KesclError(f"{path}: a kescl slice image whose kescl:tableKind is "
                         f"{header.get('kescl:tableKind')!r}, not 'isotropic' or 'anisotropic'; the "
                         "file is damaged.")
    if fmt == FORMAT:
        kind = header.get("kescl:kind")
        if not isinstance(kind, str) or kind not in AXES:
            raise KesclError(f"{path}: kescl:kind is {kind!r}, not 'isotropic' or 'anisotropic'.")
        axes = header.get("kescl:axes")
        if axes is None or [str(a) for a in axes] != list(AXES[kind]):
            raise KesclError(f"{path}: kescl:axes is {'missing' if axes is None else repr(axes)}, but "
                             f"an {kind} kescl table lists its axes as {', '.join(AXES[kind])}.")
    return header


def read_exr_table(path: str | os.PathLike):
    """Read a kescl EXR table into an IsoTable or AnisoTable (rgb float64 / float32)."""
    path = Path(path)
    header = read_exr_header(path)
    if header["kescl:format"] == SLICE_FORMAT:
        raise KesclError(f"{path}: a slice image (kescl:format {SLICE_FORMAT}), made for viewing; "
                         "it does not hold the whole table and cannot be read back as one.")
    kind = header["kescl:kind"]
    sizes = [header.get(SIZE_ATTRS[a]) for a in AXES[kind]]
    if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in sizes):
        raise KesclError(f"{path}: the size attributes "
                         f"{', '.join(SIZE_ATTRS[a] for a in AXES[kind])} are missing or not "
                         "integers.")
    shape = tuple(int(n) for n in sizes)
    if any(n < 1 for n in shape):
        raise KesclError(f"{path}: table dimensions {shape} are not positive.")
    if math.prod(shape) > MAX_CELLS:
        raise KesclError(f"{path}: table dimensions {shape} make {math.prod(shape):,} cells, more than "
                         f"the {MAX_CELLS:,} kescl reads; the header is damaged.")
    flag = header.get("kescl:reciprocal", 1)
    if flag not in (0, 1) or isinstance(flag, float):
        raise KesclError(f"{path}: kescl:reciprocal is {flag!r}, not 0 or 1.")
    reciprocal = bool(flag)
    if kind == "anisotropic":
        check_shape(shape, reciprocal)
    data_window = header.get("dataWindow")
    if data_window is not None:
        (x0, y0), (x1, y1) = (tuple(int(v) for v in corner) for corner in data_window)
        if (x1 - x0 + 1, y1 - y0 + 1) != (shape[-1], math.prod(shape[:-1])):
            raise KesclError(f"{path}: the image is {x1 - x0 + 1} x {y1 - y0 + 1} pixels, but "
                             f"dimensions {shape} need {shape[-1]} x {math.prod(shape[:-1])}.")
    f = _open(path)
    channels = f.channels()
    if sorted(channels) != ["B", "G", "R"]:
        raise KesclError(f"{path}: the channels are {', '.join(sorted(channels)) or 'none'}; a kescl "
                         "table holds exactly R, G and B.")
    planes = [channels[c].pixels for c in "RGB"]
    expected = (int(np.prod(shape[:-1])), shape[-1])
    if any(p.shape != expected for p in planes):
        raise KesclError(f"{path}: the image is {planes[0].shape[1]} x {planes[0].shape[0]} pixels, "
                         f"but dimensions {shape} need {expected[1]} x {expected[0]}.")
    rgb = np.stack(planes, axis=-1).reshape(shape + (3,))
    if not np.all(np.isfinite(rgb)):
        raise KesclError(f"{path}: the table holds NaN or Inf values; it is damaged.")
    meta = {"format": "exr", "path": str(path), "source": header.get("kescl:source", "")}
    if kind == "isotropic":
        rgb = rgb.astype(np.float64)
        marker = np.all(rgb == BELOW_HORIZON, axis=-1)
        if np.any(rgb[~marker] < 0):
            raise KesclError(f"{path}: the table holds negative values other than the "
                             "below-horizon marker (-1 in R, G and B); it is damaged.")
        if marker.all():
            raise KesclError(f"{path}: every cell holds the below-horizon marker, so the table has "
                             "no BRDF value at all; it is damaged or empty.")
        rgb[marker] = 0.0
        return IsoTable(rgb=rgb, valid=~marker, meta=meta)
    if np.any(rgb < 0):
        raise KesclError(f"{path}: the anisotropic table holds negative values, which no BRDF "
                         "has; it is damaged.")
    sampling = header.get("kescl:sampling", CENTRE)  # files from before the attribute: centres
    if sampling not in SAMPLINGS:
        raise KesclError(f"{path}: kescl:sampling is {sampling!r}, not {' or '.join(SAMPLINGS)}.")
    return AnisoTable(rgb=rgb.astype(np.float32), reciprocal=reciprocal, meta=meta, sampling=sampling)


def _nearest_bin(angle_deg: float, n: int, span_deg: float, what: str) -> int:
    if not (0.0 <= angle_deg < span_deg):
        raise KesclError(f"{what} = {angle_deg:g} deg is outside [0, {span_deg:g}).")
    return min(int(angle_deg / span_deg * n), n - 1)


def write_exr_slices(path: str | os.PathLike, table, phi_d_deg=(90.0,), phi_h_deg=(0.0, 45.0, 90.0, 135.0),
                     pixel_type: str = "float", compression: str = "zip") -> list[str]:
    """Write theta_d (x) by theta_h (y) pictures at chosen phi_d (and phi_h) as a multi-part EXR.

    Each angle picks the bin it falls in; the part name and its kescl:* attributes
    give the bin's own sample angle. Returns the part names.
    """
    import OpenEXR

    kind = table_kind(table)
    reciprocal = table.reciprocal if kind == "anisotropic" else True
    if kind == "anisotropic":
        th, ph, td, pd = aniso_sample_angles(table.shape, reciprocal, table.sampling)
    else:
        th, td, pd = geo.merl_bin_centers(table.shape)
        ph, phi_h_deg = None, (None,)
    span_pd = 180.0 if reciprocal else 360.0
    parts, names = [], []
    for a_h in phi_h_deg:
        k = None if a_h is None else _nearest_bin(float(a_h), table.shape[1], 360.0, "phi_h")
        for a_d in phi_d_deg:
            m = _nearest_bin(float(a_d), table.shape[-1], span_pd, "phi_d")
            if k is None:
                image = np.where(table.valid[:, :, m, None], table.rgb[:, :, m], 0.0)
            else:
                image = np.asarray(table.rgb[:, k, :, m])
            name = f"phi_d={np.degrees(pd[m]):.2f}"
            header = {
                "compression": _compression(compression), "type": OpenEXR.scanlineimage,
                "kescl:format": SLICE_FORMAT, "kescl:version": VERSION, "kescl:kind": "slice",
                "kescl:tableKind": kind,
                "kescl:layout": "image x = theta_d bin, image y = theta_h bin (row 0 = theta_h 0)",
                "kescl:phiDDeg": float(np.degrees(pd[m])), "kescl:phiDBin": int(m),
                "kescl:thetaHDeg": [float(x) for x in np.degrees(th)],
                "kescl:thetaDDeg": [float(x) for x in np.degrees(td)],
                "kescl:belowHorizon": "0", "kescl:spec": "formats/exr-table.md",
                **_mapping_attrs(kind, reciprocal, getattr(table, "sampling", CENTRE)),
            }
            if k is not None:
                name = f"phi_h={np.degrees(ph[k]):.2f},{name}"
                header.update({"kescl:phiHDeg": float(np.degrees(ph[k])), "kescl:phiHBin": int(k)})
            pix = _pixels(image, pixel_type, str(path))
            channels = {c: np.ascontiguousarray(pix[..., n]) for n, c in enumerate("RGB")}
            parts.append(OpenEXR.Part(header, channels, name))
            names.append(name)
    with atomic_write(path, "wb") as fh:
        OpenEXR.File(parts).write(fh)
    return names


def slices_note(names: list[str]) -> str:
    return f"{len(names)} slice(s): {'; '.join(names)}"


def describe(path: Path) -> str:
    """`kescl info` on a kescl EXR table or slice image."""
    header = read_exr_header(path)
    if header["kescl:format"] == SLICE_FORMAT:
        parts = _open(path, header_only=True).parts
        return "\n".join([f"{path}: kescl EXR slice image ({header.get('kescl:tableKind')} table), "
                          f"{len(parts)} part(s) of theta_d x theta_h pictures"]
                         + [f"  {p.name()}: {p.width()} x {p.height()}" for p in parts])
    t = read_exr_table(path)
    if header["kescl:kind"] == "isotropic":
        rgb = t.rgb[t.valid]
    else:
        rgb = np.asarray(t.rgb).transpose(0, 2, 3, 1, 4)[t.valid].reshape(-1, 3)
    lines = [f"{path}: kescl EXR {header['kescl:kind']} BRDF table ({path.stat().st_size:,} bytes, "
             f"{str(header['compression']).split('.')[-1].split('_')[0]} compression)",
             f"  dimensions ({', '.join(header['kescl:axes'])}): {t.shape}"]
    if header.get("kescl:source"):
        lines.append(f"  source: {header['kescl:source']}")
    if header.get("kescl:azimuths"):
        lines.append(f"  fabric rotations averaged: {header['kescl:azimuths']}")
    lines += [f"  {name}: min {rgb[:, c].min():.4g}, max {rgb[:, c].max():.4g}, "
              f"mean {rgb[:, c].mean():.4g} 1/sr" for c, name in enumerate("RGB")]
    return "\n".join(lines)
