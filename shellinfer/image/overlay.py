"""Overlay PNG: capsule outline, rim, numbered fold positions, and the measured numbers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import MeasurementError
from ..fileio import atomic_write_bytes


def _to_bgr8(img: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(img, [0.5, 99.5])
    g = np.clip((img.astype(np.float32) - lo) / max(hi - lo, 1e-12) * 255.0, 0, 255).astype(np.uint8)
    return np.dstack([g, g, g])


def write_overlay(image_path_or_array, measurements, out_png, *, page: int = 0) -> Path:
    """Draw the outline (green), rim (orange) and numbered fold corners (red) of each capsule of ``page``.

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
    H, W = img.shape
    lw = max(1, round(max(H, W) / 700))
    fs = max(0.4, max(H, W) / 1600)
    sh = 4  # fixed-point bits for sub-pixel drawing
    f = 1 << sh
    for m in measurements:
        if m.page != page or not np.isfinite(m.capsule_radius_px):
            continue
        c = (int(round(m.capsule_x_px * f)), int(round(m.capsule_y_px * f)))
        cv2.circle(vis, c, int(round(m.capsule_radius_px * f)), (60, 220, 60), lw, cv2.LINE_AA, sh)
        cv2.drawMarker(vis, (int(m.capsule_x_px), int(m.capsule_y_px)), (60, 220, 60), cv2.MARKER_CROSS, 8 * lw, lw)
        if np.isfinite(m.rim_radius_px):
            cv2.circle(vis, (int(round(m.rim_x_px * f)), int(round(m.rim_y_px * f))), int(round(m.rim_radius_px * f)),
                       (0, 160, 255), lw, cv2.LINE_AA, sh)
        for i, a in enumerate(m.fold_angles_rad):
            r = m.rim_radius_px if np.isfinite(m.rim_radius_px) else m.capsule_radius_px
            p = (m.rim_x_px + r * np.cos(a), m.rim_y_px - r * np.sin(a))
            q = (m.rim_x_px + 0.55 * r * np.cos(a), m.rim_y_px - 0.55 * r * np.sin(a))
            cv2.line(vis, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), (40, 40, 255), lw, cv2.LINE_AA)
            t = (m.rim_x_px + 1.12 * r * np.cos(a), m.rim_y_px - 1.12 * r * np.sin(a))
            cv2.putText(vis, str(i + 1), (int(t[0] - 5 * fs), int(t[1] + 5 * fs)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45 * fs, (40, 40, 255), lw, cv2.LINE_AA)
        label = f"{m.state} W={m.folds if m.folds is not None else '?'}"
        if m.state == "polygonal":
            label += f"+-{m.folds_sd:.1f}"
        if np.isfinite(m.dv_over_v):
            label += f" dV/V={m.dv_over_v:.3f}"
        if m.status != "ok":
            label = "error: " + m.error
        org = (int(m.capsule_x_px - m.capsule_radius_px), int(max(12, m.capsule_y_px - m.capsule_radius_px - 6)))
        cv2.putText(vis, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5 * fs, (255, 255, 0), lw, cv2.LINE_AA)
    out = Path(out_png)
    ok, buf = cv2.imencode(".png", vis)
    if not ok:
        raise MeasurementError(f"{out}: cannot encode the overlay PNG")
    return atomic_write_bytes(out, buf.tobytes())
