"""`kescl info`: a human-readable account of any file kescl reads (tables by content, see kescl.io.registry)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

from kescl.errors import KesclError


def parameter_rows(model) -> list[tuple[str, str, str]]:
    """(name, value as text, meaning) of each parameter: the table `kescl info` and the report show."""
    rows = []
    for p in model.parameters():
        v = model.params[p.name]
        if p.choices:
            text = v
        elif p.size == 0:
            v = np.asarray(v)
            text = f"{len(v)} nodes, {v.min():.4g} .. {v.max():.4g}"
        elif p.size == 3:
            text = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        else:
            text = f"{v:.6g}"
        rows.append((p.name, text, p.doc))
    return rows


def describe_model(path: Path) -> str:
    from kescl.models import load_model

    m = load_model(path)
    lines = [f"{path}: kescl model file", f"  model: {m.name} ({m.summary})"]
    lines += [f"  {name:18s} {text:32s} {doc}" for name, text, doc in parameter_rows(m)]
    lines.append(f"  mirror-symmetric about the weft: {'yes' if m.mirror_symmetric else 'no'}")
    from kescl.tabulate import rotation_rule, rotations_for
    lines.append(f"  isotropic table: {rotations_for(m)} fabric rotations averaged ({rotation_rule(m)})")
    if hasattr(m, "poles"):
        poles = m.poles()
        lines.append("  KES poles (interpolant capped by pole_cap): "
                     + (", ".join(f"{t:g} deg" for t in poles) if len(poles) else "none"))
    from kescl.energy import energy

    lines.append("  " + energy(m).line())
    prov = getattr(m, "provenance", {})
    if prov:
        lines.append("  provenance: " + ", ".join(f"{k}={v}" for k, v in prov.items()
                                                 if not isinstance(v, (dict, list))))
    return "\n".join(lines)


def describe_capture(path: Path) -> str:
    from kescl.capture import describe_capture as describe

    return describe(path)


def describe_usd(path: Path) -> str:
    from kescl.usd import describe_layer

    return describe_layer(path)


# Files that are not tables, by suffix; tables are told by content through the format registry.
DESCRIBERS: dict[str, Callable[[Path], str]] = {
    ".json": describe_model,
    ".capture": describe_capture,
    ".usda": describe_usd,
    ".usdc": describe_usd,
    ".usd": describe_usd,
}


def describe(path: str | os.PathLike) -> str:
    from kescl.io import registry

    path = Path(path)
    if not path.exists():
        raise KesclError(f"{path}: no such file.")
    fn = DESCRIBERS.get(path.suffix.lower())
    if fn is not None:
        return fn(path)
    if not registry.by_suffix(path) and not any(f.sniff(path) for f in registry.FORMATS):
        raise KesclError(f"{path}: unknown file type '{path.suffix}'; kescl describes "
                         f"{', '.join(sorted(set(DESCRIBERS) | set(registry.suffixes())))} files.")
    return registry.detect(path).describe(path)
