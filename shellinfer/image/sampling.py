"""Bilinear sampling of a Gaussian-blurred image at scattered points (rays, polar grids).

The outline rays and the rim's polar map sample a blurred copy of the image (the blur keeps the profile
free of aliasing at the sampling step). Blurring only the box the samples need, with a margin of the
kernel's reach, gives the same values as blurring the whole frame: a capsule's rays cover a small part of a
2-megapixel field, and the whole-frame blur was a large share of the per-image time (docs/image.md).
"""

from __future__ import annotations

import math

import numpy as np

BLUR_MIN_SIGMA = 0.3  # px: below this the image is sampled as it is
SIMD_ALIGN = 32  # columns


def _reach(sigma: float) -> int:
    """Pixels beyond a sample that its blurred value depends on: OpenCV's float Gaussian kernel has
    ksize = round(8 sigma + 1) | 1, i.e. a half-width <= 4 sigma + 1, plus one for the bilinear pair."""
    return int(math.ceil(4.0 * sigma)) + 3


def sample_blurred(img: np.ndarray, xs, ys, sigma: float) -> np.ndarray:
    """img blurred by a Gaussian of ``sigma`` px, sampled bilinearly at (xs, ys) (any shape, same for
    both); NaN where a sample's bilinear neighbourhood leaves the frame."""
    import cv2

    xs = np.asarray(xs, np.float32)
    ys = np.asarray(ys, np.float32)
    nan = float("nan")
    if sigma <= BLUR_MIN_SIGMA:
        return cv2.remap(img, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=nan)
    H, W = img.shape
    m = _reach(sigma)
    # The box's left side on a multiple of SIMD_ALIGN columns and its right side SIMD_ALIGN columns
    # further: OpenCV's vectorised filter then handles every sampled pixel in the same lanes as on the
    # whole frame (its scalar row tail, a last-bit difference, falls outside the samples' reach).
    x0 = max(0, (int(math.floor(float(xs.min()))) - m) // SIMD_ALIGN * SIMD_ALIGN)
    y0 = max(0, int(math.floor(float(ys.min()))) - m)
    x1 = min(W, int(math.floor(float(xs.max()))) + m + 2 + SIMD_ALIGN)
    y1 = min(H, int(math.floor(float(ys.max()))) + m + 2)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return np.full(xs.shape, nan, np.float32)
    # A box whose sides are not the frame's lies >= m px beyond every sample: the blur there equals the
    # whole frame's. Shifting float32 coordinates by an integer is exact, so the interpolation weights
    # (quantised by remap) are unchanged too.
    src = cv2.GaussianBlur(np.ascontiguousarray(img[y0:y1, x0:x1]), (0, 0), sigma)
    return cv2.remap(src, xs - np.float32(x0), ys - np.float32(y0), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=nan)
