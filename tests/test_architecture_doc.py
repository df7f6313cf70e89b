"""docs/architecture.md names real places: every module, kernel and spec it points at exists, and
every package module has a row in its layer table."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).parent.parent
DOC = (ROOT / "docs" / "architecture.md").read_text()


def test_every_path_the_page_names_exists():
    named = set(re.findall(r"`((?:kescl/|kernels/|formats/|examples/|tests/)?[\w/]+\.(?:py|cl|h|md))`", DOC))
    missing = []
    for name in named:
        candidates = [ROOT / name, ROOT / "kescl" / name, ROOT / "kernels" / name]
        if "<" not in name and not any(c.exists() for c in candidates):
            missing.append(name)
    assert named and not missing, missing


def test_the_layer_table_places_every_module():
    table = DOC.split("## The layers", 1)[1].split("## ", 1)[0]
    placed = set(re.findall(r"`(\w+)/?`", table))
    modules = {p.stem if p.parent.name == "kescl" else p.parent.name
               for p in (ROOT / "kescl").rglob("*.py")
               if p.parent.name != "__pycache__" and p.name not in ("__init__.py", "__main__.py")}
    modules |= {"kernels"}
    assert modules <= placed, sorted(modules - placed)
