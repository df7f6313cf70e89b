"""Reading a scene for `kescl bake` as a renderer would (the rules are in :mod:`kescl.bake`).

The scene's stage opened with one sentence for what USD cannot read; its kescl
shaders; which geometry each material is bound to by USD's own resolution
(ComputeBoundMaterial, over gprims and material-bind subsets) and whether that
geometry renders (active, visible, a rendered purpose); and the instancing
functions that map a material in a prototype to one key and to its instances.
"""

from __future__ import annotations

import stat
from pathlib import Path

from kescl.errors import KesclError

MATERIAL_PURPOSES = {"allPurpose": "", "full": "full", "preview": "preview"}
RENDERED_PURPOSES = ("default", "render")
OPTIONAL_PURPOSES = ("guide", "proxy")
MAX_SCENE_BYTES = 1 << 30      # a scene layer larger than this is refused before USD reads it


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

    from kescl.usdplugin import KESCL_SHADER_ID

    for prim in Usd.PrimRange(material.GetPrim(), Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)):
        shader = UsdShade.Shader(prim)
        if shader and shader.GetShaderId() == KESCL_SHADER_ID:
            return shader
    return None


def all_prims(stage):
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


def geometry_bindings(stage, material_purpose: str, rendered: tuple[str, ...]):
    """{material path: [(geometry path, state)]} over gprims and material-bind geometry subsets."""
    from pxr import UsdGeom, UsdShade

    bindings: dict[str, list[tuple[str, str]]] = {}
    for prim in all_prims(stage):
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


def material_key(prim) -> str:
    """Materials inside a prototype share one key, their prototype's path."""
    return str(prim.GetPrimInPrototype().GetPath()) if prim.IsInstanceProxy() else str(prim.GetPath())


def instance_root(prim):
    """The nearest instance above an instance proxy."""
    p = prim.GetParent()
    while p and not p.IsInstance():
        p = p.GetParent()
    return p
