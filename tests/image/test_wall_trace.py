"""A rim seen only as the dimple's steep inner wall (issue 21: rims missed in transmission).

In bright field the transmitted light falls with the path length through the wall, ~1/n_z: a crest
(n_z = 1) is barely brighter than the sphere around it, while the steep inner wall of the dimple just
inside it is a broad dark band, of the outline's sense (the corpus's solver-mesh renders, e.g. the
fvk 6.06e4 nu 0.5 dV/V 0.31 state: six corners plain to the eye, read `spherical` before). The rim
search traces that band when no crest path stands out, keeps its corners (W) and widens the radius.
"""

import math

import cv2
import numpy as np
from shellinfer.image import measure_array

R, RHO_WALL, W = 93.0, 0.70, 6


def _render(seed, folds=W, band_contrast=18.0):
    rng = np.random.default_rng(seed)
    n = 260
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    cx = cy = n / 2 + 0.3
    rho = np.hypot(xx - cx, yy - cy) / R
    phi = np.arctan2(-(yy - cy), xx - cx)
    inside = rho < 1
    nz = np.sqrt(np.clip(1 - rho ** 2, 1e-3, 1))
    img = np.full((n, n), 200.0)
    img[inside] = 200.0 * np.exp(-0.35 / nz[inside])  # path length through the wall ~ 1/n_z
    if folds:
        wall = RHO_WALL * (1 + 0.06 * np.cos(folds * phi))  # the band follows the rim's corners
        img -= band_contrast * inside * np.exp(-0.5 * ((rho - wall) / 0.04) ** 2)
    img = cv2.GaussianBlur(img, (0, 0), 1.5) + rng.normal(0, 7.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8).astype(np.float32)


def test_wall_band_gives_the_corners():
    # Eight noise seeds at a band contrast of 2.6 noise sd: before the wall trace all eight read
    # `spherical` except one `axisymmetric` (seed 2, a narrow path without its corners); then 6/8 W = 6
    # from the trace. The band's six-fold pattern in azimuth (image/pattern.py) gives W where no path
    # stands out (rim censored outside the pattern) or where a path's count disagrees with it.
    ok = 0
    for seed in range(8):
        (m,) = measure_array(_render(seed))
        assert abs(m.capsule_radius_px - R) < 0.03 * R
        if m.state == "polygonal" and abs(m.folds - W) <= 1:
            ok += 1
            if "inner wall" in m.error:
                # The trace lies inside the crest: the reported range reaches beyond it and the sd says so.
                assert m.rim_radius_px > RHO_WALL * R and m.rim_radius_sd_px > 0.02 * R
            else:
                assert "fold pattern" in m.error, m.error
    assert ok >= 5


def test_no_band_stays_spherical():
    for seed in range(3):
        (m,) = measure_array(_render(seed, folds=0))
        assert m.state == "spherical", (seed, m.state, m.folds, m.error)
        assert not math.isfinite(m.rim_radius_px)
