"""How many fabric rotations the isotropic MERL average needs, and what each count costs.

For each case (an example model name, a strongly anisotropic lobe from
kescl.bench.rotations.STRONG_LOBES, or an integrand with kinks in the rotation
from kescl.bench.rotations.KINKED_CASES) and rotation count: the float32 table's
wall time and its largest relative error over cells above 1e-6 of the peak,
against a converged float64 rotation average; the count the model's lobe
picks (kescl.tabulate.rotations_for) is marked "chosen". One JSON line each.
Run: python examples/azimuth_convergence.py [CASE ...]
"""

from kescl.bench.rotations import main

if __name__ == "__main__":
    main()
