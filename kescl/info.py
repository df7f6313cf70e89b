"""`kescl info`: a human-readable account of any file kescl reads, chosen by suffix."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

from kescl.errors import KesclError


def describe_model(path: Path) -> str:
    from kescl.models import load_model

    m = load_model(path)
    lines = [f"{path}: kescl model file", f"  model: {m.name} ({m.summary})"]
    for p in m.schema:
        v = m.params[p.name]
        if p.size == 0:
            v = np.asarray(v)
            text = f"{len(v)} nodes, {v.min():.4g} .. {v.max():.4g}"
        elif p.size == 3:
            text = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        else:
            text = f"{v:.6g}"
        lines.append(f"  {p.name:18s} {text:32s} {p.doc}")
    lines.append(f"  mirror-symmetric about the weft: {'yes' if m.mirror_symmetric else 'no'}")
    from kescl.tabulate import rotation_rule, rotations_for
    lines.append(f"  isotropic table: {rotations_for(m)} fabric rotations averaged ({rotation_rule(m)})")
    if hasattr(m, "poles"):
        poles = m.poles()
        lines.append("  KES poles (interpolant capped by pole_cap): "
                     + (", ".join(f"{t:g} deg" for t in poles) if len(poles) else "none"))
    prov = getattr(m, "provenance", {})
    if prov:
        lines.append("  provenance: " + ", ".join(f"{k}={v}" for k, v in prov.items()
                                                 if not isinstance(v, (dict, list))))
    return "\n".join(lines)


def describe_merl(path: Path) -> str:
    from kescl.io.merl import read_merl

    t = read_merl(path)
    v = t.rgb[t.valid]
    lines = [f"{path}: MERL isotropic BRDF table ({path.stat().st_size:,} bytes)",
             f"  dimensions (theta_h, theta_d, phi_d): {t.shape}",
             f"  cells above the horizon: {int(t.valid.sum()):,} of {t.valid.size:,}"]
    for c, name in enumerate("RGB"):
        lines.append(f"  {name}: min {v[:, c].min():.4g}, max {v[:, c].max():.4g}, "
                     f"mean {v[:, c].mean():.4g} 1/sr")
    return "\n".join(lines)


def _channel_lines(values: np.ndarray) -> list[str]:
    return [f"  {name}: min {values[:, c].min():.4g}, max {values[:, c].max():.4g}, "
            f"mean {values[:, c].mean():.4g} 1/sr" for c, name in enumerate("RGB")]


def describe_aniso(path: Path) -> str:
    from kescl.io.aniso import read_aniso

    t = read_aniso(path)
    valid = t.valid
    lines = [f"{path}: anisotropic 4D BRDF table, MoonRay layout ({path.stat().st_size:,} bytes)",
             f"  dimensions (theta_h, phi_h, theta_d, phi_d): {t.shape}",
             f"  reciprocal: {'yes (phi_d over 0..180 deg)' if t.reciprocal else 'no (phi_d over 0..360 deg)'}",
             f"  cells above the horizon: {int(valid.sum()) * t.shape[1]:,} of {int(np.prod(t.shape)):,}"]
    # channel statistics over a few phi_h bins: the whole table can be 6 GB
    ks = np.unique(np.linspace(0, t.shape[1] - 1, min(8, t.shape[1])).astype(int))
    sample = np.concatenate([np.asarray(t.rgb[:, k])[valid] for k in ks])
    lines.append(f"  channel statistics over {len(ks)} phi_h bins:")
    return "\n".join(lines + _channel_lines(sample))


def describe_exr(path: Path) -> str:
    from kescl.io.exr import SLICE_FORMAT, read_exr_header, read_exr_table

    header = read_exr_header(path)
    if header["kescl:format"] == SLICE_FORMAT:
        import OpenEXR

        parts = OpenEXR.File(str(path)).parts
        return "\n".join([f"{path}: kescl EXR slice image ({header.get('kescl:tableKind')} table), "
                          f"{len(parts)} part(s) of theta_d x theta_h pictures"]
                         + [f"  {p.name()}: {p.width()} x {p.height()}" for p in parts])
    t = read_exr_table(path)
    rgb = t.rgb[t.valid] if header["kescl:kind"] == "isotropic" else None
    lines = [f"{path}: kescl EXR {header['kescl:kind']} BRDF table ({path.stat().st_size:,} bytes, "
             f"{str(header['compression']).split('.')[-1].split('_')[0]} compression)",
             f"  dimensions ({', '.join(header['kescl:axes'])}): {t.shape}"]
    if header.get("kescl:source"):
        lines.append(f"  source: {header['kescl:source']}")
    if header.get("kescl:azimuths"):
        lines.append(f"  fabric rotations averaged: {header['kescl:azimuths']}")
    if rgb is None:
        rgb = np.asarray(t.rgb).transpose(0, 2, 3, 1, 4)[t.valid].reshape(-1, 3)
    return "\n".join(lines + _channel_lines(rgb))


def describe_capture(path: Path) -> str:
    from kescl.capture import describe_capture as describe

    return describe(path)


# suffix -> describer; later formats register here.
DESCRIBERS: dict[str, Callable[[Path], str]] = {
    ".json": describe_model,
    ".binary": describe_merl,
    ".capture": describe_capture,
    ".bsdf": describe_aniso,
    ".aniso": describe_aniso,
    ".exr": describe_exr,
}


def describe(path: str | os.PathLike) -> str:
    path = Path(path)
    if not path.exists():
        raise KesclError(f"{path}: no such file.")
    fn = DESCRIBERS.get(path.suffix.lower())
    if fn is None:
        raise KesclError(f"{path}: unknown file type '{path.suffix}'; kescl describes "
                         f"{', '.join(sorted(DESCRIBERS))} files.")
    return fn(path)
