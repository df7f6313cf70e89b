"""The example model files: one per model (its ``example_file``), in examples/ (shipped in
the wheel as kescl.examples) or beside a model kept on KESCL_MODEL_PATH."""

from __future__ import annotations

import json


def example_text(filename: str) -> str:
    from kescl.models import model_resource

    return model_resource("kescl.examples", "examples", filename).read_text()


def example_model(name: str):
    """The example model of a registry name (kes -> the satin preset)."""
    from kescl.models import get_model_class, model_from_dict

    filename = get_model_class(name, "example model").example_file
    return model_from_dict(json.loads(example_text(filename)), source=f"examples/{filename}")
