"""`kescl bake SCENE.usda`: tables and shader inputs for the kescl materials a scene uses.

A kescl material is a UsdShade Material with a shader whose ``info:id`` is
``kescl_fabric`` and whose ``inputs:modelFile`` names a model file (spec:
formats/usd-material.md). Bake looks only at materials bound to geometry that
is active and visible (UsdGeom.Imageable.ComputeVisibility), makes for each
its tables (``inputs:bakeTables``, default merl,exr) and the fitted analytic
shaders, and writes them non-destructively: files under ``<scene>.kescl/``,
one folder per material, and an override layer ``<scene>.baked.usda`` that
sublayers the scene and fills the materials in. Open that layer to render.

A rerun remakes only materials whose content hash changed: the hash covers the
model file's bytes, the material's bake options (tint, tables, shape) and the
kescl and bake-format versions; each material's folder keeps it in bake.json.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from kescl import __version__
from kescl.errors import KesclError

BAKE_VERSION = 2  # 2: the stand-in is the multi-lobe standard_surface fit
MANIFEST = "bake.json"


@dataclass
class BakeReport:
    """What a bake made, what it reused, and what it skipped and why."""

    scene: Path
    layer: Path | None = None
    made: list[tuple[str, list[str]]] = field(default_factory=list)      # (material, files)
    up_to_date: list[str] = field(default_factory=list)                  # materials reused
    skipped: list[tuple[str, str]] = field(default_factory=list)         # (path, reason)

    def lines(self) -> list[str]:
        out = [f"made {m}: {', '.join(files)}" for m, files in self.made]
        out += [f"up to date {m}: model and options unchanged" for m in self.up_to_date]
        out += [f"skipped {p}: {why}" for p, why in self.skipped]
        if self.layer:
            out.append(f"wrote {self.layer} ({len(self.made)} made, {len(self.up_to_date)} up to date, "
                       f"{len(self.skipped)} skipped)")
        else:
            out.append(f"nothing to bake in {self.scene}: no kescl material is bound to active, "
                       "visible geometry")
        return out


def kescl_shader(material):
    """The material's kescl_fabric shader, or None."""
    from pxr import Usd, UsdShade

    from kescl.usd import KESCL_SHADER_ID

    for prim in Usd.PrimRange(material.GetPrim()):
        shader = UsdShade.Shader(prim)
        if shader and shader.GetShaderId() == KESCL_SHADER_ID:
            return shader
    return None


def _geometry_bindings(stage):
    """{material path: [(geometry path, state)]} with state 'used', 'invisible' or 'inactive'."""
    from pxr import Usd, UsdGeom, UsdShade

    bindings: dict[str, list[tuple[str, str]]] = {}
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), Usd.PrimAllPrimsPredicate):
        if not prim.IsA(UsdGeom.Gprim):
            continue
        material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
        if not material:
            continue
        if not prim.IsActive() or not all(p.IsActive() for p in _ancestors(prim)):
            state = "inactive"
        elif UsdGeom.Imageable(prim).ComputeVisibility() == UsdGeom.Tokens.invisible:
            state = "invisible"
        else:
            state = "used"
        bindings.setdefault(str(material.GetPath()), []).append((str(prim.GetPath()), state))
    return bindings


def _ancestors(prim):
    p = prim.GetParent()
    while p and not p.IsPseudoRoot():
        yield p
        p = p.GetParent()


def _options(shader, scene_dir: Path) -> dict:
    """The material's bake options, from its kescl shader's inputs."""
    from kescl.usd import DEFAULT_BAKE_TABLES

    def value(name, default=None):
        inp = shader.GetInput(name)
        v = inp.Get() if inp else None
        return default if v is None else v

    model = value("modelFile")
    if model is None or not model.path:
        raise KesclError(f"{shader.GetPath()}: the kescl shader has no inputs:modelFile; point it at "
                         "a model file (kescl-model JSON).")
    resolved = model.resolvedPath or str((scene_dir / model.path).resolve())
    tables = [t.strip() for t in str(value("bakeTables", ",".join(DEFAULT_BAKE_TABLES))).split(",") if t.strip()]
    tint = tuple(float(x) for x in value("diffuseTint", (1.0, 1.0, 1.0))) if value("useTint", False) else None
    return {"model_file": resolved, "model_asset": model.path, "tables": tables,
            "aniso_shape": str(value("bakeAnisoShape", "")), "tint": tint}


def content_hash(options: dict) -> str:
    h = hashlib.sha256()
    try:
        h.update(Path(options["model_file"]).read_bytes())
    except FileNotFoundError:
        raise KesclError(f"{options['model_file']}: no such model file (named by a kescl material's "
                         "inputs:modelFile).") from None
    keyed = {k: options[k] for k in ("tables", "aniso_shape", "tint")}
    h.update(json.dumps({"options": keyed, "kescl": __version__, "bake": BAKE_VERSION},
                        sort_keys=True).encode())
    return h.hexdigest()


def _read_manifest(folder: Path) -> dict | None:
    try:
        return json.loads((folder / MANIFEST).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _bake_material(mat_path: str, options: dict, folder: Path, digest: str, show_progress: bool) -> dict:
    """Make the tables and the surface fit of one material; returns its manifest."""
    from kescl.fileio import atomic_write
    from kescl.io.convert import parse_shape
    from kescl.models import load_model
    from kescl.usd import fit_surface, write_tables

    model = load_model(options["model_file"])
    shape = parse_shape(options["aniso_shape"] or None, 4, "an anisotropic table")
    stem = Path(options["model_file"]).stem
    paths = write_tables(model, folder, stem, tuple(options["tables"]), aniso_shape=shape,
                         show_progress=show_progress)
    fit = fit_surface(model)
    manifest = {"format": "kescl-bake", "version": BAKE_VERSION, "material": mat_path, "hash": digest,
                "model": model.name, "model_file": options["model_file"],
                "tables": {k: p.name for k, p in paths.items()},
                "stand_in": fit.to_dict()}
    with atomic_write(folder / MANIFEST, "w") as fh:
        fh.write(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _fit_from(manifest: dict):
    from kescl.usd import StandIn

    return StandIn.from_dict(manifest["stand_in"])


def bake(scene_path: str | os.PathLike, out_dir: str | os.PathLike | None = None,
         show_progress: bool = False) -> BakeReport:
    """Bake the kescl materials bound to active, visible geometry of ``scene_path``."""
    from pxr import Sdf, Usd, UsdShade

    from kescl.models import load_model
    from kescl.usd import author_material, save_stage

    scene = Path(scene_path)
    if not scene.exists():
        raise KesclError(f"{scene}: no such scene file.")
    stage = Usd.Stage.Open(str(scene))
    if stage is None:
        raise KesclError(f"{scene}: USD cannot open this file as a stage.")
    scene_dir = scene.resolve().parent
    out_dir = Path(out_dir) if out_dir else scene_dir / f"{scene.stem}.kescl"
    layer_path = scene_dir / f"{scene.stem}.baked.usda"
    report = BakeReport(scene=scene)

    bindings = _geometry_bindings(stage)
    materials = [UsdShade.Material(p) for p in stage.Traverse() if p.IsA(UsdShade.Material)]
    todo = []
    for material in materials:
        path = str(material.GetPath())
        shader = kescl_shader(material)
        users = bindings.get(path, [])
        if shader is None:
            if any(state == "used" for _, state in users):
                report.skipped.append((path, "not a kescl material (no kescl_fabric shader)"))
            continue
        states = {state for _, state in users}
        if "used" in states:
            todo.append((material, shader))
        elif not users:
            report.skipped.append((path, "not bound to any geometry"))
        else:
            why = " and ".join(sorted(f"{s} ({', '.join(g for g, st in users if st == s)})" for s in states))
            report.skipped.append((path, f"bound only to {why} geometry"))

    if not todo:
        return report
    bake_stage = Usd.Stage.CreateInMemory()
    bake_stage.GetRootLayer().subLayerPaths.append(os.path.relpath(scene.resolve(), scene_dir))
    bake_stage.GetRootLayer().documentation = f"kescl bake of {scene.name} (formats/usd-material.md)"
    for material, shader in todo:
        path = str(material.GetPath())
        options = _options(shader, scene_dir)
        digest = content_hash(options)
        folder = out_dir / path.strip("/").replace("/", "_")
        manifest = _read_manifest(folder)
        fresh = manifest is not None and manifest.get("hash") == digest and all(
            (folder / name).exists() for name in manifest.get("tables", {}).values())
        if fresh:
            report.up_to_date.append(path)
        else:
            manifest = _bake_material(path, options, folder, digest, show_progress)
            report.made.append((path, [str(folder / n) for n in manifest["tables"].values()]
                                + ["surface fit"]))
        model = load_model(options["model_file"])
        tables = {k: folder / name for k, name in manifest["tables"].items()}
        author_material(bake_stage, path, model, _fit_from(manifest), scene_dir, tables=tables,
                        tint=options["tint"], model_path=options["model_file"],
                        kescl_shader_path=str(shader.GetPath()))
        for prim in (bake_stage.GetPrimAtPath(path), bake_stage.GetPrimAtPath(shader.GetPath())):
            prim.SetSpecifier(Sdf.SpecifierOver)  # the scene defines these; the bake layer refines
    save_stage(bake_stage, layer_path)
    report.layer = layer_path
    return report
