"""What a preview renders: a model, or a table adapted to look like one (MERL, anisotropic, EXR)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from kescl import geometry as geo
from kescl.errors import KesclError


# --- BRDF sources ---------------------------------------------------------------------
#
# A table renders through the same shading pass as a model: each table class
# below duck-types the parts of kescl.models.Model that rendering uses
# (kernel_file, kernel_headers, pack, reference), its kernel file defines
# kescl_brdf as the table's own lookup, and reference() is the format's
# float64 NumPy lookup, so a table can be checked by eye against its model.

class MerlTableBRDF:
    """A MERL isotropic table: nearest bin by the canonical reader's index maps (kernels/table_merl.cl)."""

    kernel_file = "table_merl.cl"
    kernel_headers = ("table_angles.h",)

    def __init__(self, table, source: str = "table"):
        if table.shape != geo.MERL_SHAPE:
            raise KesclError(f"{source}: rendering reads isotropic tables of the MERL shape "
                             f"{geo.MERL_SHAPE}, this one is {table.shape}.")
        self.table = table
        self.source = source
        self.name = "merl-table"
        self._flat = np.where(table.valid[..., None], table.rgb, 0.0).reshape(-1, 3)

    def pack(self) -> np.ndarray:
        return self._flat.reshape(-1)

    def reference(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """float64 lookup (N, 3) in 1/sr (cells below the horizon read 0)."""
        th, _, td, pd = geo.dirs_to_half_diff(wi, wo)
        return self._flat[geo.merl_flat_index(th, td, pd)]


class AnisoTableBRDF:
    """An anisotropic 4D table: MoonRay's lookup for the table's sampling (kernels/table_aniso.cl),
    quadrilinear for lower-edge samples, nearest bin for centres (tables.aniso_interpolation)."""

    kernel_file = "table_aniso.cl"
    kernel_headers = ("table_angles.h",)
    HEADER = 8

    def __init__(self, table, source: str = "table"):
        from kescl.tables import aniso_interpolation

        self.table = table
        self.source = source
        self.name = "aniso-table"
        self.interpolation = aniso_interpolation(table.sampling)

    def pack(self) -> np.ndarray:
        head = np.zeros(self.HEADER)
        head[:4] = self.table.shape
        head[4] = math.pi if self.table.reciprocal else 2.0 * math.pi
        head[5] = self.interpolation == "quadrilinear"
        return np.concatenate([head, np.asarray(self.table.rgb, dtype=np.float64).reshape(-1)])

    def reference(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        from kescl.io.aniso import lookup
        return lookup(self.table, wi, wo, self.interpolation)


def _table_source(table, where: str):
    from kescl.tables import AnisoTable

    return (AnisoTableBRDF if isinstance(table, AnisoTable) else MerlTableBRDF)(table, where)


def load_source(source):
    """A model or a table to render: a Model, a table object, or a path to a model file (.json)
    or to a table in any format the registry marks renderable (told apart by content, read as
    `kescl info` reads it, so its reader's diagnosis stands)."""
    from kescl.models import Model
    from kescl.tables import AnisoTable, IsoTable

    if isinstance(source, (Model, MerlTableBRDF, AnisoTableBRDF)):
        return source
    if isinstance(source, (IsoTable, AnisoTable)):
        return _table_source(source, source.meta.get("path", "table"))
    path = Path(source)
    if not path.is_file():
        raise KesclError(f"{path}: no such model or table file; check the path.")
    if path.suffix.lower() == ".json":
        from kescl.models import load_model
        return load_model(path)
    from kescl.io import registry
    if not registry.by_suffix(path) and not any(f.sniff(path) for f in registry.FORMATS):
        raise KesclError(f"{path}: neither a model file (.json) nor a table kescl reads (its content "
                         f"and extension match none of {', '.join(registry.suffixes())}).")
    fmt = registry.detect(path)
    if not fmt.renderable:
        raise KesclError(f"{path}: a {fmt.title} cannot be rendered; render a model file (.json) or a "
                         "table.")
    return _table_source(registry.read_table(path), str(path))
