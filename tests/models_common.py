"""Helpers shared by the model tests: kernel-vs-reference comparisons and quadrature."""

import numpy as np

from kescl import geometry as geo
from kescl.cl.evaluate import evaluate
from kescl.tabulate import computed_cells, tabulate_iso, tabulate_iso_reference

PEAK_FLOOR = 1e-6  # values below this fraction of the peak count as zero in relative errors


def rel_err(got, ref, floor_fraction=PEAK_FLOOR):
    ref = np.asarray(ref)
    floor = floor_fraction * ref.max()
    big = ref > floor
    return float(np.max(np.abs(got - ref)[big] / ref[big])) if big.any() else 0.0


def adversarial_pairs():
    """Grazing, theta_h = 0 exactly, theta_d -> 90 deg, and below-horizon pairs."""
    cases = []
    for th in (0.0, 1e-7, 1e-3, 0.3, 0.785, 1.2, 1.5707):
        for td in (0.0, 1e-6, 0.5, 1.2, 1.5, 1.5707, 1.570796):
            for pd in (0.0, 0.4, 1.5707963, 2.0):
                for ph in (0.0, 0.3, 0.7853981, 1.5707963, 2.5):
                    cases.append((th, ph, td, pd))
    th, ph, td, pd = np.array(cases).T
    wi, wo = geo.half_diff_to_dirs(th, ph, td, pd)
    grazing = geo.sph_to_vec(np.full(8, np.radians(89.999)), np.linspace(0, 6, 8))
    wi = np.concatenate([wi, grazing, grazing[::-1]])
    wo = np.concatenate([wo, grazing[::-1], grazing])
    return wi, wo


def kernel_and_reference(model, wi, wo):
    return evaluate(model, wi, wo, "float64"), evaluate(model, wi, wo, "float32"), model.reference(wi, wo)


def directional_albedo(model, theta_i, phi_i, n_theta=256, n_phi=512):
    """Midpoint-rule integral of f(wi, wo) cos(theta_o) over the outgoing hemisphere (reference)."""
    to = (np.arange(n_theta) + 0.5) * (0.5 * np.pi / n_theta)
    po = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    T, P = np.meshgrid(to, po, indexing="ij")
    wo = geo.sph_to_vec(T, P).reshape(-1, 3)
    wi = np.broadcast_to(geo.sph_to_vec(theta_i, phi_i), wo.shape)
    f = model.reference(wi, wo)
    w = (np.cos(T) * np.sin(T)).reshape(-1, 1) * (0.5 * np.pi / n_theta) * (2 * np.pi / n_phi)
    return (f * w).sum(axis=0)


def table_rel_err(model, rng, shape=(45, 45, 90), n_azimuth=16, n_cells=2000):
    """Relative error of the float32 table kernel against the reference on random cells."""
    table = tabulate_iso(model, n_azimuth, "float32", shape=shape, show_progress=False)
    i, j, k, _ = computed_cells(model, shape)
    sel = rng.choice(len(i), min(n_cells, len(i)), replace=False)
    ref = tabulate_iso_reference(model, i[sel], j[sel], k[sel], n_azimuth, shape=shape)
    return rel_err(table.rgb[i[sel], j[sel], k[sel]], ref)


def write_aniso(path, model, shape, reciprocal=True, precision="float32", show_progress=False):
    """Tabulate ``model`` into an anisotropic .bsdf by streaming slabs (as `kescl tabulate`
    does); returns the symmetry statistics and the file size."""
    from kescl.io.aniso import aniso_size, write_aniso_slabs
    from kescl.tabulate_aniso import iter_slabs, symmetry_savings

    write_aniso_slabs(path, shape, reciprocal, iter_slabs(model, shape, reciprocal, precision,
                                                          show_progress))
    return {**symmetry_savings(model, shape, reciprocal), "bytes": aniso_size(shape)}


# The models with the per-cell grid table kernels (kernels/grid.h), and every switch of
# their specialised programs: the KES leaf term, the paper form's grazing cap, both maskings.
def _has_grid_kernels(name):
    from kescl.cl.context import kernel_source
    from kescl.models import MODELS

    return "#define KESCL_GRID" in kernel_source(MODELS[name].kernel_file)


def _grid_models():
    from kescl.models import MODELS

    return tuple(name for name in sorted(MODELS) if _has_grid_kernels(name))


GRID_MODELS = _grid_models()  # found from the kernels, so a new model's table kernel is covered
KES_GRID_VARIANTS = [("kes", {}), ("kes", {"correction_a": 4.0}), ("kes", {"cos_floor": 0.05}),
                     ("kes-microfacet", {}), ("kes-microfacet", {"correction_a": 4.0}),
                     ("kes-microfacet", {"masking": "smith"}),
                     ("kes-microfacet", {"masking": "smith", "correction_a": 4.0})]
GRID_VARIANTS = ([(name, {}) for name in GRID_MODELS if name not in dict(KES_GRID_VARIANTS)]
                 + KES_GRID_VARIANTS)


def variant_model(name, params):
    from kescl.presets import example_model

    model = example_model(name)
    return model.with_params(**params) if params else model


def scalar_tables(model):
    """The same model with its tables on the scalar kescl_brdf kernels (the fallback of models
    without the grid interface): its programs are built with KESCL_NO_GRID."""
    cls = type(model)
    defines = property(lambda self: (*super(scalar, self).kernel_defines, "KESCL_NO_GRID"))
    scalar = type("Scalar" + cls.__name__, (cls,), {"kernel_defines": defines})
    return scalar(model.to_dict()["params"], source=model.source)
