"""A kescl material's bake options, content hash, folder and manifest (:mod:`kescl.bake`).

The options come from the material's kescl shader inputs, each checked with one
sentence; the content hash covers the model file's bytes, the options and the
kescl and bake-format versions, and decides whether a rerun remakes the
material; each material's folder (named by its escaped path) keeps the hash and
what was made in its manifest, bake.json.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

from kescl import __version__
from kescl.errors import KesclError

BAKE_VERSION = 2  # 2: the stand-in is the multi-lobe standard_surface fit
MANIFEST = "bake.json"
MAX_MODEL_BYTES = 16 << 20     # a model file named by a scene
# The largest table a scene's bake options may ask for: MoonRay's default
# anisotropic resolution (90 x 360 x 90 x 180 cells, 6.3 GB as float32 RGB).
MAX_SCENE_TABLE_CELLS = 90 * 360 * 90 * 180
FOLDER_NAME_MAX = 120          # longer escaped paths become a prefix + hash


def folder_name(material_path: str) -> str:
    """A folder name per material path, never shared by two paths.

    Prim names are identifiers (no '.'), so joining the path's elements with
    '.' is one-to-one; paths whose escaped form is longer than FOLDER_NAME_MAX
    keep a prefix and a hash of the whole path.
    """
    name = material_path.strip("/").replace("/", ".")
    if len(name) > FOLDER_NAME_MAX or not name:
        digest = hashlib.sha256(material_path.encode()).hexdigest()[:16]
        name = f"{name[:FOLDER_NAME_MAX - 17]}~{digest}"
    return name


def _inside(path: Path, root: Path) -> bool:
    try:
        path.relative_to(root)
        return True
    except ValueError:
        return False


def material_options(shader, scene_dir: Path, allow_outside: bool) -> dict:
    """The material's bake options from its kescl shader's inputs, each checked (one sentence)."""
    from pxr import Sdf

    from kescl.usd import DEFAULT_BAKE_TABLES, TABLE_INPUTS
    where = f"{shader.GetPath()}"

    def value(name, default=None, kind=None, what=""):
        inp = shader.GetInput(name)
        v = inp.Get() if inp else None
        if v is None:
            return default
        if kind is not None and not isinstance(v, kind):
            raise KesclError(f"{where}: inputs:{name} is a {inp.GetTypeName()}, not {what}.")
        return v

    model = value("modelFile", kind=Sdf.AssetPath, what="an asset (write asset inputs:modelFile = @./model.json@)")
    if model is None or not model.path:
        raise KesclError(f"{where}: the kescl shader has no inputs:modelFile; point it at a model file "
                         "(kescl-model JSON).")
    if not model.resolvedPath:
        raise KesclError(f"{where}: inputs:modelFile @{model.path}@: no such model file (resolved "
                         "against the layer that names it).")
    resolved = Path(os.path.realpath(model.resolvedPath))
    try:
        st = resolved.stat()
    except OSError as exc:
        raise KesclError(f"{where}: cannot read the model file {resolved} ({exc.strerror}).") from None
    if not stat.S_ISREG(st.st_mode):
        raise KesclError(f"{where}: inputs:modelFile @{model.path}@ is not a regular file ({resolved}); "
                         "bake reads model files only.")
    if not allow_outside and not _inside(resolved, scene_dir):
        raise KesclError(f"{where}: inputs:modelFile @{model.path}@ resolves to {resolved}, outside the "
                         f"scene's folder {scene_dir}; pass --allow-outside to read it.")
    if st.st_size > MAX_MODEL_BYTES:
        raise KesclError(f"{where}: the model file {resolved} has {st.st_size:,} bytes, more than a "
                         f"model file may ({MAX_MODEL_BYTES:,}).")
    tables_text = value("bakeTables", ",".join(DEFAULT_BAKE_TABLES), str, "a string such as \"merl,exr\"")
    tables = [t.strip() for t in tables_text.split(",") if t.strip()]
    unknown = [t for t in tables if t not in TABLE_INPUTS]
    if unknown:
        raise KesclError(f"{where}: inputs:bakeTables names unknown table kind(s) {', '.join(unknown)}; "
                         f"choose from {', '.join(TABLE_INPUTS)}.")
    shape_text = value("bakeAnisoShape", "", str, "a string such as \"90,360,90,180\"")
    aniso_shape = _checked_shape(shape_text, where) if shape_text.strip() else None
    use_tint = value("useTint", False, bool, "a bool")
    tint = value("diffuseTint", (1.0, 1.0, 1.0)) if use_tint else None
    if tint is not None:
        try:
            tint = tuple(float(x) for x in tint)
        except TypeError:
            raise KesclError(f"{where}: inputs:diffuseTint is not a color3f.") from None
    return {"model_file": str(resolved), "model_asset": model.path, "tables": tables,
            "aniso_shape": list(aniso_shape) if aniso_shape else None, "tint": tint}


def _checked_shape(text: str, where: str) -> tuple[int, ...]:
    from kescl.io.dispatch import parse_shape

    try:
        shape = parse_shape(text, 4, "an anisotropic table")
    except KesclError as exc:
        raise KesclError(f"{where}: inputs:bakeAnisoShape: {exc}") from None
    if min(shape) < 2:
        raise KesclError(f"{where}: inputs:bakeAnisoShape '{text}' needs at least 2 cells per axis.")
    cells = shape[0] * shape[1] * shape[2] * shape[3]   # Python integers: no overflow
    if cells > MAX_SCENE_TABLE_CELLS:
        raise KesclError(f"{where}: inputs:bakeAnisoShape '{text}' asks for {cells:,} cells, more than a "
                         f"bake makes ({MAX_SCENE_TABLE_CELLS:,}, MoonRay's 90,360,90,180).")
    return shape


def content_hash(options: dict) -> str:
    h = hashlib.sha256()
    try:
        with open(options["model_file"], "rb") as fh:
            h.update(fh.read(MAX_MODEL_BYTES + 1))
    except FileNotFoundError:
        raise KesclError(f"{options['model_file']}: no such model file (named by a kescl material's "
                         "inputs:modelFile).") from None
    keyed = {k: options[k] for k in ("tables", "aniso_shape", "tint")}
    if options.get("grazing_cap") is not None:      # absent when not asked: earlier bakes keep their hash
        keyed["grazing_cap"] = options["grazing_cap"]
    h.update(json.dumps({"options": keyed, "kescl": __version__, "bake": BAKE_VERSION},
                        sort_keys=True).encode())
    return h.hexdigest()


def read_manifest(folder: Path) -> dict | None:
    try:
        doc = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None
