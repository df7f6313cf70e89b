"""A hostile-input corpus: malformed and adversarial variants of kescl's file formats, made from
the specs in formats/ without importing kescl, and the commands that read each.

Each format registers a generator with :func:`generator`; a generator returns
:class:`Case` objects, valid controls among them. ``kescl_formats`` holds the
text formats (model JSON, captures, journals, CSVs, plans), ``kescl_tables``
the binary tables, EXR files and USD scenes; a new format registers its
generator in a module listed in :data:`MODULES`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

GENERATORS: dict[str, Callable[[], list["Case"]]] = {}

# Modules whose import registers generators.
MODULES = ("hostile.kescl_formats", "hostile.kescl_tables")


@dataclass
class Case:
    """One input and the commands to run on it.

    ``files`` are written into a fresh folder (``{name}`` in a command is that
    file's path there); ``sparse`` makes files of a given size that take no
    disk (holes after the bytes ``files`` gives the same name, if any, and
    before those ``tails`` gives it);
    ``links`` makes symbolic links (e.g. to /dev/zero); ``folders`` makes
    folders. ``subject`` is the file a bad case's message must name. A
    control (``valid``) must succeed; a bad case must fail cleanly. ``slow``
    cases run only in the slow full-corpus test.
    """

    format: str
    name: str
    commands: list[list[str]]
    files: dict[str, bytes] = field(default_factory=dict)
    subject: str = ""
    valid: bool = False
    sparse: dict[str, int] = field(default_factory=dict)
    links: dict[str, str] = field(default_factory=dict)
    folders: list[str] = field(default_factory=list)
    tails: dict[str, bytes] = field(default_factory=dict)
    slow: bool = False                  # run only by the slow full-corpus test (e.g. seconds-long controls)

    def to_json(self) -> dict:
        return {"format": self.format, "name": self.name, "commands": self.commands,
                "files": {k: v.decode("latin-1") for k, v in self.files.items()},
                "subject": self.subject, "valid": self.valid, "sparse": self.sparse,
                "links": self.links, "folders": self.folders, "slow": self.slow,
                "tails": {k: v.decode("latin-1") for k, v in self.tails.items()}}

    @classmethod
    def from_json(cls, d: dict) -> "Case":
        return cls(**{**d, "files": {k: v.encode("latin-1") for k, v in d["files"].items()},
                      "tails": {k: v.encode("latin-1") for k, v in d["tails"].items()}})


def generator(fmt: str):
    """Register ``f() -> list[Case]`` as the generator of format ``fmt``."""
    def register(f):
        GENERATORS[fmt] = f
        return f
    return register


def corpus() -> dict[str, list[Case]]:
    """Every registered format's cases."""
    import importlib

    for m in MODULES:
        importlib.import_module(m)
    return {fmt: gen() for fmt, gen in GENERATORS.items()}
