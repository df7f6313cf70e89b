"""Preview renders of a fabric BRDF: a sphere, a flat swatch or a draped cloth (`kescl render`).

The picture is the direct lighting of one view, a pinhole camera with a 30
degree vertical field of view by default (fov 0: orthographic):

    L(pixel) = sum over lights of (f(wi, wo) + dye / pi) * max(cos theta_i, 0) * E

with wi, wo the light and view directions in the fabric frame of the surface
point (x weft, y warp, z normal; docs/architecture.md), E each light's
irradiance at normal incidence (RGB) and f the model or table being
previewed. There are no cast shadows and no interreflection: a preview shows
the BRDF, not a scene.

World frame: z up. The swatch is the square [-1, 1]^2 in the xy plane with
its weft along x, so a swatch render of light (theta_i, phi_i) and camera
(theta_o, phi_o) shows f at exactly those fabric-frame angles. The sphere
(unit radius) takes the weft as world x projected onto its tangent plane
(the frame is undefined at the two points n = +-x, on the limb in the default
view). The drape is a heightfield of soft folds over the same square whose
weft follows the cloth's x lines, t = normalize(1, 0, dh/dx), so the threads
and the anisotropic highlight bend with the folds.

Division of work, all on the OpenCL device (:class:`Renderer`): the geometry
pass (geometry_{shape} in kernels/render_view.cl) casts every sub-pixel ray
and stores the hit and its tangent frame; the shading pass (kernels/render.cl)
lights them, one launch per light, with the model's own kescl_brdf or a table
lookup (kernels/table_merl.cl, table_aniso.cl); resolve_pixels averages each
pixel's samples. The host only tone-maps. Fabric orientation psi (the weft's
angle from the geometric tangent) is two kernel arguments, so a turntable
reuses the geometry. An environment map (lat-long EXR) becomes a set of
directional lights by median cut.

The modules, in the order a render uses them:

- :mod:`~kescl.render.sources`: what is rendered, a model or a table adapted to look like one;
- :mod:`~kescl.render.camera`: view defaults, framing and the rays of every sample;
- :mod:`~kescl.render.drape`: the drape's heightfield, shared by both geometry passes;
- :mod:`~kescl.render.lights`: directional lights and environment maps;
- :mod:`~kescl.render.scene`: :class:`Scene`, everything but the BRDF;
- :mod:`~kescl.render.device`: :class:`Renderer` and its buffer pool, :func:`render`, :func:`turntable`;
- :mod:`~kescl.render.reference`: the float64 NumPy twin of the device passes, for tests and
  the render benchmark (kescl.bench.render);
- :mod:`~kescl.render.image`: exposure (keyed on the light), tone mapping, PNG and EXR output.
"""

from kescl.render.camera import (DEFAULT_FOV_DEG, DEFAULT_VIEW_DEG, MAX_FOV_DEG, SHAPES, _framing,
                                 direction)
from kescl.render.device import VIEW_FILES, RenderResult, Renderer, render, render_layers, turntable
from kescl.render.drape import DRAPE_BUMP, DRAPE_FOLDS, _drape_bound, drape_height
from kescl.render.image import LUMINANCE, auto_exposure, contact_sheet, save_exr, save_png, tone_map
from kescl.render.lights import (DEFAULT_ENV_LIGHTS, DEFAULT_LIGHT_DEG, Light, card_irradiance,
                                 environment_lights, read_exr_rgb)
from kescl.render.reference import SurfaceSamples, reference_radiance, surface_samples
from kescl.render.scene import SEED_DYE, Scene
from kescl.render.sources import AnisoTableBRDF, MerlTableBRDF, load_source

__all__ = ["AnisoTableBRDF", "DEFAULT_ENV_LIGHTS", "DEFAULT_FOV_DEG", "DEFAULT_LIGHT_DEG",
           "DEFAULT_VIEW_DEG", "DRAPE_BUMP", "DRAPE_FOLDS", "LUMINANCE", "Light", "MAX_FOV_DEG",
           "MerlTableBRDF", "RenderResult", "Renderer", "SEED_DYE", "SHAPES", "Scene", "SurfaceSamples",
           "auto_exposure", "card_irradiance", "contact_sheet", "direction", "drape_height", "environment_lights",
           "load_source", "read_exr_rgb", "reference_radiance", "render", "render_layers",
           "save_exr", "save_png", "surface_samples", "tone_map", "turntable"]
