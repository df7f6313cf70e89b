"""Make the README's two pictures from scratch: docs/preview.png and docs/plot-specular.png.

    python examples/make_docs_images.py [--out docs]

It runs `kescl demo` (the main job on the built-in virtual OGM: captures of
the virtual satin, a seed-mode fit of the kes model, tables, figures), then
renders the demo's fitted model on the sphere, the swatch and the drape
(dyed red, as the seed's Fig. 25 dyed its black fabric) and takes the demo's
specular-plane figure (the seed's Fig. 12). About a minute on two cores.
Each image is kept under MAX_BYTES (palette-quantised if need be).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

MAX_BYTES = 200_000
TILE = 220


def _small_png(path: Path) -> None:
    """Re-save a PNG with a 256-colour palette when it is over MAX_BYTES."""
    from PIL import Image

    if path.stat().st_size <= MAX_BYTES:
        return
    with Image.open(path) as im:
        small = im.convert("RGB").quantize(256, dither=Image.Dither.NONE)
    small.save(path, format="PNG", optimize=True)
    if path.stat().st_size > MAX_BYTES:
        raise SystemExit(f"{path} is {path.stat().st_size} bytes, over {MAX_BYTES}; shrink it.")


def main(out: Path) -> list[Path]:
    from kescl import render as R
    from kescl.demo import FABRIC, run_demo
    from kescl.models import load_model

    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        run_demo(tmp)
        model = load_model(Path(tmp) / f"{FABRIC}-kes.json")
        tiles = []
        for shape, tint in (("sphere", None), ("swatch", None), ("drape", R.SEED_DYE)):
            res = R.render_layers(model, shape=shape, width=TILE, spp=9, tint=tint)
            tiles.append(R.tone_map(res.rgb, res.alpha, res.exposure))
        gap = np.full((TILE, 6, 3), 255, dtype=np.uint8)
        preview = np.concatenate([tiles[0], gap, tiles[1], gap, tiles[2]], axis=1)
        written = [R.save_png(preview, out / "preview.png",
                              note="kescl render: the kes model fitted to the virtual satin; sphere, "
                                   "swatch, drape dyed red")]
        target = out / "plot-specular.png"
        target.write_bytes((Path(tmp) / "figures" / "specular.png").read_bytes())
        written.append(target)
    for p in written:
        _small_png(p)
        print(f"wrote {p} ({p.stat().st_size / 1000:.0f} kB)")
    return written


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "docs",
                        help="folder for the images (default: the repository's docs/)")
    main(parser.parse_args().out)
