"""Validate USD layers as a pipeline would, in a process that does not import kescl.

    python tests/usd_validate.py LAYER [LAYER ...]

prints one JSON object: {"checker": ..., "errors": [...], "kescl_fabric_found": bool}.
MaterialX's own node definitions of the surfaces kescl writes are registered with
Sdr first (usd-core is built without MaterialX, so its Sdr would not know ND_* nodes
and the type checks would have nothing to check against); kescl_fabric must come
from the environment (kescl usd-plugin-path --env). UsdValidation on usd-core 26.8+,
UsdUtils.ComplianceChecker where it still exists.
"""

import json
import sys
import warnings

import MaterialX as mx
from pxr import Sdf, Sdr, Usd, UsdShade, UsdUtils

MTLX_TO_SDF = {"float": Sdf.ValueTypeNames.Float, "color3": Sdf.ValueTypeNames.Color3f,
               "color4": Sdf.ValueTypeNames.Color4f, "integer": Sdf.ValueTypeNames.Int,
               "boolean": Sdf.ValueTypeNames.Bool, "string": Sdf.ValueTypeNames.String,
               "filename": Sdf.ValueTypeNames.Asset, "vector2": Sdf.ValueTypeNames.Float2,
               "vector3": Sdf.ValueTypeNames.Float3, "vector4": Sdf.ValueTypeNames.Float4}
MTLX_NODES = ("ND_standard_surface_surfaceshader", "ND_open_pbr_surface_surfaceshader")
_KEEP = []


def register_materialx_nodes():
    doc = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), doc)
    stage = Usd.Stage.CreateInMemory()
    for name in MTLX_NODES:
        nodedef = doc.getNodeDef(name)
        shader = UsdShade.Shader.Define(stage, f"/{name}")
        shader.SetShaderId(name)
        shader.SetSourceAsset(Sdf.AssetPath(nodedef.getSourceUri()), "mtlx")
        for inp in nodedef.getActiveInputs():
            if inp.getType() in MTLX_TO_SDF:
                shader.CreateInput(inp.getName(), MTLX_TO_SDF[inp.getType()])
        out = shader.CreateOutput("out", Sdf.ValueTypeNames.Token)
        out.SetSdrMetadataByKey("renderType", "terminal surface")
        for result in UsdShade.ShaderDefUtils.GetDiscoveryResults(shader, stage.GetRootLayer().identifier):
            Sdr.Registry().AddDiscoveryResult(result)
    _KEEP.append(stage)


def validate(paths):
    if hasattr(UsdUtils, "ComplianceChecker"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            checker = UsdUtils.ComplianceChecker()
            for p in paths:
                checker.CheckCompliance(p)
        return "UsdUtils.ComplianceChecker", checker.GetErrors() + checker.GetFailedChecks() + checker.GetWarnings()
    from pxr import UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    errors = []
    for p in paths:
        errors += [f"{e.GetValidator().GetMetadata().name}: {e.GetMessage()}"
                   for e in context.Validate(Usd.Stage.Open(p))]
    return "UsdValidation", errors


if __name__ == "__main__":
    register_materialx_nodes()
    found = bool(Sdr.Registry().GetShaderNodeByIdentifier("kescl_fabric"))
    checker, errors = validate(sys.argv[1:])
    print(json.dumps({"checker": checker, "errors": errors, "kescl_fabric_found": found,
                      "kescl_imported": "kescl" in sys.modules}))
