"""Scene: everything a preview needs besides the BRDF."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from kescl.errors import KesclError
from kescl.render.camera import DEFAULT_FOV_DEG, _unit, direction
from kescl.render.lights import DEFAULT_ENV_LIGHTS, DEFAULT_LIGHT_DEG, Light, environment_lights, read_exr_rgb
from kescl.render.reference import SurfaceSamples, surface_samples

SEED_DYE = (0.55, 0.04, 0.06)   # the seed renders its black fabric dyed red (Fig. 25): a tint


@dataclass
class Scene:
    """Everything a preview needs besides the BRDF (angles in radians, directions as world vectors).

    shape: sphere, swatch or drape. width, height: pixels (height defaults to
    width). view_dir, light_dir: unit vectors toward the camera and the light
    (None: the camera at DEFAULT_VIEW_DEG, theta 40, phi -90 degrees; the light
    at DEFAULT_LIGHT_DEG[shape]). fov: vertical field of view in radians
    (default DEFAULT_FOV_DEG, 30 degrees), 0 for an orthographic camera. spp: sub-pixel samples.
    light_rgb: the light's irradiance at normal incidence (0: environment only).
    env: a lat-long EXR path or (H, W, 3) radiance array, sampled by
    env_lights median-cut lights, times env_scale. orientation: the weft's
    angle psi from the shape's reference tangent. tint: a Lambertian dye
    albedo (RGB) added to the BRDF as tint / pi (the seed's black fabric, dyed).
    precision: float32 or float64 kernel.
    """

    shape: str = "sphere"
    width: int = 256
    height: int | None = None
    view_dir: object = None
    light_dir: object = None
    fov: float = math.radians(DEFAULT_FOV_DEG)
    spp: int = 4
    light_rgb: object = (1.0, 1.0, 1.0)
    env: object = None
    env_lights: int = DEFAULT_ENV_LIGHTS
    env_scale: float = 1.0
    orientation: float = 0.0
    tint: object = None
    precision: str = "float32"

    def samples(self) -> SurfaceSamples:
        return surface_samples(self.shape, self.width, self.height, self.view_dir, self.fov, self.spp)

    def lights(self) -> list[Light]:
        lights = []
        rgb = np.broadcast_to(np.asarray(self.light_rgb, dtype=np.float64), (3,))
        if np.any(rgb != 0):
            d = (direction(*np.radians(DEFAULT_LIGHT_DEG[self.shape])) if self.light_dir is None
                 else self.light_dir)
            lights.append(Light(_unit(d, "light"), rgb.copy()))
        if self.env is not None:
            image = read_exr_rgb(self.env) if isinstance(self.env, (str, os.PathLike)) else self.env
            lights += environment_lights(image, self.env_lights, self.env_scale)
        if not lights:
            raise KesclError("nothing lights the scene: give a light (non-zero --light-rgb) or --env.")
        return lights
