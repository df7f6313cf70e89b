"""The USD stand-in's error on the shipped presets and the demo's fitted satin (BENCHMARKS.md).

    python examples/standin_errors.py [--baseline OLD_USD_PY] [--reference model|capped]

For each model: the stand-in kescl writes now (MaterialX standard_surface with the
lobes the fit keeps, evaluated as MaterialX defines it; "OpenPBR" is the median
error of the open_pbr_surface variant the layer maps those lobes onto) against one anisotropic GGX
lobe plus sheen as an earlier kescl fitted it (--baseline: that version's
kescl/usd.py, e.g. from `git show REV:kescl/usd.py`), all over kescl.standin's fit
direction set, in kescl.standin.fit_metrics' terms. --reference capped fits and
measures both against what a renderable material's tables hold for the paper-form
models (kes, the demo's satin): the model after `--grazing-cap auto`
(kescl.energy.renderable); other models are their own reference either way.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
import time
from pathlib import Path


def demo_satin():
    """The demo's satin: its captures and seed-mode fit (kescl.demo's steps 1-3)."""
    from kescl.capture import capture_sim
    from kescl.fit import fit_model

    with tempfile.TemporaryDirectory() as tmp:
        spec = capture_sim("specular", Path(tmp) / "s.capture", seed=0, fabric="satin")
        full = capture_sim("full", Path(tmp) / "f.capture", seed=1, fabric="satin", reduced=True)
        model, _ = fit_model([spec, full], "kes", mode="seed", seed=0, fix={"specular": 1.0})
    return model


def baseline_values(path: str, model, wi, wo):
    spec = importlib.util.spec_from_file_location("kescl_usd_baseline", path)
    old = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = old
    spec.loader.exec_module(old)
    from kescl.models.ggx import GGXAniso

    from kescl.materialx import standard_surface_brdf
    from kescl.standin import standard_surface_roughness

    fit = old.fit_surface(model)
    sheen = (fit.sheen * old.sheen_lobe(wi, wo, fit.sheen_roughness))[:, None] * fit.sheen_color[None, :]
    as_kescl = GGXAniso(fit.ggx_params()).reference(wi, wo) + sheen
    # the same values as that version wrote them into standard_surface, drawn as MaterialX draws it
    r, a, rot = standard_surface_roughness(fit.alpha_x, fit.alpha_y)
    inputs = {"base_color": tuple(fit.diffuse), "specular": 1.0, "specular_color": tuple(fit.specular),
              "specular_roughness": r, "specular_anisotropy": a, "specular_rotation": rot, "specular_IOR": fit.eta}
    if fit.sheen > 0:
        inputs.update(sheen=fit.sheen, sheen_color=tuple(fit.sheen_color), sheen_roughness=fit.sheen_roughness)
    return as_kescl, standard_surface_brdf(inputs, wi, wo), fit.eta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help="an earlier kescl/usd.py whose single-lobe fit to compare against")
    ap.add_argument("--reference", choices=("model", "capped"), default="model",
                    help="what both fits approximate: the model, or its grazing-capped renderable form")
    args = ap.parse_args()
    from kescl.energy import CAP_MODELS, renderable
    from kescl.materialx import standard_surface_brdf
    from kescl.presets import example_model
    from kescl.standin import fit_directions, fit_metrics, fit_surface

    wi, wo = fit_directions()
    models = [(n, example_model(n)) for n in ("kes", "kes-microfacet", "ggx-aniso", "ward-aniso")]
    from kescl.models import model_from_dict
    from kescl.presets import example_text
    import json
    models.insert(2, ("kes-twill", model_from_dict(json.loads(example_text("kes-twill.json")))))
    models.insert(0, ("demo satin", demo_satin()))
    if args.reference == "capped":
        models = [(n, renderable(m, "auto")[0] if m.name in CAP_MODELS else m) for n, m in models]
    print(f"reference: {args.reference}")
    print(f"{'model':<16} {'lobes':<22} {'eta':>5} {'median':>7} {'p90':>6} {'decades':>8} {'OpenPBR':>8}   "
          f"{'base (kescl GGX)':>16} {'base (MaterialX)':>16} {'base eta':>8}  fit s")
    for name, model in models:
        ref = model.reference(wi, wo)
        t0 = time.perf_counter()
        fit = fit_surface(model)
        dt = time.perf_counter() - t0
        m = fit_metrics(standard_surface_brdf(fit.inputs, wi, wo), ref)
        base = ""
        if args.baseline:
            own, network, eta = baseline_values(args.baseline, model, wi, wo)
            base = (f"{fit_metrics(own, ref)['median_rel']:>16.1%} {fit_metrics(network, ref)['median_rel']:>16.1%} "
                    f"{eta:>8.2f}")
        lobes = "+".join(["specular", *fit.lobes])
        print(f"{name:<16} {lobes:<22} {fit.eta:>5.2f} {m['median_rel']:>7.1%} {m['p90_rel']:>6.1%} "
              f"{m['rms_decades']:>8.3f} {fit.open_pbr_metrics['median_rel']:>8.1%}   {base}  {dt:5.1f}")


if __name__ == "__main__":
    main()
