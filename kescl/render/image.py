"""Linear radiance to pictures: auto exposure, tone mapping, PNG and EXR output, contact sheets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from kescl.fileio import atomic_write


LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
AUTO_PERCENTILE = 99.5        # auto exposure maps this percentile of covered luminance to white...
AUTO_MEDIAN = 0.18            # ...unless that lifts the median above mid-grey (a near-uniform image)


def auto_exposure(rgb: np.ndarray, alpha: np.ndarray | None = None) -> float:
    """Exposure in stops: the bright end of the lit surface (AUTO_PERCENTILE) to 1, but no brighter
    than the median at AUTO_MEDIAN, so a nearly uniform swatch stays mid-grey instead of white."""
    lum = rgb @ LUMINANCE
    mask = (alpha > 0) if alpha is not None else np.ones(lum.shape, bool)
    values = lum[mask & (lum > 0)]
    if not values.size:
        return 0.0
    return float(min(-math.log2(np.percentile(values, AUTO_PERCENTILE)),
                     math.log2(AUTO_MEDIAN / np.median(values))))


def tone_map(rgb: np.ndarray, alpha: np.ndarray | None = None, exposure: float | None = None,
             background=(0.16, 0.16, 0.18)) -> np.ndarray:
    """Linear radiance -> 8-bit sRGB (H, W, 3): exposure (stops; None = auto), ACES-fitted curve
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
