"""Captures for the fitting tests, built without the virtual device (fast), and checks of them.

The poses are the capture plans' own (kescl.capture.plans); values come from a
model's float64 reference or the virtual fabric's true BRDF, optionally with
multiplicative Gaussian noise.
"""

from __future__ import annotations

import numpy as np

from kescl.capture.fabric import VirtualFabric
from kescl.capture.file import Capture
from kescl.capture.plans import full_plan, specular_plan
from kescl.geometry import angles_to_dirs

SPECULAR_POSES = np.array(specular_plan())
FULL_REDUCED_POSES = np.array(full_plan(reduced=True))


def synthetic_capture(brdf, poses, noise: float = 0.0, seed: int = 0, meta: dict | None = None) -> Capture:
    """A Capture at ``poses`` (N, 4 degrees) with values brdf(wi, wo) * (1 + noise * N(0, 1))."""
    poses = np.asarray(poses, dtype=np.float64)
    wi, wo = angles_to_dirs(*np.radians(poses).T)
    f = np.asarray(brdf(wi, wo), dtype=np.float64)
    if noise:
        f = f * (1.0 + noise * np.random.default_rng(seed).standard_normal(f.shape))
    return Capture(meta=dict(meta or {}), theta_i=poses[:, 0].copy(), phi_i=poses[:, 1].copy(),
                   theta_o=poses[:, 2].copy(), phi_o=poses[:, 3].copy(), value=np.maximum(f, 0.0))


def model_capture(model, poses, noise: float = 0.0, seed: int = 0) -> Capture:
    return synthetic_capture(model.reference, poses, noise, seed)


def fabric_capture(poses, noise: float = 0.0, seed: int = 0) -> Capture:
    return synthetic_capture(VirtualFabric("satin").true_brdf, poses, noise, seed)


def test_specular_poses_are_the_seed_plan():
    assert SPECULAR_POSES.shape == (116, 4)
    np.testing.assert_allclose(SPECULAR_POSES[:, 0] + SPECULAR_POSES[:, 2], 90.0)


def test_noise_is_multiplicative_and_seeded():
    cap_a = fabric_capture(SPECULAR_POSES, noise=0.01, seed=3)
    cap_b = fabric_capture(SPECULAR_POSES, noise=0.01, seed=3)
    clean = fabric_capture(SPECULAR_POSES)
    np.testing.assert_array_equal(cap_a.value, cap_b.value)
    ratio = cap_a.value / clean.value
    assert 0.005 < np.std(ratio) < 0.015


def test_fit_code_names_no_model():
    """kescl/fit branches on what a model declares (Model.seed_curves, energy_budget, ...), never on its name."""
    import re
    from pathlib import Path

    import kescl.fit
    from kescl.models import MODELS

    quoted = re.compile("[\"'](" + "|".join(re.escape(n) for n in MODELS) + ")[\"']")
    for path in sorted(Path(kescl.fit.__file__).parent.glob("*.py")):
        hits = quoted.findall(path.read_text())
        assert not hits, (path.name, hits)
