"""Linear radiance to pictures: exposure, tone mapping, PNG and EXR output, contact sheets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from kescl.fileio import atomic_write


LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
CARD_WHITE = 1.0          # auto exposure puts a white Lambertian card facing the light here (sRGB 0.91)...
MEDIAN_MAX = 1.0          # ...and puts no lit surface's median brighter than that card


def auto_exposure(rgb: np.ndarray, alpha: np.ndarray | None = None, irradiance: float = 1.0) -> float:
    """Exposure in stops, keyed on the light as an incident-light meter is, not on the highlights.

    A white Lambertian card facing the light (``irradiance``: the luminance of the irradiance
    it receives, :func:`kescl.render.lights.card_irradiance`) reads CARD_WHITE, so a diffuse
    colour reads as itself whatever the specular peak: a dyed cloth as its dye, a black fabric
    black. Only a surface brighter than that card (a satin at its grazing sheen) is exposed down,
    to keep the median of the lit surface at MEDIAN_MAX and its shading visible.
    """
    lum = rgb @ LUMINANCE
    mask = (alpha > 0) if alpha is not None else np.ones(lum.shape, bool)
    values = lum[mask & (lum > 0)]
    ceiling = math.log2(MEDIAN_MAX / np.median(values)) if values.size else 0.0
    if irradiance <= 0.0:
        return float(ceiling)
    return float(min(math.log2(CARD_WHITE * math.pi / irradiance), ceiling if values.size else math.inf))


def tone_map(rgb: np.ndarray, alpha: np.ndarray | None = None, exposure: float | None = None,
             background=(0.16, 0.16, 0.18)) -> np.ndarray:
    """Linear radiance -> 8-bit sRGB (H, W, 3): exposure (stops; None: auto_exposure for a light of
    irradiance 1, the previews' default; a render's own is RenderResult.exposure), ACES-fitted curve
    (Narkowicz 2015), sRGB transfer, then the background (sRGB 0-1) under uncovered pixels."""
    ev = auto_exposure(rgb, alpha) if exposure is None else exposure
    x = np.maximum(rgb, 0.0) * 2.0 ** ev
    y = np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    srgb = np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1 / 2.4) - 0.055)
    if alpha is not None:
        a = np.clip(alpha, 0.0, 1.0)[..., None]
        srgb = a * srgb + (1.0 - a) * np.asarray(background, dtype=np.float64)
    return np.round(np.clip(srgb, 0.0, 1.0) * 255.0).astype(np.uint8)


def save_png(rgb: np.ndarray, path, alpha: np.ndarray | None = None, exposure: float | None = None,
             background=(0.16, 0.16, 0.18), note: str = "") -> Path:
    """Tone-map linear RGB (or write an 8-bit image as is) to an sRGB PNG, atomically."""
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    image = rgb if rgb.dtype == np.uint8 else tone_map(rgb, alpha, exposure, background)
    info = PngInfo()
    if note:
        info.add_text("Description", note)
    with atomic_write(path, "wb") as fh:
        Image.fromarray(image).save(fh, format="PNG", pnginfo=info, optimize=True)
    return Path(path)


def save_exr(rgb: np.ndarray, path, alpha: np.ndarray | None = None) -> Path:
    """Linear RGB (and alpha as A) as a float32 EXR, atomically."""
    import OpenEXR

    channels = {c: np.ascontiguousarray(rgb[..., k], dtype=np.float32) for k, c in enumerate("RGB")}
    if alpha is not None:
        channels["A"] = np.ascontiguousarray(alpha, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_write(path, "wb") as fh:
        OpenEXR.File(header, channels).write(fh)
    return Path(path)


def contact_sheet(images: list[np.ndarray], labels: list[str], columns: int = 4,
                  gap: int = 4, background=(40, 40, 46)) -> np.ndarray:
    """8-bit tiles (all the same size) in a grid with a label under each: (H, W, 3) uint8."""
    from PIL import Image, ImageDraw

    h, w, _ = images[0].shape
    cols = max(1, min(columns, len(images)))
    rows = -(-len(images) // cols)
    label_h = 14
    sheet = Image.new("RGB", (cols * w + (cols + 1) * gap, rows * (h + label_h) + (rows + 1) * gap),
                      background)
    draw = ImageDraw.Draw(sheet)
    for k, (img, text) in enumerate(zip(images, labels)):
        r, c = divmod(k, cols)
        x, y = gap + c * (w + gap), gap + r * (h + label_h + gap)
        sheet.paste(Image.fromarray(img), (x, y))
        draw.text((x + 2, y + h + 1), text, fill=(225, 225, 225))
    return np.asarray(sheet)
