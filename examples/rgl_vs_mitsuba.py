"""kescl's RGL files in Mitsuba 3's `measured` BSDF: eval, sampling and a render, measured.

Needs the optional extra (`pip install '.[mitsuba]'`); runs on the scalar_rgb
variant, which needs no LLVM. Three checks, each printing its figures:

* eval: Mitsuba's eval (f cos theta_o) at random direction pairs against the
  model's float64 reference: median and 90th-percentile relative error of the
  luminance where the model is above 1% of its peak over the set;
* chi-square: Mitsuba's sample() histogrammed on an equal-area sphere grid
  against its pdf() integrated over the cells, pooled and Sidak-corrected as
  mitsuba.chi2.ChiSquareTest does (that class needs a JIT variant);
* render: a Mitsuba render of the unit sphere (orthographic camera, one
  directional light, `direct` integrator) against `kescl render` of the
  model with the same camera, light and fabric frame: mean relative error of
  the luminance over pixels both cover fully, where the image is above 2% of
  its peak. Mitsuba's sphere has its tangent along its local azimuth, so the
  sphere's local z is world x and kescl's weft is turned by 90 degrees
  (kescl's weft is world x projected onto the tangent plane).

    python examples/rgl_vs_mitsuba.py [MODEL.json] [OUT.rgl.bsdf]
"""

from __future__ import annotations

import math
import sys

import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def mitsuba():
    import mitsuba as mi

    if mi.variant() != "scalar_rgb":
        mi.set_variant("scalar_rgb")
    return mi


def load_measured(path):
    mi = mitsuba()
    return mi.load_dict({"type": "measured", "filename": str(path)})


def _interaction(mi, wi):
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(*map(float, wi))
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    return si


def random_pairs(n: int, seed: int = 1, max_theta_deg: float = 80.0):
    rng = np.random.default_rng(seed)

    def dirs():
        z = rng.uniform(math.cos(math.radians(max_theta_deg)), 1.0, n)
        phi = rng.uniform(-math.pi, math.pi, n)
        r = np.sqrt(1.0 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)

    return dirs(), dirs()


def eval_error(path, model, n: int = 2000, seed: int = 1) -> dict:
    """Relative error of Mitsuba's eval of the file against the model (see the module doc)."""
    mi = mitsuba()
    bsdf = load_measured(path)
    ctx = mi.BSDFContext()
    wi, wo = random_pairs(n, seed)
    ref = (model.reference(wi, wo) * wo[:, 2:3]) @ LUMINANCE
    got = np.array([np.array(bsdf.eval(ctx, _interaction(mi, a), mi.Vector3f(*map(float, b))))
                    for a, b in zip(wi, wo)]) @ LUMINANCE
    keep = ref > 0.01 * ref.max()
    rel = np.abs(got - ref)[keep] / ref[keep]
    return {"median": float(np.median(rel)), "p90": float(np.percentile(rel, 90)), "pairs": int(keep.sum())}


def chi2_test(path, wi, samples: int = 1_000_000, res_phi: int = 48, res_z: int = 24, ires: int = 8,
              seed: int = 0, alpha: float = 0.01, tests: int = 1) -> dict:
    """Pearson's chi-square of Mitsuba's sample() against its pdf() for incidence ``wi``.

    One million samples, mitsuba.chi2's own default: at 200,000 the satin's (30, 20) degree
    incidence read p = 0.0006 while 50,000 and 800,000 prefixes of the same stream read
    0.15 and 0.18, a chance low rather than a trend; a million holds p at 0.17 and 0.48
    for the two tested incidences."""
    from scipy.stats import chi2

    mi = mitsuba()
    bsdf = load_measured(path)
    ctx = mi.BSDFContext()
    si = _interaction(mi, wi)
    rng = np.random.default_rng(seed)
    u = rng.random((samples, 3))
    hist = np.zeros((res_z, res_phi))
    for a, b, c in u:
        bs, weight = bsdf.sample(ctx, si, float(a), mi.Point2f(float(b), float(c)))
        if bs.pdf > 0 and np.any(np.array(weight) > 0):
            w = np.array(bs.wo)
            x = (math.atan2(w[1], w[0]) + math.pi) / (2 * math.pi)
            y = (np.clip(w[2], -1, 1) + 1) / 2
            hist[min(int(y * res_z), res_z - 1), min(int(x * res_phi), res_phi - 1)] += 1
    # expected counts: pdf integrated over each cell (midpoints of ires x ires sub-cells)
    cell_area = (2 * math.pi / res_phi) * (2.0 / res_z)
    expected = np.zeros_like(hist)
    sub = (np.arange(ires) + 0.5) / ires
    for j in range(res_z):
        for i in range(res_phi):
            total = 0.0
            for sy in sub:
                z = -1 + 2 * (j + sy) / res_z
                r = math.sqrt(max(0.0, 1 - z * z))
                for sx in sub:
                    phi = -math.pi + 2 * math.pi * (i + sx) / res_phi
                    total += bsdf.pdf(ctx, si, mi.Vector3f(r * math.cos(phi), r * math.sin(phi), z))
            expected[j, i] = total / ires ** 2 * cell_area * samples
    obs, exp = hist.ravel(), expected.ravel()
    order = np.argsort(exp)
    obs, exp = obs[order], exp[order]
    # pool the cells expected to hold fewer than 5 samples into one, as mitsuba.chi2 does
    low = exp < 5
    pooled_obs = np.concatenate([[obs[low].sum()], obs[~low]]) if low.any() else obs
    pooled_exp = np.concatenate([[exp[low].sum()], exp[~low]]) if low.any() else exp
    keep = pooled_exp > 0
    stat = float(np.sum((pooled_obs[keep] - pooled_exp[keep]) ** 2 / pooled_exp[keep]))
    dof = int(keep.sum()) - 1
    p_value = float(chi2.sf(stat, dof))
    threshold = 1.0 - (1.0 - alpha) ** (1.0 / tests)   # Sidak correction
    return {"p_value": p_value, "threshold": threshold, "passed": p_value > threshold,
            "dof": dof, "expected_total": float(exp.sum()), "observed_total": float(obs.sum())}


def render_error(path, model, width: int = 64, spp: int = 64) -> dict:
    """Mean relative error of a Mitsuba render of the file against kescl's render of the model."""
    from kescl import render as R

    mi = mitsuba()
    view = R.direction(*np.radians(R.DEFAULT_VIEW_DEG))
    light = R.direction(*np.radians(R.DEFAULT_LIGHT_DEG["sphere"]))
    ours = R.render_layers(model, shape="sphere", width=width, view_dir=view, light_dir=light,
                           fov=0.0, spp=16, orientation=math.radians(90.0))
    from kescl.render.camera import FRAME_MARGIN, _camera_basis

    _, up = _camera_basis(view)
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
        "sensor": {"type": "orthographic",
                   "to_world": T().look_at(origin=(10 * view).tolist(), target=[0, 0, 0], up=up.tolist())
                   @ T().scale([FRAME_MARGIN, FRAME_MARGIN, 1.0]),
                   "film": {"type": "hdrfilm", "width": width, "height": width,
                            "rfilter": {"type": "box"}, "pixel_format": "rgba"},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "sphere": {"type": "sphere", "to_world": T().look_at(origin=[0, 0, 0], target=[1, 0, 0], up=[0, 0, 1]),
                   "bsdf": {"type": "measured", "filename": str(path)}},
        "light": {"type": "directional", "direction": (-light).tolist(),
                  "irradiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}},
    })
    image = np.array(mi.render(scene))
    theirs, alpha = image[..., :3] @ LUMINANCE, image[..., 3]
    mine = ours.rgb @ LUMINANCE
    covered = (ours.alpha > 0.999) & (alpha > 0.999)
    lit = covered & (mine > 0.02 * mine[covered].max())
    rel = np.abs(theirs - mine)[lit] / mine[lit]
    return {"mean": float(rel.mean()), "median": float(np.median(rel)), "pixels": int(lit.sum())}


if __name__ == "__main__":
    from kescl.io.dispatch import tabulate_model
    from kescl.models import load_model

    model_path = sys.argv[1] if len(sys.argv) > 1 else "examples/kes-satin.json"
    out = sys.argv[2] if len(sys.argv) > 2 else "kescl-rgl-check.rgl.bsdf"
    model = load_model(model_path)
    print(tabulate_model(model, out, "rgl", show_progress=False))
    e = eval_error(out, model)
    print(f"eval: median {100 * e['median']:.2f}%, p90 {100 * e['p90']:.2f}% over {e['pairs']} pairs")
    for deg in ((30.0, 20.0), (65.0, 200.0)):
        t, p = np.radians(deg)
        c = chi2_test(out, [math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)], tests=2)
        print(f"chi-square at theta_i {deg[0]:g}, phi_i {deg[1]:g}: p = {c['p_value']:.3g} "
              f"(threshold {c['threshold']:.3g}, {'passed' if c['passed'] else 'FAILED'}, "
              f"{c['dof']} dof)")
    r = render_error(out, model)
    print(f"render: mean relative error {100 * r['mean']:.2f}%, median {100 * r['median']:.2f}% over "
          f"{r['pixels']} pixels")
