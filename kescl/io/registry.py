"""The table formats kescl reads and writes: one entry per format.

Every command that reads or writes a table (``convert``, ``tabulate``,
``info``, ``render``, ``export-usd``, ``bake``) asks this registry, so adding
a format is one module (its reader, writer, sniffer and describer), one spec
page in formats/ and one entry in :data:`FORMATS`.

A file's format is told by its content (magic bytes or a header that matches
the file's size); its suffix is a cross-check, and a file whose content says
one format while its name says another is refused.

Writers take a whole table (``write``) or a stream of theta_h slabs
(``write_slabs``): they never compute a model themselves, that is what
kescl.tabulate and kescl.tabulate_aniso are for.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from kescl.errors import KesclError

ISO, ANISO = "isotropic", "anisotropic"


@dataclass
class WriteOptions:
    """What a writer may be asked for; each writer reads the fields that concern it."""

    pixel_type: str = "float"          # EXR
    compression: str = "zip"           # EXR
    nonstandard_size: bool = False     # MERL: accept a shape other than 90 x 90 x 180
    sampling: str = "lower-edge"       # anisotropic tables streamed as slabs (kescl.tables.SAMPLINGS)
    phi_d_deg: tuple = (90.0,)         # slices
    phi_h_deg: tuple = (0.0, 45.0, 90.0, 135.0)  # slices
    notes: list = field(default_factory=list)     # what the writer had to say (for the report)


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: one entry per format
class Format:
    """One table format. ``holds`` lists the table kinds it stores, the first the default."""

    name: str
    title: str
    suffixes: tuple[str, ...]
    spec: str
    holds: tuple[str, ...]
    sniff: Callable[[Path], bool]
    read: Callable | None = None                   # path -> IsoTable | AnisoTable
    write: Callable | None = None                  # (path, table, WriteOptions) -> None
    write_slabs: Callable | None = None            # (path, shape, reciprocal, slabs, WriteOptions)
    precheck: Callable | None = None               # (path, shape, reciprocal, WriteOptions): refuse early
    # Formats that are not half/difference tables sample a BRDF where they need it:
    write_brdf: Callable | None = None             # (path, brdf(wi, wo) -> (N, 3), kind, description)
    read_brdf: Callable | None = None              # path -> object with .reference(wi, wo)
    describe: Callable[[Path], str] | None = None  # for `kescl info`
    usd_inputs: dict = field(default_factory=dict)  # table kind -> input name on kescl's shader
    renderable: bool = False                       # `kescl render` can draw a table read from it

    def output_name(self, stem: str, kind: str) -> str:
        """The file name a multi-table writer (export-usd, bake) gives this kind."""
        tag = "" if kind == self.holds[0] else ("-aniso" if kind == ANISO else "-iso")
        return f"{stem}{tag}{self.suffixes[0]}"


def _merl():
    from kescl.io import merl
    return merl


def _aniso():
    from kescl.io import aniso
    return aniso


def _exr():
    from kescl.io import exr
    return exr


def _rgl():
    from kescl.io import rgl
    return rgl


# Lambdas defer each module's import to its first use (OpenEXR loads only when needed).
FORMATS: tuple[Format, ...] = (
    Format("merl", "MERL isotropic .binary", (".binary",), "formats/merl.md", (ISO,),
           sniff=lambda p: _merl().sniff(p), read=lambda p: _merl().read_merl(p),
           write=lambda p, t, o: _merl().write_merl(p, t, o.nonstandard_size),
           precheck=lambda p, shape, rec, o: _merl().check_size(p, shape, o.nonstandard_size),
           describe=lambda p: _merl().describe(p),
           usd_inputs={ISO: "merlTable"}, renderable=True),
    Format("aniso", "anisotropic 4D .bsdf (MoonRay's layout)", (".bsdf", ".aniso"),
           "formats/merl-aniso.md", (ANISO,),
           sniff=lambda p: _aniso().sniff(p), read=lambda p: _aniso().read_aniso(p),
           write=lambda p, t, o: _aniso().write_aniso_table(p, t),
           write_slabs=lambda p, shape, rec, slabs, o: _aniso().write_aniso_slabs(p, shape, rec, slabs,
                                                                                    o.sampling),
           precheck=lambda p, shape, rec, o: _aniso().check_moonray_shape(shape, rec, str(p)),
           describe=lambda p: _aniso().describe(p),
           usd_inputs={ANISO: "anisoTable"}, renderable=True),
    Format("exr", "kescl EXR table", (".exr",), "formats/exr-table.md", (ISO, ANISO),
           sniff=lambda p: _exr().sniff(p) == _exr().FORMAT, read=lambda p: _exr().read_exr_table(p),
           write=lambda p, t, o: _exr().write_exr_table(p, t, o.pixel_type, o.compression),
           describe=lambda p: _exr().describe(p),
           usd_inputs={ISO: "exrTable", ANISO: "exrAnisoTable"}, renderable=True),
    Format("slices", "kescl EXR slice image", (".exr",), "formats/exr-table.md", (ISO, ANISO),
           sniff=lambda p: _exr().sniff(p) == _exr().SLICE_FORMAT,
           write=lambda p, t, o: o.notes.append(_exr().slices_note(
               _exr().write_exr_slices(p, t, o.phi_d_deg, o.phi_h_deg, o.pixel_type, o.compression))),
           describe=lambda p: _exr().describe(p)),
    Format("rgl", "measured-BRDF tensor file (RGL format; Mitsuba 3, pbrt-v4)", (".rgl.bsdf", ".bsdf"),
           "formats/rgl.md", (ANISO, ISO), sniff=lambda p: _rgl().sniff(p),
           write_brdf=lambda p, brdf, kind, desc: _rgl().write_rgl(p, brdf, kind == ISO, desc),
           read_brdf=lambda p: _rgl().read_rgl(p), describe=lambda p: _rgl().describe(p)),
)


def get(name: str) -> Format:
    # FORMATS itself, never a copy taken at import: every question reads the one registry
    found = next((f for f in FORMATS if f.name == name), None)
    if found is None:
        raise KesclError(f"unknown table format '{name}'; kescl knows "
                         f"{', '.join(f.name for f in FORMATS)}.")
    return found


def suffixes() -> list[str]:
    return sorted({s for f in FORMATS for s in f.suffixes})


def by_suffix(path: str | os.PathLike) -> list[Format]:
    """The formats whose names end like ``path``, the longest matching suffix first (so
    ``x.rgl.bsdf`` names RGL before MoonRay's ``.bsdf``), then in registry order."""
    name = Path(path).name.lower()
    longest = {f: max((len(s) for s in f.suffixes if name.endswith(s)), default=0) for f in FORMATS}
    return sorted((f for f in FORMATS if longest[f]), key=lambda f: -longest[f])


def readable() -> list[Format]:
    return [f for f in FORMATS if f.read or f.read_brdf]


def writable() -> list[Format]:
    return [f for f in FORMATS if f.write or f.write_slabs or f.write_brdf]


def tabulations() -> dict[str, tuple[Format, str]]:
    """``tabulate --format`` names: a format's name for its default kind, NAME-aniso for the other."""
    out = {}
    for f in writable():
        for kind in f.holds:
            tag = "" if kind == f.holds[0] else ("-aniso" if kind == ANISO else "-iso")
            out[f.name + tag] = (f, kind)
    return out


def usd_inputs() -> dict[str, str]:
    """{tabulation name: input name on kescl's USD shader} for every format USD references."""
    return {name: f.usd_inputs[kind] for name, (f, kind) in tabulations().items() if kind in f.usd_inputs}


def detect(path: str | os.PathLike) -> Format:
    """The format of an existing file, by content; the suffix must agree when it names one."""
    path = Path(path)
    if not path.is_file():
        raise KesclError(f"{path}: no such file." if not path.exists() else
                         f"{path}: not a regular file.")
    named = by_suffix(path)
    found = [f for f in FORMATS if f.sniff(path)]
    if named and found and not set(found) & set(named):
        raise KesclError(f"{path}: the content is a {found[0].title} ({found[0].spec}) but the name "
                         f"ends in '{named[0].suffixes[0]}', the extension of a {named[0].title}; "
                         f"rename the file to end in {' or '.join(found[0].suffixes)}.")
    if found:
        return next((f for f in found if f in named), found[0])
    if named:
        return named[0]  # its reader says precisely what is wrong with the file
    raise KesclError(f"{path}: neither the content nor the extension is that of a table kescl reads "
                     f"({', '.join(f.title for f in readable())}).")


def read_table(path: str | os.PathLike):
    """Any table kescl reads (an IsoTable or an AnisoTable), by its content."""
    fmt = detect(path)
    if fmt.read is None and fmt.read_brdf is not None:
        raise KesclError(f"{path}: a {fmt.title} is not a half/difference table; read it into a "
                         "capture with `kescl import-brdf` and fit a model to it.")
    if fmt.read is None:
        raise KesclError(f"{path}: a {fmt.title} is made for viewing and cannot be read back as a "
                         f"table ({fmt.spec}).")
    return fmt.read(Path(path))


def for_output(path: str | os.PathLike, name: str | None = None, *, option: str = "--to",
               choices: Iterable[str] | None = None) -> Format:
    """The format to write ``path`` in: ``name`` if given, else the one its extension names.

    Either way the extension must be one of the format's, so a file's container
    always matches its name; ``option`` is the command's own option for the hint.
    """
    if name is not None:
        fmt = get(name)
        if fmt not in writable():
            raise KesclError(f"kescl reads {fmt.title} files but does not write them.")
        if fmt not in by_suffix(path):
            raise KesclError(f"{path}: a {fmt.title} is written to a name ending in "
                             f"{' or '.join(fmt.suffixes)}, not '{Path(path).suffix}'; rename the "
                             "output.")
        return fmt
    named = [f for f in by_suffix(path) if f in writable()]
    if not named:
        hint = f" or name the format with {option}" if option else ""
        raise KesclError(f"{path}: cannot tell the table format from the extension "
                         f"'{Path(path).suffix}'; use {', '.join(suffixes())}{hint}.")
    return named[0]
