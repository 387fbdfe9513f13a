"""The depression's rim, seen face-on: a closed curve r(phi) inside the capsule outline.

The capsule interior is resampled on a polar grid about the capsule centre (720 azimuths; radial bins of
R / 256 or 1 px, whichever is larger, after an anti-alias blur). A rim shows as a radial feature
whatever the imaging mode: a bright or dark line (the rounded ridge: n_z -> 1 there) or an intensity step
(the inverted cap shaded differently from the sphere). The feature map is the larger of the scale-
normalised first and second radial Gaussian derivatives (scales 1, 2, 3 bins), high-passed along r
(slow shading trends removed) and expressed in units of its own robust scatter. Dynamic programming finds
the closed path r(phi) of highest summed feature with bounded slope; radial fold ridges, being radial, barely
register. The path counts as a rim only when it beats the best path through the same map with each
azimuth's profile shifted at random (a null with the same statistics and no coherent curve).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .fitting import FourierCurve, fit_fourier

log = logging.getLogger(__name__)

N_PHI = 720
FOURIER_ORDER = 48


@dataclass(frozen=True)
class RimFit:
    """Rim found about the capsule centre (cx, cy); phi counter-clockwise from +x with y up."""

    found: bool
    reason: str
    score: float
    null_score: float
    coverage: float
    phi: np.ndarray
    r_px: np.ndarray  # NaN where no rim point
    curve: FourierCurve | None
    x_px: float = float("nan")
    y_px: float = float("nan")
    radius_px: float = float("nan")
    radius_sd_px: float = float("nan")


def polar_map(img, cx, cy, r_lo, r_hi, n_r, n_phi=N_PHI, blur=0.0):
    """img sampled at (cx + r cos phi, cy - r sin phi): array (n_phi, n_r), NaN outside the image."""
    import cv2

    src = cv2.GaussianBlur(img, (0, 0), blur) if blur > 0.3 else img
    phi = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    r = np.linspace(r_lo, r_hi, n_r)
    xs = (cx + np.cos(phi)[:, None] * r[None, :]).astype(np.float32)
    ys = (cy - np.sin(phi)[:, None] * r[None, :]).astype(np.float32)
    P = cv2.remap(src, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    return phi, r, P


def sphere_profile(P: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The smooth radial profile a featureless sphere would give, to be subtracted before rim search.

    Any of the shading models seen face-on makes the intensity a smooth function of n_z = sqrt(1 - rho^2)
    (matte: ~n_z, bright field: exp(-k tan^2), fluorescence: ~1/n_z), so the azimuthal median profile is
    fitted with {1, n_z, n_z^2, n_z^3, 1/n_z} by iteratively reweighted least squares (Tukey weights), which
    leaves narrow rim lines and steps as residuals.
    """
    nz = np.sqrt(np.clip(1.0 - rho ** 2, 1e-3, 1.0))
    # nanmedian works column by column in Python; without NaN (the usual case) median is the same.
    m = np.median(P, axis=0) if np.isfinite(P).all() else np.nanmedian(P, axis=0)
    ok = np.isfinite(m)
    if ok.sum() < 10:
        return np.zeros(P.shape[1])
    A = np.column_stack([np.ones_like(nz), nz, nz ** 2, nz ** 3, 1.0 / nz])
    w = np.ones(ok.sum())
    for _ in range(6):
        c, *_ = np.linalg.lstsq(A[ok] * w[:, None], m[ok] * w, rcond=None)
        res = m[ok] - A[ok] @ c
        s = 1.4826 * np.median(np.abs(res)) + 1e-12
        u = res / (4.685 * s)
        w = np.where(np.abs(u) < 1, (1 - u ** 2) ** 2, 0.0)
    return A @ c


def feature_map(P: np.ndarray, lo: int = 0) -> np.ndarray:
    """Radial-feature strength in robust-sigma units (see module docstring)."""
    from scipy.ndimage import gaussian_filter1d

    valid = np.isfinite(P)
    fill = P if valid.all() else np.where(valid, P, np.nanmedian(P) if valid.any() else 0.0)
    # Along the rim (about 1.5 degrees), against noise; corners of W <= 30 (12 degree periods) survive.
    Pa = gaussian_filter1d(fill, 3.0, axis=0, mode="wrap")
    F = np.zeros_like(Pa)
    for s in (1.5, 3.0):
        d1 = np.abs(gaussian_filter1d(Pa, s, axis=1, order=1, mode="nearest")) * s
        d2 = np.abs(gaussian_filter1d(Pa, s, axis=1, order=2, mode="nearest")) * s * s
        F = np.maximum(F, np.maximum(d1, 1.2 * d2))
    F = F - gaussian_filter1d(F, 8.0, axis=1, mode="nearest")
    F[~valid] = 0.0
    # Robust scale on the searched columns (>= lo) only: the context columns are not searched.
    v = F[:, lo:][valid[:, lo:]]
    if v.size == 0:
        return F
    med = np.median(v)
    sig = 1.4826 * np.median(np.abs(v - med)) + 1e-12
    Z = (F - med) / sig
    Z[~valid] = 0.0
    return Z


def energy_map(P: np.ndarray, s: float = 2.0, blur_bins: float = 1.5) -> np.ndarray:
    """Shift-free radial locator (used to place the rim once the path is found).

    Local energy of the scale-normalised first and second Gaussian derivatives along r,
    E = (s I_r)^2 + c (s^2 I_rr)^2, c = 1 + (b / s)^2 (b: image blur in bins). A blurred step (d1 even,
    d2 odd about it), a blurred line (d1 odd, d2 even) and mixes of the two then peak at the feature's
    centre: with this c the odd cross term d1 d2 cancels to first order. The detection map's
    max(|I_r|, |I_rr|) peaks on a line's flank or on a step's side lobe; as oblique light changes the
    step/line mix around the rim its maximum jumps between them: a square-wave bias of r(phi), i.e.
    odd harmonics that were read as folds (axisymmetric rims called polygonal, W = 3, 5, ...).
    """
    from scipy.ndimage import gaussian_filter1d

    valid = np.isfinite(P)
    fill = P if valid.all() else np.where(valid, P, np.nanmedian(P) if valid.any() else 0.0)
    Pa = gaussian_filter1d(fill, 3.0, axis=0, mode="wrap")
    d1 = gaussian_filter1d(Pa, s, axis=1, order=1, mode="nearest") * s
    d2 = gaussian_filter1d(Pa, s, axis=1, order=2, mode="nearest") * s * s
    return d1 * d1 + (1.0 + (blur_bins / s) ** 2) * d2 * d2


def best_path(Z: np.ndarray, kmax: int, penalty: float = 0.3):
    """Closed path maximising sum Z[i, r_i] - penalty sum |r_{i+1} - r_i|, |r_{i+1} - r_i| <= kmax.

    Closure is approximated by running over 1.5 turns and keeping the middle turn.
    Z is one map (n_phi, n_r) or a stack (B, n_phi, n_r) searched together (one pass of the recursion
    for all of them: the per-step cost is Python overhead, not arithmetic).
    Returns (path bins (n_phi,), mean Z along it), or arrays (B, n_phi) and (B,) for a stack.
    """
    from numpy.lib.stride_tricks import sliding_window_view

    single = Z.ndim == 2
    Zb = Z[None] if single else Z
    B, n, m = Zb.shape
    q = n // 4
    order = np.concatenate([np.arange(n - q, n), np.arange(n), np.arange(q)])
    shifts = np.arange(-kmax, kmax + 1)
    cost = penalty * np.abs(shifts)
    ib = np.arange(B)[:, None]
    im = np.arange(m)[None, :]
    back = np.empty((len(order), B, m), np.int16)
    back[0] = 0
    # Padded score row: window d of column j is S[j + shifts[d]] (-inf outside), as np.stack of the
    # shifted copies did; argmax over the last axis keeps the first best shift, as before.
    Sp = np.full((B, m + 2 * kmax), -np.inf)
    Sp[:, kmax:kmax + m] = Zb[:, order[0]]
    win = sliding_window_view(Sp, 2 * kmax + 1, axis=1)  # (B, m, 2 kmax + 1), a view on Sp
    for t in range(1, len(order)):
        cand = win - cost
        j = np.argmax(cand, axis=2)
        back[t] = shifts[j]
        Sp[:, kmax:kmax + m] = cand[ib, im, j] + Zb[:, order[t]]
    S = Sp[:, kmax:kmax + m]
    path = np.empty((B, len(order)), int)
    path[:, -1] = np.argmax(S, axis=1)
    for t in range(len(order) - 1, 0, -1):
        path[:, t - 1] = path[:, t] + back[t, ib[:, 0], path[:, t]]
    mid = path[:, q:q + n]
    score = np.mean(Zb[ib, np.arange(n)[None, :], mid], axis=1)
    if single:
        return mid[0], float(score[0])
    return mid, score


def _prominence(Z, path, half=6):
    """Median over azimuths of Z on the path minus the larger Z ``half`` bins to either side:
    a rim is a line or a step a few bins wide, smooth shading (a highlight's soft edge) is broad."""
    n_r = Z.shape[1]
    ia = np.arange(Z.shape[0])
    side = np.maximum(Z[ia, np.clip(path - half, 0, n_r - 1)], Z[ia, np.clip(path + half, 0, n_r - 1)])
    return float(np.median(Z[ia, path] - side))


def find_rim(img: np.ndarray, cx: float, cy: float, R: float, *, rng: np.random.Generator,
             edge_px: float = 2.0) -> RimFit:
    """Search the rim between 0.3 R and inside the outline band (R - max(0.08 R, 4 edge widths))."""
    dr = max(1.0, R / 256.0)
    r_lo = 0.3 * R
    r_hi = R - max(0.08 * R, 4.0 * edge_px)
    n_r = int((r_hi - r_lo) / dr) + 1
    empty = RimFit(False, "", 0.0, 0.0, 0.0, np.zeros(0), np.zeros(0), None)
    if n_r < 12:
        return RimFit(False, "capsule too small to look for a depression", 0, 0, 0, empty.phi, empty.r_px, None)
    # The map starts 24 bins inside the band (context): truncating a profile at r_lo turns a specular
    # highlight's slope that crosses r_lo into a step-like artefact there (a false round rim).
    pad = int(min(24, np.floor(r_lo / dr)))
    phi, r, P = polar_map(img, cx, cy, r_lo - pad * dr, r_hi, n_r + pad, blur=0.5 * dr if dr > 1 else 0.0)
    P, r_ctx = P[:, pad:], (P, r)
    r = r[pad:]
    coverage = float(np.mean(np.all(np.isfinite(P), axis=1)))
    if coverage < 0.75:
        return RimFit(False, "capsule cut by the image border: depression not measurable", 0, 0, coverage,
                      phi, np.full(len(phi), np.nan), None)
    Pc, rc = r_ctx
    Pf = (Pc - sphere_profile(Pc, rc / R))
    Z = np.ascontiguousarray(feature_map(Pf, pad)[:, pad:])
    Pf = Pf[:, pad:]
    arc = 2 * np.pi * r_hi / len(phi) / dr
    kmax = int(np.ceil(2.0 * arc)) + 1
    # The map and its three azimuth-scrambled copies (the null) go through one batched search.
    stack = [Z]
    for _ in range(3):
        shift = rng.integers(0, n_r, size=len(phi))
        idx = (np.arange(n_r)[None, :] + shift[:, None]) % n_r
        stack.append(np.take_along_axis(Z, idx, axis=1))
    paths, scores = best_path(np.stack(stack), kmax)
    path, score = paths[0], float(scores[0])
    nulls = [float(sc) for sc in scores[1:]]
    null_proms = [_prominence(Zs, pth) for Zs, pth in zip(stack[1:], paths[1:])]
    null = float(np.mean(nulls))
    null_prom = float(np.mean(null_proms))
    prominence = _prominence(Z, path)
    at_edge = np.mean((path <= 1) | (path >= n_r - 2))
    log.debug("rim path score %.2f null %.2f prominence %.2f null %.2f", score, null, prominence, null_prom)
    # A rim is coherent (its path scores well above the best incoherent path through the same map) and
    # narrow (it stands out of its radial neighbourhood more than the null path does), and it is not
    # pinned to the search limits (the outline's own edge band).
    if not (score > 1.5 * null and score > null + 2.0 and prominence > null_prom + 1.5) or at_edge > 0.5:
        why = "no rim: best closed path not above the incoherent null" if at_edge <= 0.5 else "no rim: path pinned to the search limits"
        return RimFit(False, why, score, null, coverage, phi, np.full(len(phi), np.nan), None)
    # Rim position: the local-energy peak within +-3 bins of the path, sub-bin by a parabola; the
    # detection feature at the path says whether the point is informative.
    i = np.arange(len(phi))
    b = Z[i, np.clip(path, 0, n_r - 1)]
    E = energy_map(Pf)
    win = np.clip(path[:, None] + np.arange(-3, 4)[None, :], 1, n_r - 2)
    j = win[i, np.argmax(E[i[:, None], win], axis=1)]
    a, e, c = E[i, j - 1], E[i, j], E[i, j + 1]
    den = a - 2 * e + c
    off = np.where(den < 0, 0.5 * (a - c) / np.where(den < 0, den, -1), 0.0)
    rr = r_lo + (j + np.clip(off, -1, 1)) * dr
    # Points where the feature is weak (the path bridging a gap) carry no information.
    rr = np.where(b > 2.0, rr, np.nan)
    # Neighbouring azimuths share the anti-alias and along-rim smoothing.
    corr = max(1.0, 2.0 * dr / (2 * np.pi * np.nanmean(rr) / len(phi)))
    curve = fit_fourier(phi, rr, FOURIER_ORDER, corr_len=corr)
    if curve is None:
        return RimFit(False, "no rim: too few rim points", score, null, coverage, phi, rr, None)
    r0 = float(curve.coef_cos[0])
    # Statistical error of the mean radius, and half a radial bin for where on the feature the rim is.
    r0_sd = float(np.hypot(curve.se_cos[0], 0.5 * dr))
    x = cx + float(curve.coef_cos[1])
    y = cy - float(curve.coef_sin[1])
    rr = np.where(curve.inliers, rr, np.nan)
    return RimFit(True, "", score, null, coverage, phi, rr, curve, x, y, r0, r0_sd)
