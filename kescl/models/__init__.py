"""The model registry and model files (spec: formats/model.md)."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

from kescl.errors import KesclError
from kescl.fileio import atomic_write
from kescl.models.base import Model, Param
from kescl.models.ashikhmin import AshikhminShirley
from kescl.models.ggx import GGXAniso
from kescl.models.kes import KesMicrofacet, KesModel
from kescl.models.ward import WardAniso

MODEL_FORMAT = "kescl-model"
MODEL_VERSION = 1

MODELS: dict[str, type[Model]] = {m.name: m for m in (KesModel, KesMicrofacet, GGXAniso, WardAniso,
                                                      AshikhminShirley)}


def get_model_class(name: str, where: str = "model") -> type[Model]:
    try:
        return MODELS[name]
    except KeyError:
        raise KesclError(f"{where}: unknown model '{name}'; known models: "
                         f"{', '.join(sorted(MODELS))}.") from None


# A model file is a few kilobytes (a KES fit with its provenance: tens); anything far
# larger is not one, and is refused before it is parsed.
MAX_MODEL_BYTES = 16 * 2**20


def _param_schema(p: Param) -> dict:
    """A parameter's JSON type (its bounds are checked by the model, which names them)."""
    from kescl.schema import NUMBER, numbers

    if p.choices:
        return {"enum": list(p.choices)}
    if p.size == 1:
        return NUMBER
    if p.size == 3:
        return {"anyOf": [NUMBER, numbers(3)]}
    return {**numbers(), "minItems": 2}


@functools.lru_cache(maxsize=1)
def model_schema() -> dict:
    """The JSON Schema of a model file (formats/model.md), built from the registry's parameter tables."""
    per_model = [{"if": {"properties": {"model": {"const": name}}},
                  "then": {"properties": {"params": {"properties": {p.name: _param_schema(p)
                                                                    for p in cls.parameters()}}}}}
                 for name, cls in MODELS.items()]
    return {"type": "object", "required": ["model"],
            "properties": {"format": {"type": "string"}, "version": {"type": "integer"},
                           "model": {"type": "string"}, "params": {"type": "object"},
                           "provenance": {"type": "object"}},
            "allOf": per_model}


def _plain(value):
    """NumPy arrays and scalars as the JSON values they stand for (lists, floats, ints, bools)."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def model_from_dict(doc: dict, source: str = "model") -> Model:
    from kescl.schema import validate

    if not isinstance(doc, dict):
        raise KesclError(f"{source}: a model file holds one JSON object.")
    doc = _plain(doc)                      # callers in Python may hand in NumPy arrays and scalars
    validate(doc, model_schema(), source, "the model file")
    if doc.get("format", MODEL_FORMAT) != MODEL_FORMAT:
        raise KesclError(f"{source}: 'format' is {doc.get('format')!r}, not '{MODEL_FORMAT}'.")
    version = doc.get("version", MODEL_VERSION)
    if version != MODEL_VERSION:
        raise KesclError(f"{source}: model file version {version!r} is not supported "
                         f"(this kescl reads version {MODEL_VERSION}).")
    cls = get_model_class(doc["model"], source)
    return cls(doc.get("params", {}), source=source)


def load_model(path: str | os.PathLike) -> Model:
    """Read and validate a model file (at most MAX_MODEL_BYTES); errors name the file and the field."""
    from kescl.fileio import read_bounded
    from kescl.schema import parse_json

    path = Path(path)
    data = read_bounded(path, MAX_MODEL_BYTES, "a model file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise KesclError(f"{path}: not a text (JSON) model file.") from None
    doc = parse_json(text, str(path))
    model = model_from_dict(doc, source=str(path))
    model.provenance = doc.get("provenance", {})
    return model


def model_document(model: Model, provenance: dict | None = None) -> dict:
    doc = {"format": MODEL_FORMAT, "version": MODEL_VERSION, **model.to_dict()}
    if provenance:
        doc["provenance"] = provenance
    return doc


def save_model(path: str | os.PathLike, model: Model, provenance: dict | None = None) -> None:
    text = json.dumps(model_document(model, provenance), indent=2) + "\n"
    with atomic_write(path, "w") as fh:
        fh.write(text)


__all__ = ["MODELS", "Model", "Param", "get_model_class", "load_model", "save_model",
           "model_from_dict", "model_document"]
