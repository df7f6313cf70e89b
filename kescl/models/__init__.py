"""The model registry and model files (spec: formats/model.md).

The registry is found, not listed: every :class:`Model` subclass with a
``name`` defined in a module of this package, then those in the ``*.py``
files of each folder named by ``KESCL_MODEL_PATH`` (a model kept outside
kescl: its module, kernel, example and spec section side by side; see
docs/architecture.md, "Adding a model").
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import json
import os
import pkgutil
import sys
from collections.abc import Mapping
from pathlib import Path

from kescl.errors import KesclError
from kescl.fileio import atomic_write
from kescl.models.base import Model, Param

MODEL_FORMAT = "kescl-model"
MODEL_VERSION = 2  # 2: a choice at its default means the default of version 2 (formats/model.md)
MODEL_VERSIONS_READ = (1, 2)
MODEL_PATH_ENV = "KESCL_MODEL_PATH"


def model_folders() -> tuple[Path, ...]:
    """The folders of models kept outside kescl (``KESCL_MODEL_PATH``, separated by os.pathsep)."""
    return tuple(Path(p) for p in os.environ.get(MODEL_PATH_ENV, "").split(os.pathsep) if p)


def model_resource(package: str, top_level: str, filename: str):
    """A shipped resource (kernels/, examples/) by file name, else the file of that name in a
    folder on KESCL_MODEL_PATH: where a model kept outside kescl has its kernel and example."""
    from kescl.fileio import resource_dir

    for folder in (resource_dir(package, top_level), *model_folders()):
        candidate = folder.joinpath(filename)
        if candidate.is_file():
            return candidate
    raise KesclError(f"no file {filename} in kescl's {top_level}/"
                     + (f" nor in {MODEL_PATH_ENV}" if model_folders() else "") + ".")


def _classes_of(module) -> list[type[Model]]:
    return [obj for obj in vars(module).values()
            if isinstance(obj, type) and issubclass(obj, Model) and obj.__module__ == module.__name__
            and "name" in vars(obj)]


def _discover() -> dict[str, type[Model]]:
    modules = [importlib.import_module(f"{__name__}.{info.name}")
               for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name) if info.name != "base"]
    for folder in model_folders():
        for path in sorted(folder.glob("*.py")):
            spec = importlib.util.spec_from_file_location(f"kescl_model_path_{path.stem}", path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module    # as an import would: dataclasses and pickle look there
            try:
                spec.loader.exec_module(module)
            except Exception as exc:
                del sys.modules[spec.name]
                raise KesclError(f"{path} (on {MODEL_PATH_ENV}): the model module does not load "
                                 f"({type(exc).__name__}: {exc}).") from None
            modules.append(module)
    found: dict[str, type[Model]] = {}
    for module in modules:
        for cls in _classes_of(module):
            if cls.name in found:
                raise KesclError(f"two models are named '{cls.name}' ({found[cls.name].__module__} and "
                                 f"{cls.__module__}); rename one.")
            found[cls.name] = cls
    return dict(sorted(found.items()))


class _Registry(Mapping):
    """The models by name, found on first use: a model folder that fails to load is then a
    command's error (one sentence), not an import error of every command."""

    @functools.cached_property
    def _found(self) -> dict[str, type[Model]]:
        return _discover()

    def __getitem__(self, name: str) -> type[Model]:
        return self._found[name]

    def __iter__(self):
        return iter(self._found)

    def __len__(self) -> int:
        return len(self._found)


MODELS: Mapping[str, type[Model]] = _Registry()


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
    if version not in MODEL_VERSIONS_READ:
        raise KesclError(f"{source}: model file version {version!r} is not supported "
                         f"(this kescl reads versions {', '.join(map(str, MODEL_VERSIONS_READ))}).")
    cls = get_model_class(doc["model"], source)
    # a file of an earlier version that leaves a choice out meant that version's default
    params = {**cls.earlier_choice_defaults.get(version, {}), **doc.get("params", {})}
    return cls(params, source=source)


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


__all__ = ["MODELS", "Model", "Param", "get_model_class", "model_folders", "model_resource", "load_model", "save_model",
           "model_from_dict", "model_document"]
