"""How far `kescl render` of an anisotropic table is from the render of its model, per lookup.

The satin preset on a 64 x 64 view, one light (the scenes of tests/test_render.py),
tabulated at each resolution given, three ways, in one run: sampled at the bin
centres and read at the nearest bin; sampled at the lower edges (the `.bsdf`
default) and read quadrilinearly, as the renderer does; and those lower-edge
samples read at the nearest bin (a half-bin offset). Prints mean |table - model|
over the mean radiance and the 99th percentile of the per-pixel error over the
image peak; BENCHMARKS.md ("Rendering") quotes the figures.

    python examples/table_render_errors.py [SCENE] [N_TH,N_PH,N_TD,N_PD ...]
"""

import sys

import numpy as np

from kescl import render as R
from kescl.presets import example_model
from kescl.tables import CENTRE, LOWER_EDGE, AnisoTable
from kescl.tabulate_aniso import tabulate_aniso


def image_error(a, b, alpha):
    m = alpha == 1.0
    diff = np.abs(a - b)[m]
    return diff.mean() / b[m].mean(), np.percentile(diff.max(axis=1), 99) / b[m].max()


def main(argv):
    scene = argv[0] if argv else "drape"
    shapes = [tuple(map(int, s.split(","))) for s in argv[1:]] or [(16, 24, 16, 12), (32, 48, 32, 24)]
    model = example_model("kes")
    sc = R.Scene(shape=scene, width=64, spp=1)
    renderer = R.Renderer(sc)
    lights = sc.lights()
    image = lambda src: renderer.image(renderer.shade(src, lights))
    want = image(model)
    for shape in shapes:
        centre = tabulate_aniso(model, shape=shape, show_progress=False, sampling=CENTRE)
        lower = tabulate_aniso(model, shape=shape, show_progress=False, sampling=LOWER_EDGE)
        offset = AnisoTable(rgb=lower.rgb, reciprocal=lower.reciprocal, meta={}, sampling=CENTRE)
        for label, table in (("centre, nearest bin", centre), ("lower edge, quadrilinear", lower),
                             ("lower edge read at the nearest bin", offset)):
            mean, p99 = image_error(image(R.AnisoTableBRDF(table)), want, renderer.coverage())
            print(f"{scene} {'x'.join(map(str, shape))}  {label:36s} mean {mean:.4f}  p99 {p99:.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])
