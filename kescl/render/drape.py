"""The drape: a heightfield of soft folds over the square [-1, 1]^2, its slopes and its bound.

One definition for both geometry passes: the device marches the same table
(DRAPE_FOLDS, DRAPE_BUMP) in kernels/render_view.cl.
"""

from __future__ import annotations

import numpy as np

# Drape heightfield: (amplitude, kx, ky, phase, wander amplitude, wander ky, wander phase).
# Folds run mostly along the warp (y) and wander; a broad bump lifts one side.
DRAPE_FOLDS = ((0.07, 7.0, 0.0, 0.0, 1.0, 1.9, 0.3),
               (0.05, 1.5, 3.0, 0.7, 0.0, 0.0, 0.0))
DRAPE_BUMP = (0.12, 0.35, -0.25, 0.45)     # (height, x0, y0, width)
DRAPE_STEP = 0.04                          # ray-march step along the view ray (world units)
DRAPE_ON_SURFACE = 1e-4                    # a hit's height error, well above the bisection's
DRAPE_BISECTIONS = 8          # then one linear step: ~1e-6 of a unit


def drape_height(x: np.ndarray, y: np.ndarray, slopes: bool = True):
    """The drape's height h(x, y) and, with slopes, (dh/dx, dh/dy): wandering folds and a bump."""
    h = np.zeros_like(x)
    hx = np.zeros_like(x) if slopes else None
    hy = np.zeros_like(x) if slopes else None
    for amp, kx, ky, phase, wamp, wky, wphase in DRAPE_FOLDS:
        arg = kx * x + ky * y + phase
        if wamp:
            arg = arg + wamp * np.sin(wky * y + wphase)
        h += amp * np.sin(arg)
        if slopes:
            ca = amp * np.cos(arg)
            hx += ca * kx
            hy += ca * (ky + wamp * wky * np.cos(wky * y + wphase))
    height, x0, y0, width = DRAPE_BUMP
    g = height * np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / width ** 2)
    h += g
    if slopes:
        hx += g * (-2.0 * (x - x0) / width ** 2)
        hy += g * (-2.0 * (y - y0) / width ** 2)
    return h, hx, hy


def _drape_bound() -> float:
    return sum(f[0] for f in DRAPE_FOLDS) + DRAPE_BUMP[0]
