"""The written specs stay in step with the code."""

from pathlib import Path

from kescl.models import MODELS

FORMATS = Path(__file__).parent.parent / "formats"


def check_model_section(text: str, cls) -> None:
    """The spec has a `### `name`` section naming every parameter of the model."""
    assert f"### `{cls.name}`" in text, cls.name
    section = text.split(f"### `{cls.name}`", 1)[1].split("### `", 1)[0]
    for p in cls.parameters():
        assert f"`{p.name}`" in section, (cls.name, p.name)


def test_model_spec_lists_every_model_and_parameter():
    text = (FORMATS / "model.md").read_text()
    for cls in MODELS.values():
        check_model_section(text, cls)
