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
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from kescl import __version__
from kescl.errors import KesclError

BAKE_VERSION = 2  # 2: the stand-in is the multi-lobe standard_surface fit
MANIFEST = "bake.json"
MATERIAL_PURPOSES = {"allPurpose": "", "full": "full", "preview": "preview"}
RENDERED_PURPOSES = ("default", "render")
OPTIONAL_PURPOSES = ("guide", "proxy")
LOCAL_CLUSTER_MIN = 6          # this many materials to make, or more: an embedded Dask LocalCluster
MAX_SCENE_BYTES = 1 << 30      # a scene layer larger than this is refused before USD reads it
MAX_MODEL_BYTES = 16 << 20     # a model file named by a scene
# The largest table a scene's bake options may ask for: MoonRay's default
# anisotropic resolution (90 x 360 x 90 x 180 cells, 6.3 GB as float32 RGB).
MAX_SCENE_TABLE_CELLS = 90 * 360 * 90 * 180
FOLDER_NAME_MAX = 120          # longer escaped paths become a prefix + hash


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

    def _where(self, m: str) -> str:
        extra = f" [folder {self.folders[m]}]" if m in self.folders else ""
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


# --- reading the scene ----------------------------------------------------------------

def open_scene(scene: Path):
    """The scene's stage, or one sentence saying why not."""
    from pxr import Tf, Usd

    try:
        st = scene.stat()
    except FileNotFoundError:
        raise KesclError(f"{scene}: no such scene file.") from None
    except OSError as exc:
        raise KesclError(f"{scene}: cannot read the scene ({exc.strerror}).") from None
    if not stat.S_ISREG(st.st_mode):
        raise KesclError(f"{scene}: not a regular file; bake reads a USD layer (.usda, .usdc, .usd).")
    if st.st_size > MAX_SCENE_BYTES:
        raise KesclError(f"{scene}: {st.st_size:,} bytes is more than bake reads "
                         f"({MAX_SCENE_BYTES:,}); is it the right file?")
    try:
        stage = Usd.Stage.Open(str(scene))
    except Tf.ErrorException as exc:
        detail = str(exc).strip().splitlines()
        detail = next((d.strip() for d in detail if d.strip() and not d.strip().startswith("Error in")), "")
        raise KesclError(f"{scene}: USD cannot read this file as a scene"
                         + (f" ({detail[:200]})" if detail else "") + ".") from None
    if stage is None:
        raise KesclError(f"{scene}: USD cannot open this file as a stage.")
    return stage


def kescl_shader(material):
    """The material's kescl_fabric shader, or None."""
    from pxr import Usd, UsdShade

    from kescl.usd import KESCL_SHADER_ID

    for prim in Usd.PrimRange(material.GetPrim(), Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)):
        shader = UsdShade.Shader(prim)
        if shader and shader.GetShaderId() == KESCL_SHADER_ID:
            return shader
    return None


def _all_prims(stage):
    from pxr import Usd

    return Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate))


def _geometry_state(prim, rendered: tuple[str, ...]) -> str:
    """'used', 'inactive', 'invisible' or the render purpose that keeps it out of the render."""
    from pxr import UsdGeom

    p = prim
    while p and not p.IsPseudoRoot():
        if not p.IsActive():
            return "inactive"
        p = p.GetParent()
    if UsdGeom.Imageable(prim).ComputeVisibility() == UsdGeom.Tokens.invisible:
        return "invisible"
    purpose = str(UsdGeom.Imageable(prim).ComputePurpose())
    if purpose not in rendered:
        return f"purpose {purpose}"
    return "used"


def _geometry_bindings(stage, material_purpose: str, rendered: tuple[str, ...]):
    """{material path: [(geometry path, state)]} over gprims and material-bind geometry subsets."""
    from pxr import UsdGeom, UsdShade

    bindings: dict[str, list[tuple[str, str]]] = {}
    for prim in _all_prims(stage):
        if prim.IsA(UsdGeom.Gprim):
            geometry = prim
        elif prim.IsA(UsdGeom.Subset) and UsdGeom.Subset(prim).GetFamilyNameAttr().Get() == "materialBind":
            geometry = prim.GetParent()
        else:
            continue
        material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial(material_purpose)
        if not material:
            continue
        bindings.setdefault(str(material.GetPath()), []).append(
            (str(prim.GetPath()), _geometry_state(geometry, rendered)))
    return bindings


def _material_key(prim) -> str:
    """Materials inside a prototype share one key, their prototype's path."""
    return str(prim.GetPrimInPrototype().GetPath()) if prim.IsInstanceProxy() else str(prim.GetPath())


def _instance_root(prim):
    """The nearest instance above an instance proxy."""
    p = prim.GetParent()
    while p and not p.IsInstance():
        p = p.GetParent()
    return p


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


# --- a material's options -------------------------------------------------------------

def _inside(path: Path, root: Path) -> bool:
    try:
        path.relative_to(root)
        return True
    except ValueError:
        return False


def _options(shader, scene_dir: Path, allow_outside: bool) -> dict:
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
    h.update(json.dumps({"options": keyed, "kescl": __version__, "bake": BAKE_VERSION},
                        sort_keys=True).encode())
    return h.hexdigest()


def _read_manifest(folder: Path) -> dict | None:
    try:
        doc = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


# --- one material's work (in this process or on a Dask worker) --------------------------

def bake_material_job(job: dict) -> dict:
    """Make the tables and the stand-in of one material; returns {'manifest'} or {'error'}."""
    try:
        return {"material": job["material"], "manifest": _bake_material(job)}
    except KesclError as exc:
        return {"material": job["material"], "error": str(exc)}
    except Exception as exc:  # one material's bug must not sink the bake; keep the trace's end
        tail = traceback.format_exc().strip().splitlines()[-1]
        return {"material": job["material"], "error": f"internal error ({type(exc).__name__}): {tail}"}


def _bake_material(job: dict) -> dict:
    from kescl.fileio import atomic_write
    from kescl.models import load_model
    from kescl.usd import fit_surface, write_tables

    options, folder = job["options"], Path(job["folder"])
    model = load_model(options["model_file"])
    stem = Path(options["model_file"]).stem
    t0 = time.perf_counter()
    paths = write_tables(model, folder, stem, tuple(options["tables"]),
                         aniso_shape=tuple(options["aniso_shape"]) if options["aniso_shape"] else None,
                         show_progress=job.get("show_progress", False))
    fit = fit_surface(model)
    manifest = {"format": "kescl-bake", "version": BAKE_VERSION, "material": job["material"],
                "hash": job["digest"], "model": model.name, "model_file": options["model_file"],
                "tables": {k: p.name for k, p in paths.items()}, "stand_in": fit.to_dict(),
                "wall_s": round(time.perf_counter() - t0, 3)}
    with atomic_write(folder / MANIFEST, "w") as fh:
        fh.write(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _run_jobs(jobs: list[dict], scheduler: str | None, workers: int | None) -> list[dict]:
    """Each job's result, in order: here for a few, on Dask for many or when a scheduler is named."""
    if not jobs:
        return []
    if scheduler is None and len(jobs) < LOCAL_CLUSTER_MIN:
        return [bake_material_job(j) for j in jobs]
    from kescl.cluster import dask_client

    with dask_client(scheduler, workers) as client:
        quiet = [{**j, "show_progress": False} for j in jobs]
        futures = [client.submit(bake_material_job, j, pure=False, key=f"bake-{j['digest']}-{k}")
                   for k, j in enumerate(quiet)]
        results = []
        for j, fut in zip(jobs, futures):
            try:
                results.append(fut.result())
            except Exception as exc:  # the worker itself died
                results.append({"material": j["material"],
                                "error": f"the Dask worker failed ({type(exc).__name__}: {exc})"})
        return results


# --- the bake -------------------------------------------------------------------------

def bake(scene_path: str | os.PathLike, out_dir: str | os.PathLike | None = None,
         show_progress: bool = False, *, purpose: str = "full", include_purposes=(),
         allow_outside: bool = False, scheduler: str | None = None,
         workers: int | None = None) -> BakeReport:
    """Bake the kescl materials that ``scene_path`` renders (see the module's docstring).

    purpose: the material purpose (allPurpose, full, preview); include_purposes:
    render purposes baked besides default and render (guide, proxy);
    allow_outside: read model files outside the scene's folder tree.
    """
    from pxr import Usd, UsdShade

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

    bindings = _geometry_bindings(stage, MATERIAL_PURPOSES[purpose], rendered)
    groups: dict[str, list] = {}       # material key -> its prims (several for instanced ones)
    for prim in _all_prims(stage):
        if prim.IsA(UsdShade.Material):
            groups.setdefault(_material_key(prim), []).append(prim)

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
                report.instanced[name] = [str(_instance_root(p).GetPath()) for p in prims]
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
            options = _options(shader, scene_dir, allow_outside)
            digest = content_hash(options)
        except KesclError as exc:
            report.failed.append((name, str(exc)))
            continue
        manifest = _read_manifest(folder)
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
    results = {r["material"]: r for r in _run_jobs(jobs, scheduler, workers)}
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
            from kescl.energy import albedo_warning
            from kescl.models import load_model

            model_file = entry["options"]["model_file"]
            warning = albedo_warning(load_model(model_file), f"{name} ({model_file})")
            if warning:
                report.warnings.append((name, warning.removeprefix("warning: ")))
        baked.append(entry)
    if not baked:
        return report
    _write_layer(stage, scene, scene_dir, layer_path, baked, report)
    report.layer = layer_path
    return report


def _write_layer(stage, scene: Path, scene_dir: Path, layer_path: Path, baked: list[dict], report) -> None:
    from pxr import Sdf, Usd

    from kescl.models import load_model
    from kescl.usd import StandIn, author_material, record_stand_ins, save_stage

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
        model = load_model(entry["options"]["model_file"])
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
    root = _instance_root(first)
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
        bake_stage.OverridePrim(_instance_root(p).GetPath()).GetReferences().AddReference(
            Sdf.Reference(asset, base), Usd.ListPositionFrontOfPrependList)
