"""Overlay PNG: capsule outline, rim, numbered fold tips, the measured numbers, a legend and, given
the pixel size, a scale bar.

Shapes are drawn with OpenCV; text with Pillow in matplotlib's DejaVu Sans (Pillow and the font come
with matplotlib, a dependency), so that "±", "Δ" and "µ" print and the text height can be chosen in
pixels: at least MIN_TEXT_PX, growing with the image, so that the labels read at 1:1.
"""

from __future__ import annotations

import math
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import MeasurementError
from ..fileio import atomic_write_bytes

#: Smallest cap height of any text, in pixels (readable at 1:1 on a screen).
MIN_TEXT_PX = 14
#: Cap height relative to the image's larger side: larger images get proportionally larger text.
TEXT_FRACTION = 1 / 40
#: Cap height of DejaVu Sans per em (font size in pixels = cap height / this).
_CAP_PER_EM = 0.73
#: Line width relative to the image's larger side (at least 2 px).
LINE_FRACTION = 1 / 350
#: The scale bar is the largest 1, 2 or 5 x 10^k um not longer than this fraction of the width.
SCALE_BAR_FRACTION = 0.22

# Colours, RGB (OpenCV draws in BGR: reversed where used).
OUTLINE_RGB = (60, 220, 60)
RIM_RGB = (255, 160, 0)
FOLDS_RGB = (255, 50, 50)
TEXT_RGB = (255, 255, 255)
BOX_RGBA = (0, 0, 0, 170)

#: The colour key (short: it sits on the image; the report's caption says more).
LEGEND = (("outline", OUTLINE_RGB), ("rim (as found)", RIM_RGB), ("fold tips, numbered", FOLDS_RGB))


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(float(v))


def _bgr(rgb):
    return tuple(reversed(rgb))


def _to_bgr8(img: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(img, [0.5, 99.5])
    g = np.clip((img.astype(np.float32) - lo) / max(hi - lo, 1e-12) * 255.0, 0, 255).astype(np.uint8)
    return np.dstack([g, g, g])


# ---- labels (pure) --------------------------------------------------------------------------


def _with_sd(value_text: str, sd, decimals: int) -> str:
    """'9 ± 0.7'; the value alone when the sd is missing or rounds to zero (never '± 0.0')."""
    if _finite(sd) and round(float(sd), decimals) > 0:
        return f"{value_text} \u00b1 {float(sd):.{decimals}f}"
    return value_text


def label_lines(m) -> tuple[str, ...]:
    """The text drawn beside one capsule: state and W, then dV/V (or the error)."""
    if getattr(m, "status", "ok") != "ok":
        return (f"error: {m.error}",)
    first = m.state or "state unknown"
    if m.state == "polygonal":
        w = "?" if m.folds is None else f"{int(m.folds)}"
        first += ", W = " + _with_sd(w, m.folds_sd, 1)
    lines = [first]
    if _finite(m.dv_over_v):
        lines.append("\u0394V/V = " + _with_sd(f"{m.dv_over_v:.2f}", m.dv_over_v_sd, 2))
    return tuple(lines)


def text_height_px(shape) -> int:
    """Cap height of the overlay's text for an image of this (height, width)."""
    return max(MIN_TEXT_PX, round(max(shape[:2]) * TEXT_FRACTION))


def scale_bar_um(width_px: int, pixel_size_um: float) -> float:
    """The scale bar's length in um: 1, 2 or 5 x 10^k, at most SCALE_BAR_FRACTION of the width."""
    longest = width_px * SCALE_BAR_FRACTION * pixel_size_um
    k = math.floor(math.log10(longest))
    return max(m * 10.0**k for m in (1, 2, 5) if m * 10.0**k <= longest)


@lru_cache(maxsize=8)
def font_for(cap_height_px: int):
    """DejaVu Sans (matplotlib's bundled font) with this cap height; Pillow's default font if absent."""
    from PIL import ImageFont

    size = max(1, round(cap_height_px / _CAP_PER_EM))
    try:
        import matplotlib

        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"), size)
    except (ImportError, OSError):
        return ImageFont.load_default(size)


# ---- drawing --------------------------------------------------------------------------------


def _draw_shapes(vis, m, lw) -> None:
    """Outline, centre, rim and fold ticks of one capsule (OpenCV, sub-pixel)."""
    import cv2

    sh = 4  # fixed-point bits for sub-pixel drawing
    f = 1 << sh
    c = (int(round(m.capsule_x_px * f)), int(round(m.capsule_y_px * f)))
    cv2.circle(vis, c, int(round(m.capsule_radius_px * f)), _bgr(OUTLINE_RGB), lw, cv2.LINE_AA, sh)
    cv2.drawMarker(vis, (int(m.capsule_x_px), int(m.capsule_y_px)), _bgr(OUTLINE_RGB), cv2.MARKER_CROSS, 6 * lw, lw)
    curve = getattr(m, "rim_curve_px", ())
    if len(curve) > 2:
        # The rim as found (its Fourier curve), not a circle of its mean radius.
        pts = np.round(np.asarray(curve, float) * f).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(vis, [pts], True, _bgr(RIM_RGB), lw, cv2.LINE_AA, sh)
    elif np.isfinite(m.rim_radius_px):
        cv2.circle(vis, (int(round(m.rim_x_px * f)), int(round(m.rim_y_px * f))), int(round(m.rim_radius_px * f)),
                   _bgr(RIM_RGB), lw, cv2.LINE_AA, sh)
    for p, q in _fold_ticks(m):
        cv2.line(vis, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), _bgr(FOLDS_RGB), lw, cv2.LINE_AA)


def _fold_ticks(m):
    """Per fold tip: (tip, inner end) of its tick, pointing to the rim centre; the tips as measured where
    the measurement carries them (fold_tips_px), else on a circle of the rim radius."""
    tips = getattr(m, "fold_tips_px", ())
    if not tips:
        r = _fold_radius(m)
        tips = [(m.rim_x_px + r * np.cos(a), m.rim_y_px - r * np.sin(a)) for a in m.fold_angles_rad]
    return [((x, y), (m.rim_x_px + 0.55 * (x - m.rim_x_px), m.rim_y_px + 0.55 * (y - m.rim_y_px))) for x, y in tips]


def _fold_radius(m) -> float:
    return m.rim_radius_px if np.isfinite(m.rim_radius_px) else m.capsule_radius_px


def _text_block(draw, xy, lines, font, pad) -> None:
    """Lines of white text on a translucent dark box whose top-left corner is ``xy``."""
    x, y = xy
    boxes = [draw.textbbox((0, 0), t, font=font) for t in lines]
    step = max(b[3] for b in boxes) + pad // 2
    width = max(b[2] for b in boxes)
    draw.rectangle((x, y, x + width + 2 * pad, y + step * len(lines) + pad), fill=BOX_RGBA)
    for i, t in enumerate(lines):
        draw.text((x + pad, y + pad // 2 + i * step), t, font=font, fill=TEXT_RGB + (255,))


def _block_size(draw, lines, font, pad) -> tuple[int, int]:
    boxes = [draw.textbbox((0, 0), t, font=font) for t in lines]
    step = max(b[3] for b in boxes) + pad // 2
    return max(b[2] for b in boxes) + 2 * pad, step * len(lines) + pad


def _fold_numbers(draw, m, font, height) -> None:
    """Fold numbers just outside the tips, outlined in black (drawn last: never hidden by a box)."""
    stroke = max(1, height // 7)
    for i, (p, _) in enumerate(_fold_ticks(m)):
        t = (m.rim_x_px + 1.14 * (p[0] - m.rim_x_px), m.rim_y_px + 1.14 * (p[1] - m.rim_y_px))
        draw.text(t, str(i + 1), font=font, fill=FOLDS_RGB + (255,), anchor="mm", stroke_width=stroke, stroke_fill=(0, 0, 0, 255))


def _label_capsule(draw, m, font, height, shape) -> None:
    """The capsule's label above its outline, else below it, else in the image's top-left corner."""
    H, W = shape
    lines = label_lines(m)
    pad = max(3, height // 3)
    bw, bh = _block_size(draw, lines, font, pad)
    top, bottom = m.capsule_y_px - m.capsule_radius_px, m.capsule_y_px + m.capsule_radius_px
    x = min(max(0, m.capsule_x_px - bw / 2), max(0, W - bw))
    if top - bh - pad >= 0:
        y = top - bh - pad
    elif bottom + pad + bh <= H:
        y = bottom + pad
    else:
        x, y = 0, 0
    _text_block(draw, (int(x), int(y)), lines, font, pad)


def _legend(draw, font, height, shape, lw) -> None:
    """Colour key in the bottom-left corner."""
    H, _ = shape
    pad = max(3, height // 3)
    sample = 2 * height
    step = int(height * 1.6)
    width = sample + pad + max(draw.textbbox((0, 0), t, font=font)[2] for t, _ in LEGEND) + 2 * pad
    y0 = H - step * len(LEGEND) - 2 * pad
    draw.rectangle((0, y0, width, H), fill=BOX_RGBA)
    for i, (text, rgb) in enumerate(LEGEND):
        yc = y0 + pad + i * step + step // 2
        draw.line((pad, yc, pad + sample, yc), fill=rgb + (255,), width=max(lw, 3))
        draw.text((2 * pad + sample, yc), text, font=font, fill=TEXT_RGB + (255,), anchor="lm")


def _scale_bar(draw, font, height, shape, pixel_size_um) -> None:
    """A white bar of a round length in um, bottom-right."""
    H, W = shape
    um = scale_bar_um(W, pixel_size_um)
    length = um / pixel_size_um
    pad = max(3, height // 3)
    text = f"{um:g} \u00b5m"
    tw = draw.textbbox((0, 0), text, font=font)[2]
    width = max(length, tw) + 2 * pad
    bar = max(3, height // 3)
    x0, y0 = W - width, H - (height + bar + 3 * pad)
    draw.rectangle((x0, y0, W, H), fill=BOX_RGBA)
    xb = W - pad - length
    draw.rectangle((xb, H - pad - bar, W - pad, H - pad), fill=TEXT_RGB + (255,))
    draw.text((xb + length / 2, H - 2 * pad - bar), text, font=font, fill=TEXT_RGB + (255,), anchor="md")


def _annotate(vis_bgr, measurements, page, pixel_size_um, lw) -> np.ndarray:
    """Text, legend and scale bar over the drawn shapes; returns the BGR image."""
    from PIL import Image, ImageDraw

    shape = vis_bgr.shape[:2]
    height = text_height_px(shape)
    font = font_for(height)
    base = Image.fromarray(np.ascontiguousarray(vis_bgr[:, :, ::-1])).convert("RGBA")
    layer = Image.new("RGBA", base.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    capsules = _drawable(measurements, page)
    for m in capsules:
        _label_capsule(draw, m, font, height, shape)
    _legend(draw, font, height, shape, lw)
    if _finite(pixel_size_um) and pixel_size_um > 0:
        _scale_bar(draw, font, height, shape, float(pixel_size_um))
    for m in capsules:
        _fold_numbers(draw, m, font, height)
    out = Image.alpha_composite(base, layer).convert("RGB")
    return np.asarray(out)[:, :, ::-1]


def _drawable(measurements, page):
    return [m for m in measurements if m.page == page and np.isfinite(m.capsule_radius_px)]


def write_overlay(image_path_or_array, measurements, out_png, *, page: int = 0, pixel_size_um: float | None = None) -> Path:
    """Draw the outline (green), rim (orange) and numbered fold tips (red) of each capsule of ``page``,
    its measured state, W and dV/V, a colour legend and, with ``pixel_size_um``, a scale bar.

    ``image_path_or_array``: a file (read with :func:`shellinfer.image.read_pages`) or a 2-D array.
    Written atomically. Returns the path written.
    """
    import cv2

    from .io import read_pages

    if isinstance(image_path_or_array, (str, os.PathLike)):
        pages = read_pages(image_path_or_array)
        img = pages[min(page, len(pages) - 1)]
    else:
        img = np.asarray(image_path_or_array, np.float32)
        if img.ndim == 3:
            from .io import to_grey
            img = to_grey(img)
    vis = _to_bgr8(img)
    lw = max(2, round(max(img.shape) * LINE_FRACTION))
    for m in _drawable(measurements, page):
        _draw_shapes(vis, m, lw)
    vis = _annotate(vis, measurements, page, pixel_size_um, lw)
    out = Path(out_png)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(vis))
    if not ok:
        raise MeasurementError(f"{out}: cannot encode the overlay PNG")
    return atomic_write_bytes(out, buf.tobytes())
