"""How accurate MoonRay's three table lookups are on kescl's anisotropic tables, by sampling.

For each sampling convention (lower edges, MoonRay's; centres) and each of MoonRay's
Interpolation modes (kescl.io.aniso.lookup reimplements them), the relative error
against the model's float64 reference at random direction pairs (both within 80 deg
of the normal, model value above 1% of its peak over the set). Prints one line per
case; formats/merl-aniso.md quotes the figures.

    python examples/moonray_lookup_accuracy.py [N_TH,N_PH,N_TD,N_PD] [pairs]
"""

import sys

import numpy as np

from kescl.io.aniso import INTERPOLATIONS, lookup
from kescl.presets import example_model
from kescl.tables import SAMPLINGS
from kescl.tabulate_aniso import tabulate_aniso


def random_pairs(n: int, seed: int = 7, max_theta_deg: float = 80.0):
    rng = np.random.default_rng(seed)
    cos_max = np.cos(np.radians(max_theta_deg))

    def dirs():
        z = rng.uniform(cos_max, 1.0, n)
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        r = np.sqrt(1.0 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)

    return dirs(), dirs()


def lookup_errors(model, shape, n_pairs: int = 5000, seed: int = 7) -> dict:
    """{(sampling, interp): (median, 90th percentile) relative error} over luminance-like sums."""
    wi, wo = random_pairs(n_pairs, seed)
    ref = model.reference(wi, wo).sum(axis=1)
    keep = ref > 0.01 * ref.max()
    out = {}
    for sampling in SAMPLINGS:
        table = tabulate_aniso(model, shape, sampling=sampling)
        for interp in INTERPOLATIONS:
            got = lookup(table, wi, wo, interp).sum(axis=1)
            rel = np.abs(got - ref)[keep] / ref[keep]
            out[sampling, interp] = (float(np.median(rel)), float(np.percentile(rel, 90)))
    return out


if __name__ == "__main__":
    shape = tuple(int(x) for x in sys.argv[1].split(",")) if len(sys.argv) > 1 else (45, 180, 45, 90)
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 5000
    model = example_model("kes")
    for (sampling, interp), (med, p90) in lookup_errors(model, shape, n).items():
        print(f"{'x'.join(map(str, shape))} {sampling:10s} {interp:13s} median {100 * med:6.2f}%  "
              f"90th percentile {100 * p90:6.2f}%")
