"""The written specs stay in step with the code."""

from pathlib import Path

from kescl.models import MODELS

FORMATS = Path(__file__).parent.parent / "formats"


def test_model_spec_lists_every_model_and_parameter():
    text = (FORMATS / "model.md").read_text()
    for name, cls in MODELS.items():
        assert f"### `{name}`" in text, name
        section = text.split(f"### `{name}`", 1)[1].split("### `", 1)[0]
        for p in cls.parameters():
            assert f"`{p.name}`" in section, (name, p.name)
