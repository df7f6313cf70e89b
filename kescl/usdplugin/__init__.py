"""kescl's USD plugin: this folder holds plugInfo.json (a resource plugin named "kescl")
and the Sdr shader definition kescl_fabric.usda (formats/usd-material.md, "The kescl
shader"); this module says where the folder is, which environment lets any USD
process find the shader, and registers it with Sdr inside a process that has not.
"""

from __future__ import annotations

from pathlib import Path

KESCL_SHADER_ID = "kescl_fabric"


def plugin_path() -> Path:
    """The folder of kescl's USD plugin: plugInfo.json and the shader definition kescl_fabric.usda."""
    return Path(__file__).resolve().parent


def plugin_environment() -> dict:
    """The settings that let any USD process find kescl's shader definition.

    PXR_PLUGINPATH_NAME registers the plugin (Plug finds "kescl" and its
    resources); Sdr's filesystem discovery reads the definition from
    PXR_SDR_FS_PLUGIN_SEARCH_PATHS for the extensions in PXR_SDR_FS_PLUGIN_ALLOWED_EXTS.
    PXR_PLUGINPATH_NAME alone cannot do: Sdr instantiates discovery plugins only
    through compiled factories, and usd-core's own read nothing from other plugins
    (formats/usd-material.md, "The kescl shader", gives the evidence).
    """
    folder = str(plugin_path())
    return {"PXR_PLUGINPATH_NAME": folder, "PXR_SDR_FS_PLUGIN_SEARCH_PATHS": folder,
            "PXR_SDR_FS_PLUGIN_ALLOWED_EXTS": "usda"}


def shader_definition_layer():
    """The stage of kescl's shader definition (the shipped kescl_fabric.usda)."""
    from pxr import Usd

    return Usd.Stage.Open(str(plugin_path() / f"{KESCL_SHADER_ID}.usda"))


_REGISTERED = []


def register_shader_definitions() -> None:
    """Make kescl's shader known to Sdr in this process (when the environment has not already)."""
    from pxr import Sdr, UsdShade

    if _REGISTERED or Sdr.Registry().GetShaderNodeByIdentifier(KESCL_SHADER_ID):
        return
    stage = shader_definition_layer()
    shader = UsdShade.Shader(stage.GetPrimAtPath(f"/{KESCL_SHADER_ID}"))
    uri = stage.GetRootLayer().identifier
    for result in UsdShade.ShaderDefUtils.GetDiscoveryResults(shader, uri):
        Sdr.Registry().AddDiscoveryResult(result)
    _REGISTERED.append(stage)  # the parser reads the layer back by its identifier: keep it alive
