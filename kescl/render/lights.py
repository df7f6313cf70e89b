"""Directional lights: the default key light per shape, and environment maps by median cut."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kescl.errors import KesclError
from kescl.render.camera import _unit, direction
from kescl.render.image import LUMINANCE

# Light, same angles, per shape: on the sphere from above the camera's left; behind the flat
# cloths, so that the camera sees their sheen (a grazing satin highlight).
DEFAULT_LIGHT_DEG = {"sphere": (55.0, -130.0), "swatch": (45.0, 75.0), "drape": (45.0, 75.0)}
DEFAULT_ENV_LIGHTS = 64


@dataclass(frozen=True)
class Light:
    """A directional light: unit world direction toward the light, RGB irradiance at normal incidence."""

    direction: np.ndarray
    irradiance: np.ndarray


def read_exr_rgb(path) -> np.ndarray:
    """An EXR image's R, G, B channels as float64 (H, W, 3), through the EXR reader of io/exr.py."""
    from kescl.io.exr import read_rgb_image

    path = Path(path)
    if not path.exists():
        raise KesclError(f"{path}: no such environment map; check the path.")
    rgb = read_rgb_image(path)
    if not np.all(np.isfinite(rgb)) or np.any(rgb < 0):
        raise KesclError(f"{path}: the environment map holds NaN, Inf or negative radiance.")
    return rgb


def environment_lights(env: np.ndarray, count: int = DEFAULT_ENV_LIGHTS, scale: float = 1.0) -> list[Light]:
    """A lat-long environment (H, W, 3 radiance) as ``count`` directional lights by median cut.

    Row 0 is the world zenith (+z), the last row the nadir; column u sits at
    azimuth phi = 2 pi (u + 1/2) / W from +x toward +y. The region holding the
    most energy (luminance x solid angle) is split at its energy median along
    its longer angular side until there are ``count`` regions; each becomes a
    light at its energy centroid carrying the region's integral of L d omega,
    so the lights' total irradiance equals the map's (Debevec 2005, "A median
    cut algorithm for light probe sampling").
    """
    env = np.asarray(env, dtype=np.float64) * scale
    if env.ndim != 3 or env.shape[2] != 3:
        raise KesclError(f"an environment map is an (H, W, 3) RGB image, got shape {list(env.shape)}.")
    if count < 1:
        raise KesclError(f"--env-lights must be at least 1, got {count}.")
    H, W, _ = env.shape
    theta = (np.arange(H) + 0.5) * (math.pi / H)
    phi = (np.arange(W) + 0.5) * (2.0 * math.pi / W)
    d_omega = (math.pi / H) * (2.0 * math.pi / W) * np.sin(theta)
    power = env * d_omega[:, None, None]                      # L d omega per pixel, RGB
    energy = power @ np.array([0.2126, 0.7152, 0.0722])       # luminance weight of each pixel
    sat = np.zeros((H + 1, W + 1))
    sat[1:, 1:] = energy.cumsum(0).cumsum(1)

    def total(r0, r1, c0, c1):
        return sat[r1, c1] - sat[r0, c1] - sat[r1, c0] + sat[r0, c0]

    heap = [(-total(0, H, 0, W), 0, H, 0, W)]
    done = []
    while heap and len(heap) + len(done) < count:
        e, r0, r1, c0, c1 = heapq.heappop(heap)
        if r1 - r0 == 1 and c1 - c0 == 1:
            done.append((r0, r1, c0, c1))
            continue
        width_ang = (c1 - c0) * math.sin(theta[(r0 + r1) // 2])
        if (c1 - c0 > 1 and width_ang >= (r1 - r0)) or r1 - r0 == 1:
            cum = np.array([total(r0, r1, c0, c) for c in range(c0 + 1, c1)])
            cut = c0 + 1 + int(np.argmin(np.abs(cum - 0.5 * (-e))))
            parts = [(r0, r1, c0, cut), (r0, r1, cut, c1)]
        else:
            cum = np.array([total(r0, r, c0, c1) for r in range(r0 + 1, r1)])
            cut = r0 + 1 + int(np.argmin(np.abs(cum - 0.5 * (-e))))
            parts = [(r0, cut, c0, c1), (cut, r1, c0, c1)]
        for p in parts:
            heapq.heappush(heap, (-total(*p), *p))
    lights = []
    for _, *region in heap:
        done.append(tuple(region))
    for r0, r1, c0, c1 in done:
        block = power[r0:r1, c0:c1]
        w = energy[r0:r1, c0:c1]
        dirs = direction(*np.meshgrid(theta[r0:r1], phi[c0:c1], indexing="ij"))
        centroid = (dirs * (w if w.sum() > 0 else np.ones_like(w))[..., None]).sum((0, 1))
        lights.append(Light(_unit(centroid, "environment light"), block.sum((0, 1))))
    return lights


def card_irradiance(lights) -> float:
    """Luminance of the irradiance on a card turned toward the brightest light: the most that
    any surface point receives, max over the lights' directions of sum E_k max(cos, 0)."""
    if not lights:
        return 0.0
    dirs = np.stack([light.direction for light in lights])
    lum = np.array([float(light.irradiance @ LUMINANCE) for light in lights])
    return float(np.max(np.maximum(dirs @ dirs.T, 0.0) @ lum))
