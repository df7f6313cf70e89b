"""`kescl bake SCENE.usda`: tables and shader inputs for the kescl materials a scene uses.

A kescl material is a UsdShade Material with a shader whose ``info:id`` is
``kescl_fabric`` and whose ``inputs:modelFile`` names a model file (spec:
formats/usd-material.md). Bake reads the scene as a renderer would:

* bindings by USD's own resolution (UsdShade.MaterialBindingAPI.ComputeBoundMaterial:
  direct and collection bindings, binding strength, and the material purpose
  asked for, falling back to allPurpose), on gprims and material-bind subsets;
* geometry counts when it is active, visible (ComputeVisibility) and of a
  render purpose that renders (default and render; guide and proxy only when asked);
* instancing: a material inside an instance's prototype is baked once, and the
  instances get it through one reference added to each (which keeps them sharing
  one prototype);
* variants as currently selected (what the composed stage holds).

Every Material of the scene is reported: made, up to date, failed (with the
sentence) or skipped (with the reason). Files go under ``<scene>.kescl/``,
one folder per material named by its escaped path (a hash where that is too
long), and an override layer ``<scene>.baked.usda`` sublayers the scene and
fills the materials in. Open that layer to render.

A rerun remakes only materials whose content hash changed: the hash covers the
model file's bytes, the material's bake options (tint, tables, shape) and the
kescl and bake-format versions; each material's folder keeps it in bake.json.
The per-material work runs in this process for a few materials, and on Dask
(``scheduler``, or an embedded LocalCluster from LOCAL_CLUSTER_MIN materials on)
for many; a failing material is reported and the rest complete.

This module holds the bake itself (sorting the scene's materials, the report,
the override layer); reading the scene is :mod:`kescl.bake_scene`, a material's
options, hash, folder and manifest :mod:`kescl.bake_manifest`, and the
per-material work :mod:`kescl.bake_jobs`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from kescl.bake_jobs import baked_model, run_jobs
from kescl.bake_manifest import content_hash, folder_name, material_options, read_manifest
from kescl.bake_scene import (MATERIAL_PURPOSES, OPTIONAL_PURPOSES, RENDERED_PURPOSES, all_prims,
                              geometry_bindings, instance_root, kescl_shader, material_key, open_scene)
from kescl.errors import KesclError


@dataclass
class BakeReport:
    """What a bake made, what it reused, what failed and what it skipped, and why."""

    scene: Path
    layer: Path | None = None
    made: list[tuple[str, list[str]]] = field(default_factory=list)      # (material, files)
    up_to_date: list[str] = field(default_factory=list)                  # materials reused
    failed: list[tuple[str, str]] = field(default_factory=list)          # (material, sentence)
    skipped: list[tuple[str, str]] = field(default_factory=list)         # (path, reason)
    folders: dict[str, str] = field(default_factory=dict)                # material -> folder
    instanced: dict[str, list[str]] = field(default_factory=dict)        # material -> instance paths
    warnings: list[tuple[str, str]] = field(default_factory=list)        # (material, stand-in warning)
    capped: dict[str, dict] = field(default_factory=dict)                # material -> grazing-cap note

    def _where(self, m: str) -> str:
        extra = f" [folder {self.folders[m]}]" if m in self.folders else ""
        if m in self.capped:
            extra += f" [grazing cap cos_floor = {self.capped[m]['grazing_cap']:.4g}]"
        if m in self.instanced:
            extra += f" [instanced: baked once for {len(self.instanced[m])} instances]"
        return extra

    def lines(self) -> list[str]:
        out = [f"made {m}: {', '.join(files)}{self._where(m)}" for m, files in self.made]
        out += [f"up to date {m}: model and options unchanged{self._where(m)}" for m in self.up_to_date]
        out += [f"failed {m}: {why}" for m, why in self.failed]
        out += [f"skipped {p}: {why}" for p, why in self.skipped]
        out += [f"warning {m}: {w}" for m, w in self.warnings]
        if self.layer:
            out.append(f"wrote {self.layer} ({len(self.made)} made, {len(self.up_to_date)} up to date, "
                       f"{len(self.failed)} failed, {len(self.skipped)} skipped)")
        elif not self.failed:
            out.append(f"nothing to bake in {self.scene}: no kescl material is bound to active, "
                       "visible, rendered geometry")
        return out


# --- the bake -------------------------------------------------------------------------

def bake(scene_path: str | os.PathLike, out_dir: str | os.PathLike | None = None,
         show_progress: bool = False, *, purpose: str = "full", include_purposes=(),
         allow_outside: bool = False, scheduler: str | None = None,
         workers: int | None = None, grazing_cap: str | float | None = None) -> BakeReport:
    """Bake the kescl materials that ``scene_path`` renders (see the module's docstring).

    purpose: the material purpose (allPurpose, full, preview); include_purposes:
    render purposes baked besides default and render (guide, proxy);
    allow_outside: read model files outside the scene's folder tree;
    grazing_cap: "auto" or a cos_floor for the materials whose model has the cap
    (kescl.energy.renderable; the others are baked as they are).
    """
    from pxr import Usd, UsdShade

    from kescl.energy import CAP_MODELS, albedo_warning, parse_grazing_cap
    from kescl.models import load_model

    grazing_cap = parse_grazing_cap(grazing_cap)

    if purpose not in MATERIAL_PURPOSES:
        raise KesclError(f"unknown material purpose '{purpose}'; choose from {', '.join(MATERIAL_PURPOSES)}.")
    bad = [p for p in include_purposes if p not in OPTIONAL_PURPOSES]
    if bad:
        raise KesclError(f"unknown render purpose(s) {', '.join(bad)}; bake can add {', '.join(OPTIONAL_PURPOSES)}.")
    rendered = RENDERED_PURPOSES + tuple(include_purposes)
    scene = Path(scene_path)
    stage = open_scene(scene)
    scene_dir = scene.resolve().parent
    out_dir = Path(out_dir) if out_dir else scene_dir / f"{scene.stem}.kescl"
    if out_dir.exists() and not out_dir.is_dir():
        raise KesclError(f"{out_dir}: exists and is not a folder; bake keeps its files in this folder "
                         "(move the file away or pass --out-dir).")
    layer_path = scene_dir / f"{scene.stem}.baked.usda"
    if layer_path.exists() and not layer_path.is_file():  # refused before any table is made
        raise KesclError(f"{layer_path}: exists and is not a file; bake writes the baked layer there "
                         "(move it away).")
    report = BakeReport(scene=scene)

    bindings = geometry_bindings(stage, MATERIAL_PURPOSES[purpose], rendered)
    groups: dict[str, list] = {}       # material key -> its prims (several for instanced ones)
    for prim in all_prims(stage):
        if prim.IsA(UsdShade.Material):
            groups.setdefault(material_key(prim), []).append(prim)

    todo = []
    for key, prims in groups.items():
        prims.sort(key=lambda p: str(p.GetPath()))
        name = str(prims[0].GetPath())
        users = [u for p in prims for u in bindings.get(str(p.GetPath()), [])]
        shader = kescl_shader(UsdShade.Material(prims[0]))
        states = {state for _, state in users}
        if shader is None:
            report.skipped.append((name, "not a kescl material (no kescl_fabric shader)"
                                   + ("" if users else "; not bound to any geometry")))
        elif "used" in states:
            if prims[0].IsInstanceProxy():
                report.instanced[name] = [str(instance_root(p).GetPath()) for p in prims]
            todo.append((name, prims, shader))
        elif not users:
            report.skipped.append((name, f"not bound to any geometry for material purpose {purpose}"))
        else:
            why = " and ".join(sorted(f"{s} ({', '.join(g for g, st in users if st == s)})" for s in states))
            report.skipped.append((name, f"bound only to {why} geometry"))

    jobs, keep = [], []
    for name, prims, shader in todo:
        folder = out_dir / folder_name(name)
        report.folders[name] = folder.name
        try:
            options = material_options(shader, scene_dir, allow_outside)
            # the cap only where the model has one, so that it remakes only those materials
            capped = grazing_cap is not None and load_model(options["model_file"]).name in CAP_MODELS
            options["grazing_cap"] = grazing_cap if capped else None
            digest = content_hash(options)
        except KesclError as exc:
            report.failed.append((name, str(exc)))
            continue
        manifest = read_manifest(folder)
        fresh = (manifest is not None and manifest.get("hash") == digest
                 and isinstance(manifest.get("tables"), dict) and "stand_in" in manifest
                 and all((folder / n).exists() for n in manifest["tables"].values()))
        entry = {"name": name, "prims": prims, "shader": shader, "options": options, "folder": folder}
        if fresh:
            report.up_to_date.append(name)
            entry["manifest"] = manifest
        else:
            jobs.append({"material": name, "options": options, "folder": str(folder), "digest": digest,
                         "show_progress": show_progress})
        keep.append(entry)
    results = {r["material"]: r for r in run_jobs(jobs, scheduler, workers)}
    baked = []
    for entry in keep:
        name = entry["name"]
        if "manifest" not in entry:
            result = results[name]
            if "error" in result:
                report.failed.append((name, result["error"]))
                continue
            entry["manifest"] = result["manifest"]
            folder = entry["folder"]
            report.made.append((name, [str(folder / n) for n in entry["manifest"]["tables"].values()]
                                + ["stand-in fit"]))
            model_file = entry["options"]["model_file"]
            warning = albedo_warning(baked_model(entry["options"], entry["manifest"]), f"{name} ({model_file})")
            if warning:
                report.warnings.append((name, warning.removeprefix("warning: ")))
        if entry["manifest"].get("grazing_cap"):
            report.capped[name] = entry["manifest"]["grazing_cap"]
        baked.append(entry)
    if not baked:
        return report
    _write_layer(stage, scene, scene_dir, layer_path, baked, report)
    report.layer = layer_path
    return report


def _write_layer(stage, scene: Path, scene_dir: Path, layer_path: Path, baked: list[dict], report) -> None:
    from pxr import Sdf, Usd

    from kescl.standin import StandIn
    from kescl.usd import author_material, record_stand_ins, save_stage

    bake_stage = Usd.Stage.CreateInMemory()
    # the scene by its absolute path while authoring, by a relative one in the file (the pair moves)
    bake_stage.GetRootLayer().subLayerPaths.append(str(scene.resolve()))
    bake_stage.GetRootLayer().documentation = f"kescl bake of {scene.name} (formats/usd-material.md)"
    fits = {}
    for entry in baked:
        name, manifest, folder = entry["name"], entry["manifest"], entry["folder"]
        fit = StandIn.from_dict(manifest["stand_in"])
        fits[name] = fit
        if fit.warning():
            report.warnings.append((name, fit.warning()))
        model = baked_model(entry["options"], manifest)
        tables = {k: folder / n for k, n in manifest["tables"].items()}
        prim, shader = entry["prims"][0], entry["shader"]
        if prim.IsInstanceProxy():
            _author_instanced(bake_stage, stage, scene_dir, entry, model, fit, tables)
            continue
        author_material(bake_stage, name, model, fit, scene_dir, tables=tables, tint=entry["options"]["tint"],
                        model_path=entry["options"]["model_file"], kescl_shader_path=str(shader.GetPath()))
    _overs_where_the_scene_defines(bake_stage, stage, Sdf.Path.absoluteRootPath, Sdf.Path.absoluteRootPath)
    record_stand_ins(bake_stage, fits)
    bake_stage.GetRootLayer().subLayerPaths[0] = os.path.relpath(scene.resolve(), scene_dir).replace(os.sep, "/")
    save_stage(bake_stage, layer_path)


def _overs_where_the_scene_defines(layer_stage, scene_stage, layer_root, scene_root) -> None:
    """Prims the scene already has are refined (over), not redefined, by the bake's layers."""
    from pxr import Sdf, Usd

    for prim in Usd.PrimRange(layer_stage.GetPseudoRoot()):
        if prim.IsPseudoRoot():
            continue
        there = scene_stage.GetPrimAtPath(prim.GetPath().ReplacePrefix(layer_root, scene_root))
        if there and prim.GetSpecifier() == Sdf.SpecifierDef:
            prim.SetSpecifier(Sdf.SpecifierOver)


def _author_instanced(bake_stage, scene_stage, scene_dir: Path, entry: dict, model, fit, tables) -> None:
    """A material inside a prototype: author it once in its folder's layer, referenced by every instance.

    Opinions on an instance's descendants are ignored by USD, and instances
    that gain the same reference still share one prototype.
    """
    from pxr import Sdf, Usd

    from kescl.usd import author_material, save_stage

    folder, name = entry["folder"], entry["name"]
    first = entry["prims"][0]
    root = instance_root(first)
    rel = first.GetPath().MakeRelativePath(root.GetPath())
    shader_rel = entry["shader"].GetPath().MakeRelativePath(root.GetPath())
    over = Usd.Stage.CreateInMemory()
    base = Sdf.Path("/Instance")
    author_material(over, str(base.AppendPath(rel)), model, fit, folder, tables=tables,
                    tint=entry["options"]["tint"], model_path=entry["options"]["model_file"],
                    kescl_shader_path=str(base.AppendPath(shader_rel)))
    _overs_where_the_scene_defines(over, scene_stage, base, root.GetPath())
    over.GetPrimAtPath(base).SetSpecifier(Sdf.SpecifierOver)
    over.GetRootLayer().documentation = f"kescl bake of the instanced material {name}"
    layer = Path(folder) / "instance.usda"
    try:
        unchanged = layer.read_text() == over.GetRootLayer().ExportToString()
    except OSError:
        unchanged = False
    if not unchanged:      # a rerun with nothing changed rewrites nothing in the folders
        save_stage(over, layer)
    asset = "./" + os.path.relpath(layer, scene_dir).replace(os.sep, "/")
    for p in entry["prims"]:
        bake_stage.OverridePrim(instance_root(p).GetPath()).GetReferences().AddReference(
            Sdf.Reference(asset, base), Usd.ListPositionFrontOfPrependList)
