"""The region cue of the capsule detector (see outline.py): capsules as regions that differ from a smooth
background, and their outline as the outermost strong edge on rays.

1. Work on a copy reduced to <= 1024 px on its long side.
2. Flatten the background: a degree-3 polynomial surface fitted with iterative sigma clipping, so the
   capsules (outliers) do not pull it; this removes vignetting and illumination ramps. It absorbs a capsule
   that covers about half of the field or more (the edge cue in outline.py does not).
3. Deviation map D = |smoothed image - background| in units of the background's own robust scatter;
   threshold at max(4, Otsu(D) / 2): either polarity.
4. Each connected component, closed and filled by its convex hull, is a candidate; tiny and non-round ones
   are dropped.
5. Outline: on each ray from the candidate's centre the outermost strong extremum of |dI/dr| (a matte limb
   fades outwards: its steepest point lies inside the silhouette, the outermost strong one nearer it).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from .fitting import CircleFit, fit_circle, fit_silhouette, outline_modulation
from .sampling import sample_blurred

log = logging.getLogger(__name__)

REGION_WORK_SIDE = 1024
STAT_STRIDE = 2  # the deviation map's statistics from every 2nd pixel in each direction


def working_copy(img: np.ndarray, max_side: int):
    """(reduced image, scale) with scale = reduced / full size (<= 1)."""
    import cv2

    s = min(1.0, max_side / max(img.shape))
    if s >= 1.0:
        return img.astype(np.float32, copy=False), 1.0
    w, h = max(16, round(img.shape[1] * s)), max(16, round(img.shape[0] * s))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA), w / img.shape[1]


def fit_background(img: np.ndarray, degree: int = 3, n_iter: int = 8):
    """Smooth background (polynomial surface, degree 3).

    Fitted on a <= 96 x 96 grid of local medians; grid cells further than 2.5 robust sigmas from the
    current surface are excluded and the fit repeated (sigma clipping), so objects covering less than
    about half of the field do not bias it. Returns (background at img's shape, background mask on the
    coarse grid). The detector measures its own scatter (on the smoothed image, see find_candidates).
    """
    import cv2

    H, W = img.shape
    g = max(1, int(np.ceil(max(H, W) / 96)))
    small = cv2.resize(img, (max(4, W // g), max(4, H // g)), interpolation=cv2.INTER_AREA)
    h, w = small.shape
    yy, xx = np.mgrid[0:h, 0:w]
    u = (xx.ravel() / max(w - 1, 1)) * 2 - 1
    v = (yy.ravel() / max(h - 1, 1)) * 2 - 1
    terms = [u ** i * v ** j for i in range(degree + 1) for j in range(degree + 1 - i)]
    A = np.column_stack(terms)
    z = small.ravel().astype(float)
    keep = np.ones(z.size, bool)
    # Start from the median level: a polynomial through everything would first follow the capsules.
    coef = np.zeros(A.shape[1])
    coef[0] = np.median(z)
    for _ in range(n_iter):
        res = z - A @ coef
        sig = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep]))) + 1e-12
        new = np.abs(res - np.median(res[keep])) < 2.5 * sig
        if new.sum() < A.shape[1] * 4:
            break
        keep = new
        Ak = A[keep]
        coef = np.linalg.solve(Ak.T @ Ak + 1e-9 * np.eye(A.shape[1]), Ak.T @ z[keep])
    bg_small = (A @ coef).reshape(h, w).astype(np.float32)
    bg = cv2.resize(bg_small, (W, H), interpolation=cv2.INTER_LINEAR)
    return bg, keep.reshape(h, w)


def _otsu(values: np.ndarray) -> float:
    hist, edges = np.histogram(values, bins=256)
    p = hist.astype(float) / max(hist.sum(), 1)
    centres = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(p)
    m = np.cumsum(p * centres)
    mt = m[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mt * w0 - m) ** 2 / (w0 * (1 - w0))
    between[~np.isfinite(between)] = 0
    return float(centres[np.argmax(between)])


def region_candidates(img: np.ndarray, *, min_radius_px: float = 8.0):
    """Candidates [(x, y, r, touches_border)] in full-resolution pixels from the deviation map."""
    import cv2

    work, s = working_copy(img, REGION_WORK_SIDE)
    H, W = work.shape
    sm = cv2.GaussianBlur(work, (0, 0), 1.0)
    bg, _ = fit_background(sm)
    ares = np.abs(sm - bg)
    # Order statistics from every STAT_STRIDE-th pixel in each direction (smoothed images: the scatter
    # and the threshold do not need every pixel, and full-size partitions cost ~25 ms per image).
    sub = ares[::STAT_STRIDE, ::STAT_STRIDE]
    # Scatter of the smoothed image about the background (on pixels near the background level).
    mad = np.median(sub)
    core = sub < 3 * (1.4826 * mad + 1e-12)
    sig = 1.4826 * np.median(sub[core]) if core.sum() > 100 else 1.4826 * mad
    lo, hi = np.percentile(work[::STAT_STRIDE, ::STAT_STRIDE], [0.1, 99.9])  # one partition for both
    span = float(hi - lo)
    sig = max(sig, 1e-4 * span, 1e-12)
    D = ares / sig
    Ds = sub / sig
    t = max(4.0, 0.5 * _otsu(np.clip(Ds, 0, np.percentile(Ds, 99.9))))
    mask = (D > t).astype(np.uint8)
    k = max(3, int(round(min(H, W) / 200)) | 1)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = np.zeros((H, W), np.uint8)
    min_r = min_radius_px * s
    for c in contours:
        if len(c) < 5:
            continue
        hull = cv2.convexHull(c)
        if cv2.contourArea(hull) < np.pi * min_r ** 2:
            continue
        cv2.fillPoly(filled, [hull], 1)
    n, labels = cv2.connectedComponents(filled, connectivity=8)
    cands = []
    for lab in range(1, n):
        comp = (labels == lab).astype(np.uint8)
        cs, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        pts = max(cs, key=len)[:, 0, :].astype(float)
        area = float(comp.sum())
        on_edge = (pts[:, 0] <= 1) | (pts[:, 1] <= 1) | (pts[:, 0] >= W - 2) | (pts[:, 1] >= H - 2)
        touches = bool(on_edge.any())
        free = pts[~on_edge]
        if len(free) < 12:
            continue
        fit = fit_circle(free[:, 0], free[:, 1])
        if fit is None or fit.r < min_r or fit.r > max(H, W):
            continue
        # Round objects only: the hull must fill most of its fitted circle (inside the image).
        yy, xx = np.ogrid[0:H, 0:W]
        disk = ((xx - fit.x) ** 2 + (yy - fit.y) ** 2) <= fit.r ** 2
        overlap = float((disk & comp.astype(bool)).sum()) / max(float(disk.sum()), 1.0)
        cover = float((disk & comp.astype(bool)).sum()) / area
        if overlap < 0.75 or cover < 0.75 or fit.rms > 0.12 * fit.r:
            log.debug("dropped non-round object at (%.0f, %.0f), r %.0f", fit.x / s, fit.y / s, fit.r / s)
            continue
        # Working pixel centres map to full-resolution (i + 0.5) / s - 0.5.
        cands.append(((fit.x + 0.5) / s - 0.5, (fit.y + 0.5) / s - 0.5, fit.r / s, touches))
    return cands


def ray_profiles(img, cand, others, radii, n_rays, step):
    """Intensity along n_rays rays from the candidate's centre at ``radii`` (image smoothed at the
    sampling step so that the profile is free of aliasing): (azimuths, profile, bad), bad where a ray
    leaves the frame or crosses a neighbour's disc (grown by 3 %: not this capsule's edge)."""
    phi = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    xs = cand.x + np.cos(phi)[:, None] * radii[None, :]
    ys = cand.y - np.sin(phi)[:, None] * radii[None, :]
    prof = sample_blurred(img, xs, ys, max(0.8, step))
    bad = ~np.isfinite(prof)
    for o in others:
        bad |= (xs - o.x) ** 2 + (ys - o.y) ** 2 < (1.03 * o.r) ** 2
    return phi, prof, bad


def refine_outermost(img: np.ndarray, cand, others=(), *, n_rays: int | None = None) -> CircleFit | None:
    """Sub-pixel outline about a region candidate (x, y, r): outermost strong radial-gradient extremum
    on each ray (either polarity), then a robust circle fit.

    ``others``: Candidates whose discs are masked out of this capsule's rays (neighbours in the field).
    """
    r0 = cand.r
    # Sampling step scales with the capsule so that big capsules cost the same (the blur below
    # keeps the profile free of aliasing).
    step = max(0.5, r0 / 400.0)
    n_rays = n_rays or int(np.clip(2 * np.pi * r0 / 3.0, 90, 720))
    radii = np.arange(0.7 * r0, 1.3 * r0 + 4, step)
    phi, prof, bad = ray_profiles(img, cand, others, radii, n_rays, step)
    g = np.abs(np.gradient(np.where(bad, np.nan, prof), step, axis=1))
    g[~np.isfinite(g)] = 0.0
    peak = g.max(axis=1, keepdims=True)
    # Gradient noise from the outer part of the rays (mostly background): |N(0, s)| has median 0.674 s.
    outer = (radii > 1.15 * r0)[None, :] & ~bad
    g_noise = np.median(g[outer]) / 0.674 if outer.sum() > 50 else 0.0
    # "Strong": well above the noise and a fair fraction of the ray's strongest edge. The fraction is low
    # because a dim silhouette (matte shell: I ~ n.l -> 0 at the edge) must beat a bright inner rim.
    strong = g >= np.maximum(0.15 * np.where(peak > 0, peak, np.inf), 5.0 * g_noise)
    is_max = np.zeros_like(strong)
    is_max[:, 1:-1] = (g[:, 1:-1] >= g[:, :-2]) & (g[:, 1:-1] >= g[:, 2:])
    cand_mask = strong & is_max
    ex, ey, ephi = [], [], []
    for i in range(n_rays):
        idx = np.nonzero(cand_mask[i])[0]
        if len(idx) == 0 or peak[i, 0] <= 0:
            continue
        j = idx[-1]
        # A ray whose outer part runs off the image or into a neighbour cannot show the outermost edge.
        if bad[i, j:].any() and bad[i, j + 1:].sum() > 0.5 * (len(radii) - j - 1):
            continue
        a, b, c = g[i, j - 1], g[i, j], g[i, j + 1]
        den = a - 2 * b + c
        off = 0.5 * (a - c) / den if den < 0 else 0.0
        r = radii[j] + np.clip(off, -1, 1) * step
        ex.append(cand.x + r * np.cos(phi[i]))
        ey.append(cand.y - r * np.sin(phi[i]))
        ephi.append(phi[i])
    if len(ex) < 12:
        return None
    # Rays closer than ~2 px of arc (the blur) share their noise.
    corr = max(1.0, 2.0 / (2 * np.pi * r0 / n_rays))
    ex, ey = np.array(ex), np.array(ey)
    fit = fit_silhouette(ex, ey, ephi, corr_len=corr, searched=(cand.x, cand.y, radii[0], radii[-1]))
    if fit is None:
        return None
    # A sphere's silhouette is a circle whatever its depression, as long as the rim stays inside it; a
    # polygonal outline means the depression's corners push the silhouette out (measure.py).
    amp, k = outline_modulation(ex, ey, fit, corr_len=corr)
    return replace(fit, modulation=amp, modulation_order=k)
