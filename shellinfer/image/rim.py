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

A real shell's rim is a smooth curvature ridge ~sqrt(d R) wide, not a sharp line: the map also holds a
signed broad-ridge response (scales 0.02-0.05 R) of the sense of an intensity extremum where the surface
faces the viewer (n_z -> 1), kept only where it beats the narrow scales and sits near a real extremum;
such a crest is placed at that extremum (see feature_map, _near_crest, _locate_crest; docs/image.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numba
import numpy as np

from .fitting import FourierCurve, fit_fourier
from .sampling import sample_blurred

log = logging.getLogger(__name__)

N_PHI = 720
RIM_SEARCH_LO = 0.3  # inner end of the rim search, units of R
OUTLINE_MARGIN = 0.08  # the rim search ends this far inside the outline (units of R; 4 edge widths if wider)
FOURIER_ORDER = 48
RADIAL_BINS = 256  # radial bin of the polar maps: R / RADIAL_BINS, at least one pixel
CLIPPED_MIN = 0.05  # fraction of azimuths at the search limit above which the rim radius is censored
# A path in a map's last OUTER_LIMIT_BINS radial bins is at the outer search limit (a crest beyond the
# limit leaves its slope's maximum a bin or two inside it), in its first INNER_LIMIT_BINS at the inner one.
OUTER_LIMIT_BINS = 3
INNER_LIMIT_BINS = 2


def radial_bin(R: float) -> float:
    """Radial bin (px) of the rim's polar map for a capsule of radius R px."""
    return max(1.0, R / RADIAL_BINS)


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
    # Fraction of azimuths where the rim sits at the outer search limit (its true radius there may be
    # larger, up to the outline): the mean radius is then censored from below.
    clipped_fraction: float = 0.0
    search_limit_px: float = float("nan")
    # Per azimuth: the rim point sits at the outer search limit (a bound, not a position); None if unknown.
    at_limit: np.ndarray | None = None
    # > 0 when the rim was traced on the dimple's steep inner wall (no crest path stood out): about how far
    # inside the crest that trace lies (two broad ridge scales), px.
    wall_band_px: float = 0.0


def fourier_order(r: np.ndarray) -> int:
    """Order of the rim's Fourier series for samples r on a uniform azimuth grid (NaN: no point).

    An order-K series is determined only where no gap in the points exceeds ~pi / K: the order drops
    with the largest gap (a rim seen on part of its turn resolves fewer harmonics, i.e. folds)."""
    n = len(r)
    have = np.nonzero(np.isfinite(r))[0]
    gap = (np.max(np.diff(np.concatenate([have, [have[0] + n]]))) if have.size else n) * 2 * np.pi / n
    return int(min(FOURIER_ORDER, 0.8 * np.pi / gap))


def polar_map(img, cx, cy, r_lo, r_hi, n_r, n_phi=N_PHI, blur=0.0):
    """img sampled at (cx + r cos phi, cy - r sin phi): array (n_phi, n_r), NaN outside the image."""
    phi = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    r = np.linspace(r_lo, r_hi, n_r)
    xs = (cx + np.cos(phi)[:, None] * r[None, :]).astype(np.float32)
    ys = (cy - np.sin(phi)[:, None] * r[None, :]).astype(np.float32)
    return phi, r, sample_blurred(img, xs, ys, blur)


def sphere_profile(P: np.ndarray, rho: np.ndarray, knot_spacing: float = 0.0) -> np.ndarray:
    """The smooth radial profile a featureless sphere would give, to be subtracted before rim search.

    Any of the shading models seen face-on makes the intensity a smooth function of n_z = sqrt(1 - rho^2)
    (matte: ~n_z, bright field: exp(-k tan^2), fluorescence: ~1/n_z), so the azimuthal median profile is
    fitted with {1, n_z, n_z^2, n_z^3, 1/n_z} by iteratively reweighted least squares (Tukey weights), which
    leaves narrow rim lines and steps as residuals.

    ``knot_spacing`` > 0 (units of R) adds a cubic B-spline with knots that far apart to the basis: a
    flexible baseline that follows any smooth profile (a specular highlight's shoulder defeats the
    5-term basis, whose robust fit then gives up the band's outer end and bends away there: a fake ring),
    but which also takes up the azimuthal mean of a polygonal rim, so it only serves as a check
    (find_rim). Its weights start from the profile's departure from a running median (31 bins): narrow
    lines are rejected from the start (a free spline fit soaks up a strong rim line before the weights
    can drop it), while a smooth, steep end (a running median leaves monotone data as it is) is kept.
    """
    nz = np.sqrt(np.clip(1.0 - rho ** 2, 1e-3, 1.0))
    # nanmedian works column by column in Python; without NaN (the usual case) median is the same.
    m = np.median(P, axis=0) if np.isfinite(P).all() else np.nanmedian(P, axis=0)
    ok = np.isfinite(m)
    if ok.sum() < 10:
        return np.zeros(P.shape[1])
    A = np.column_stack([np.ones_like(nz), nz, nz ** 2, nz ** 3, 1.0 / nz])

    def tukey(res):
        u = np.minimum(np.abs(res / (4.685 * (1.4826 * np.median(np.abs(res)) + 1e-12))), 1.0)
        return (1 - u ** 2) ** 2  # Tukey biweight (zero beyond |u| = 1)

    w = np.ones(ok.sum())
    if knot_spacing > 0:
        from scipy.interpolate import BSpline
        from scipy.ndimage import median_filter

        a, b = float(rho[0]), float(rho[-1])
        nk = max(1, int(round((b - a) / knot_spacing)))
        t = np.concatenate([[a] * 3, np.linspace(a, b, nk + 1), [b] * 3])
        A = np.column_stack([A, BSpline.design_matrix(np.clip(rho, a, b), t, 3).toarray()])
        w = tukey(m[ok] - median_filter(m[ok], 31, mode="nearest"))
    for _ in range(6):
        c, *_ = np.linalg.lstsq(A[ok] * w[:, None], m[ok] * w, rcond=None)
        w = tukey(m[ok] - A[ok] @ c)
    return A @ c


NARROW_SCALES = (1.5, 3.0)  # bins: the sharp rim line or step of a thin shell
# Knots of the check map's flexible baseline: well above a rim line's width and the narrow detector's
# 8-bin high-pass, so that the baseline holds no structure at the scales the detector sees.
CHECK_KNOT_SPACING_R = 0.1  # units of R
CHECK_KNOT_BINS = 24.0  # radial bins
STIFF_MISFIT_RATIO = 10.0
BROAD_SCALES_R = (0.02, 0.035, 0.05)  # units of R: the rounded crest of a thicker shell (width ~ sqrt(d R))


def broad_scales(dr: float, R: float) -> tuple:
    """Broad ridge scales in bins (those wider than the narrow ones)."""
    return tuple(s * R / dr for s in BROAD_SCALES_R if s * R / dr > NARROW_SCALES[-1])


def feature_map(P: np.ndarray, lo: int = 0, hi: int | None = None, *, raw: np.ndarray | None = None, polarity: float = 0.0,
                broad: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """Radial-feature strength in robust-sigma units (see module docstring), and the scale (bins) of
    the response that won at each point.

    Narrow scales: max(s |I_r|, 1.2 s^2 |I_rr|) of the sphere-subtracted map P, high-passed along r.
    Broad scales (``broad``, on ``raw``, the map before sphere subtraction, whose ringing would fake
    broad features): the signed ridge -polarity s^2 I_rr, each high-passed at 4 s. A rim's crest is where
    the surface turns towards the viewer (n_z -> 1), so it is an intensity extremum of the same sense as
    the capsule centre relative to its edge (``polarity`` = sign(I_centre - I_edge)); the inner wall
    of a bowl and the crest's outer foot are extrema of the other sense and do not register.
    """
    from scipy.ndimage import gaussian_filter1d

    valid = np.isfinite(P)

    def _fill(A):
        return A if valid.all() else np.where(valid, A, np.nanmedian(A) if valid.any() else 0.0)

    # Along the rim (about 1.5 degrees), against noise; corners of W <= 30 (12 degree periods) survive.
    Pa = gaussian_filter1d(_fill(P), 3.0, axis=0, mode="wrap")
    F = np.zeros_like(Pa)
    for s in NARROW_SCALES:
        d1 = np.abs(gaussian_filter1d(Pa, s, axis=1, order=1, mode="nearest")) * s
        d2 = np.abs(gaussian_filter1d(Pa, s, axis=1, order=2, mode="nearest")) * s * s
        F = np.maximum(F, np.maximum(d1, 1.2 * d2))
    F = F - smooth_radial(F, 8.0)
    F[~valid] = 0.0
    S = np.full(F.shape, NARROW_SCALES[0])
    # Robust scale on the searched columns (>= lo) only: the context columns are not searched. It is
    # the narrow map's (mostly noise); broad responses are expressed in the same units, so a broad crest
    # counts by its strength over the noise, not over the broad shading structure.
    v = F[:, lo:hi][valid[:, lo:hi]]
    if v.size == 0:
        return F, S
    med = np.median(v)
    sig = 1.4826 * np.median(np.abs(v - med)) + 1e-12
    Z = (F - med) / sig
    if broad and polarity != 0.0 and raw is not None:
        Ra = gaussian_filter1d(_fill(raw), 3.0, axis=0, mode="wrap")

        def ridge(s):
            G = -polarity * smooth_radial(Ra, s, truncate=3.0, order=2) * s * s
            # The high-pass only removes a slow trend: a short kernel tail is enough (and much cheaper).
            return (G - smooth_radial(G, 4.0 * s, truncate=2.0)) / sig

        # Scale selection (Lindeberg 1998): the scale-normalised ridge response of a line of width w
        # peaks at s ~ sqrt(2) w, so a broad scale describes the feature only where it beats the same
        # response at the narrow scales; a sharp rim line stays with the narrow detector and locator.
        Gn = np.maximum.reduce([ridge(s) for s in NARROW_SCALES])
        # Noise of one bin of the azimuth-smoothed map (from first differences along r).
        noise = 1.4826 * np.median(np.abs(np.diff(Ra, axis=1))) / np.sqrt(2) + 1e-12
        for s in broad:
            G = ridge(s) * _near_crest(Ra, s, polarity, 2.0 * noise)
            win = (G > Z) & (G > Gn)
            Z = np.where(win, G, Z)
            S = np.where(win, s, S)
    Z[~valid] = 0.0
    return Z, S


FFT_RADIUS_MIN = 40  # bins: Gaussian kernels reaching this far or further are applied by FFT


def smooth_radial(A: np.ndarray, sigma: float, truncate: float = 4.0, order: int = 0) -> np.ndarray:
    """gaussian_filter1d(A, sigma, axis=1, order=order, mode="nearest", truncate=truncate) for order 0 or
    2 (even kernels), by FFT for long kernels (the broad ridges' trend at 4 s reaches ~100 bins: ~10 ms
    direct per map; same kernel and edge padding, equal to rounding, ~1e-15 relative)."""
    from scipy import fft
    from scipy.ndimage import gaussian_filter1d

    rad = int(truncate * float(sigma) + 0.5)  # scipy's kernel radius
    if rad < FFT_RADIUS_MIN or order not in (0, 2):
        return gaussian_filter1d(A, sigma, axis=1, order=order, mode="nearest", truncate=truncate)
    x = np.arange(-rad, rad + 1)
    w = np.exp(-0.5 / (sigma * sigma) * x * x)
    w /= w.sum()
    if order == 2:
        w = w * (x * x / sigma ** 4 - 1.0 / sigma ** 2)  # d^2/dx^2 of the normalised Gaussian
    n = A.shape[1]
    L = fft.next_fast_len(n + 4 * rad, real=True)
    Ap = np.pad(A, ((0, 0), (rad, rad)), mode="edge")
    out = fft.irfft(fft.rfft(Ap, L, axis=1) * fft.rfft(w, L)[None, :], L, axis=1)
    return out[:, 2 * rad:2 * rad + n]


def _near_crest(Ra, s, polarity, drop):
    """1 within 2 s (along r) of a crest: a maximum of polarity * I (smoothed at s / 3) standing ``drop``
    above its lowest point on either side within 2 s; else 0. The sphere's own shading steepens
    towards the outline (its curvature grows, I ~ 1 / n_z in fluorescence), which the ridge filter
    alone would take for a broad crest; a real crest turns the surface to face the viewer, n_z -> 1, an
    extremum of I."""
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d, minimum_filter1d

    Q = polarity * gaussian_filter1d(Ra, max(1.0, s / 3), axis=1, mode="nearest")
    w = 2 * int(np.ceil(s))  # even: the one-sided windows below are exactly [j - w, j] and [j, j + w]
    n = Q.shape[1]
    peak = Q >= maximum_filter1d(Q, 2 * w + 1, axis=1, mode="nearest")
    # Lowest point within w to the left and to the right (windows ending / starting at the point).
    left = minimum_filter1d(Q, w + 1, axis=1, origin=w // 2, mode="nearest")
    right = minimum_filter1d(Q, w + 1, axis=1, origin=-(w // 2), mode="nearest")
    peak &= (Q - left > drop) & (Q - right > drop)
    peak[:, :1] = peak[:, n - 1:] = False
    return maximum_filter1d(peak.astype(np.float64), 2 * w + 1, axis=1, mode="constant")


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
    Z is one map (n_phi, n_r) or a stack (B, n_phi, n_r) searched independently (the map and its nulls).
    Returns (path bins (n_phi,), mean Z along it), or arrays (B, n_phi) and (B,) for a stack.
    """
    single = Z.ndim == 2
    Zb = np.ascontiguousarray(Z[None] if single else Z, dtype=np.float64)
    B, n, m = Zb.shape
    q = n // 4
    order = np.concatenate([np.arange(n - q, n), np.arange(n), np.arange(q)]).astype(np.int64)
    cost = penalty * np.abs(np.arange(-kmax, kmax + 1)).astype(np.float64)
    path = np.empty((B, len(order)), np.int64)
    for k in range(B):
        _dp_path(Zb[k], order, int(kmax), cost, path[k])
    mid = path[:, q:q + n]
    ib = np.arange(B)[:, None]
    score = np.mean(Zb[ib, np.arange(n)[None, :], mid], axis=1)
    if single:
        return mid[0], float(score[0])
    return mid, score


@numba.njit(cache=True, nogil=True)
def _dp_path(Z, order, kmax, cost, path):
    """The recursion of best_path on one map: S_t[j] = max_d (S_{t-1}[j + d] - cost[d]) + Z[order[t], j]
    over |d| <= kmax inside the band, the first best d on ties (in order d = -kmax..kmax); then the
    backtrack from the last row's first maximum into ``path``."""
    n_t, m = len(order), Z.shape[1]
    back = np.zeros((n_t, m), np.int16)
    S = Z[order[0]].copy()
    T = np.empty(m)
    for t in range(1, n_t):
        row = Z[order[t]]
        for j in range(m):
            best = -np.inf
            bd = 0
            for d in range(max(-kmax, -j), min(kmax, m - 1 - j) + 1):
                v = S[j + d] - cost[d + kmax]
                if v > best:  # strict: the first best shift in ascending order
                    best = v
                    bd = d
            T[j] = best + row[j]
            back[t, j] = bd
        S, T = T, S
    jb = 0
    for j in range(1, m):
        if S[j] > S[jb]:
            jb = j
    path[n_t - 1] = jb
    for t in range(n_t - 1, 0, -1):
        path[t - 1] = path[t] + back[t, path[t]]


def _prominence(Z, path, half=6):
    """Median over azimuths of Z on the path minus the larger Z ``half`` bins to either side:
    a rim is a line or a step a few bins wide (``half`` may be per azimuth: a broad crest found at a
    broad scale s is judged against its neighbourhood at 2 s), smooth shading (a highlight's soft edge)
    is broader still."""
    n_r = Z.shape[1]
    ia = np.arange(Z.shape[0])
    side = np.maximum(Z[ia, np.clip(path - half, 0, n_r - 1)], Z[ia, np.clip(path + half, 0, n_r - 1)])
    return float(np.median(Z[ia, path] - side))


def _polarity(img, cx, cy, R) -> float:
    """sign(I_centre - I_edge): +1 when the capsule's centre (n_z = 1) is brighter than its edge."""
    _, _, C = polar_map(img, cx, cy, 0.0, 0.15 * R, 6, n_phi=64)
    _, _, E = polar_map(img, cx, cy, 0.8 * R, 0.88 * R, 6, n_phi=64)
    d = float(np.nanmedian(C) - np.nanmedian(E)) if np.isfinite(C).any() and np.isfinite(E).any() else 0.0
    return float(np.sign(d))


def _parabola_offset(a, e, c):
    """Sub-bin offset, within +-1 bin, of a peak at the middle of three samples (a, e, c) from the
    parabola through them; 0 where they do not bend down."""
    den = a - 2 * e + c
    return np.clip(np.where(den < 0, 0.5 * (a - c) / np.where(den < 0, den, -1), 0.0), -1, 1)


def _locate(Pf, path, s, w):
    """Per azimuth, the local-energy peak (energy_map at scale s) within +-w bins of the path, sub-bin
    by a parabola (in bins)."""
    n_r = Pf.shape[1]
    i = np.arange(Pf.shape[0])
    E = energy_map(Pf, s)
    win = np.clip(path[:, None] + np.arange(-w, w + 1)[None, :], 1, n_r - 2)
    j = win[i, np.argmax(E[i[:, None], win], axis=1)]
    return j + _parabola_offset(E[i, j - 1], E[i, j], E[i, j + 1])


def _locate_crest(P, path, s, pol):
    """Per azimuth, the extremum of pol * I (smoothed at s / 3 along r, 3 bins along the rim) within
    +-2 s bins of the path, sub-bin by a parabola (in bins); NaN where the extremum sits on the window's
    edge (no crest there)."""
    from scipy.ndimage import gaussian_filter1d

    valid = np.isfinite(P)
    fill = P if valid.all() else np.where(valid, P, np.nanmedian(P))
    Q = pol * gaussian_filter1d(gaussian_filter1d(fill, 3.0, axis=0, mode="wrap"), max(1.0, s / 3), axis=1,
                                mode="nearest")
    n_r = P.shape[1]
    i = np.arange(P.shape[0])
    # The ridge response peaks where I bends most, which for a flat-topped crest beside the sphere's
    # steepening slope (fluorescence: I ~ 1 / n_z) lies on the crest's outer foot, up to ~2 s away.
    w = int(np.ceil(2 * s))
    win = np.clip(path[:, None] + np.arange(-w, w + 1)[None, :], 0, n_r - 1)
    k = np.argmax(Q[i[:, None], win], axis=1)
    j = win[i, k]
    inner = (k > 0) & (k < 2 * w) & (j > 0) & (j < n_r - 1)
    jj = np.clip(j, 1, n_r - 2)
    return np.where(inner, j + _parabola_offset(Q[i, jj - 1], Q[i, jj], Q[i, jj + 1]), np.nan)


def find_rim(img: np.ndarray, cx: float, cy: float, R: float, *, rng: np.random.Generator,
             edge_px: float = 2.0) -> RimFit:
    """Search the rim between 0.3 R and inside the outline band (R - max(OUTLINE_MARGIN R, 4 edge widths))."""
    dr = radial_bin(R)
    r_lo = RIM_SEARCH_LO * R
    r_hi = R - max(OUTLINE_MARGIN * R, 4.0 * edge_px)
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
    pol = _polarity(img, cx, cy, R)
    broad = broad_scales(dr, R)
    # A narrow feature must stand out against both the stiff sphere model and a flexible smooth baseline
    # (sphere_profile with B-spline knots >= 24 bins apart, narrow lines rejected): each subtraction makes
    # its own artefacts where the other does not. The stiff fit gives up the band's outer end on specular
    # spheres and bends away there (a false round rim at ~0.89 R, up to 30 sd on bright-field ends); the
    # flexible one takes up a polygonal rim's azimuthal mean (a round ghost ring). A rim is in the image
    # and in both maps.
    # Used only where the stiff model fails to describe the profile (robust residual scale over the band
    # above 10 times the flexible one's: ~40 on specular spheres, 2-4 where the flexible baseline merely
    # takes up a polygonal rim's azimuthal mean, whose ghost ring would cost such rims their corners).
    knots = max(CHECK_KNOT_SPACING_R, CHECK_KNOT_BINS * dr / R)
    prof2 = sphere_profile(Pc, rc / R, knot_spacing=knots)
    mprof = np.median(Pc, axis=0) if np.isfinite(Pc).all() else np.nanmedian(Pc, axis=0)
    mad1 = float(np.nanmedian(np.abs((mprof - (Pc - Pf)[0])[pad:])))
    mad2 = float(np.nanmedian(np.abs((mprof - prof2)[pad:])))
    Z2 = feature_map(Pc - prof2, pad)[0][:, pad:] if mad1 > STIFF_MISFIT_RATIO * mad2 else None

    def detection_map(sense, Pf=Pf, Pc=Pc):
        Z, S = feature_map(Pf, pad, raw=Pc, polarity=sense, broad=broad)
        Z, S = np.ascontiguousarray(Z[:, pad:]), np.ascontiguousarray(S[:, pad:])
        if Z2 is not None:
            Z = np.where(S > NARROW_SCALES[-1], Z, np.minimum(Z, Z2))
        return Z, S

    Pf, Praw = Pf[:, pad:], Pc[:, pad:]
    arc = 2 * np.pi * r_hi / len(phi) / dr
    kmax = int(np.ceil(2.0 * arc)) + 1
    Z, S = detection_map(pol)
    path, score, null, prominence, null_prom = _path_search(Z, S, kmax, rng)
    coherent = _coherent(score, null, prominence, null_prom)
    wall = False
    if not coherent and broad and pol != 0.0:
        # The band where the depression meets the shell has two broad extrema: the crest (n_z = 1, the
        # sense of the capsule centre) and, just inside it, the steep inner wall of the dimple (n_z -> 0,
        # the sense of the outline: dark in transmission by path length, bright in fluorescence). Where no
        # crest path stands out, the wall's closed path is the rim's trace (it has the rim's corners; its
        # radius lies inside the crest's, see the note in measure.py). Its own null is drawn from a child
        # generator, so the other capsules' nulls are those of the crest search alone.
        Zw, Sw = detection_map(-pol)
        res = _path_search(Zw, Sw, kmax, rng.spawn(1)[0])
        pinned = np.mean(res[0] < INNER_LIMIT_BINS) + np.mean(res[0] >= n_r - OUTER_LIMIT_BINS)
        log.debug("wall path score %.2f null %.2f prominence %.2f null %.2f pinned %.2f", *res[1:], pinned)
        if _coherent(*res[1:]) and pinned <= 0.5:
            Z, S = Zw, Sw
            path, score, null, prominence, null_prom = res
            coherent, wall = True, True
    ia = np.arange(len(phi))
    at_inner = float(np.mean(path < INNER_LIMIT_BINS))
    # Azimuths where the path sits at the outer search limit: the rim may lie beyond it, in the
    # outline band, where it cannot be told from the outline's own edge (deep depressions).
    outer = path >= n_r - OUTER_LIMIT_BINS
    at_outer = float(np.mean(outer))
    at_edge = at_inner + at_outer
    log.debug("rim path score %.2f null %.2f prominence %.2f null %.2f wall %s", score, null, prominence, null_prom,
              wall)
    if coherent and at_outer > 0.5:
        return RimFit(False, f"depression rim not separable from the outline (at the search limit {r_hi / R:.2f} R "
                      f"on {100 * at_outer:.0f} % of azimuths): opening angle above ~{np.degrees(np.arcsin(r_hi / R)):.0f} deg, "
                      "not measured", score, null, coverage, phi, np.full(len(phi), np.nan), None,
                      clipped_fraction=at_outer, search_limit_px=r_hi)
    if not coherent or at_edge > 0.5:
        why = "no rim: best closed path not above the incoherent null" if at_edge <= 0.5 else "no rim: path pinned to the search limits"
        return RimFit(False, why, score, null, coverage, phi, np.full(len(phi), np.nan), None, search_limit_px=r_hi)
    # Rim position: the local-energy peak within +-3 bins of the path, sub-bin by a parabola; the
    # detection feature at the path says whether the point is informative.
    i = ia
    b = Z[i, np.clip(path, 0, n_r - 1)]
    rr = _locate(Pf, path, 2.0, 3)
    # A crest found at a broad scale (the path mostly there): placed at the extremum of the intensity,
    # where the surface faces the viewer (n_z = 1: the highest point of the rim), on every azimuth that
    # has one near the path. The ridge response itself peaks where I bends most, on the crest's foot.
    # A narrow line on a steep slope (blur wider than the line) has no extremum: the energy locator
    # stays there (both mark the line's centre when both exist).
    s_path = S[i, path]
    if broad and np.mean(s_path > NARROW_SCALES[-1]) > 0.5:
        s_b = float(np.median(s_path[s_path > NARROW_SCALES[-1]]))
        rc = _locate_crest(Praw, path, s_b, -pol if wall else pol)
        rr = np.where(np.isfinite(rc), rc, rr)
    rr = r_lo + rr * dr
    # Points where the feature is weak (the path bridging a gap) carry no information.
    rr = np.where(b > 2.0, rr, np.nan)
    # Neighbouring azimuths share the anti-alias and along-rim smoothing.
    corr = max(1.0, 2.0 * dr / (2 * np.pi * np.nanmean(rr) / len(phi)))
    order = fourier_order(rr)
    curve = fit_fourier(phi, rr, order, corr_len=corr) if order >= 2 else None
    if curve is None:
        return RimFit(False, "no rim: too few rim points", score, null, coverage, phi, rr, None, search_limit_px=r_hi)
    r0 = float(curve.coef_cos[0])
    # Statistical error of the mean radius, and half a radial bin for where on the feature the rim is.
    r0_sd = float(np.hypot(curve.se_cos[0], 0.5 * dr))
    x = cx + float(curve.coef_cos[1])
    y = cy - float(curve.coef_sin[1])
    rr = np.where(curve.inliers, rr, np.nan)
    return RimFit(True, "", score, null, coverage, phi, rr, curve, x, y, r0, r0_sd, clipped_fraction=at_outer,
                  search_limit_px=r_hi, at_limit=outer, wall_band_px=2.0 * float(max(broad)) * dr if wall else 0.0)


# The outline band (a deep depression's rim beyond the main search limit, docs/image.md step 5): searched from
# BAND_LO R, overlapping the main band's outer end so that a rim whose sides sag inside the main limit is
# followed continuously, to BAND_EDGE_WIDTHS outline edge widths inside R (the silhouette's own step).
BAND_LO = 0.86
BAND_EDGE_WIDTHS = 2.0
# Radial bins of the band's map, in main-map bins: the band is ~0.1 R wide and a deep rim's sides sag only
# 2-5 % of R below its corners, so it is sampled twice as finely.
BAND_BIN_FRACTION = 0.5
BAND_BINS_MIN = 12  # fewest radial bins the band must span (capsules of R >~ 45 px)
# Crest-sense ridge scales of the band map: the narrow ones (bins) and these (units of R): a deep rim's
# crest is a line 0.01-0.03 R wide there.
BAND_SCALES_R = (0.01, 0.02)


def find_band_rim(img: np.ndarray, cx: float, cy: float, R: float, *, rng: np.random.Generator,
                  edge_px: float = 2.0) -> RimFit:
    """A rim in the outline band (BAND_LO R to R - BAND_EDGE_WIDTHS edge widths), where the main search
    (find_rim) does not look because the outline's own edge dominates the map there.

    The capsule's silhouette is round and centred (the caller's outline fit), so the outline's edge and the
    sphere's limb shading are the same on every azimuth: each radius' azimuthal median is removed, and what
    is left varies with azimuth. A deep polygonal rim does: its corners run out towards the silhouette and
    its sides sag inwards between them (scallops). The crest is where the surface faces the viewer, an
    intensity extremum of the capsule centre's sense (as the main map's broad ridges): the signed ridge
    response at the narrow scales and BAND_SCALES_R, in units of its robust scatter; the closed path and its
    coherence test are the main search's. An axisymmetric rim in the band is the same on every azimuth and
    is removed with the median: this search only finds rims that are not round, and whether the path is a
    polygon is for the corner count (folds.band_corners). ``r_px`` holds the path radii; those at the
    outer limit (corners beyond it) are marked in ``at_limit``.
    """
    from scipy.ndimage import gaussian_filter1d

    dr = BAND_BIN_FRACTION * radial_bin(R)
    r_lo, r_hi = BAND_LO * R, R - BAND_EDGE_WIDTHS * edge_px
    n_r = int((r_hi - r_lo) / dr) + 1 if r_hi > r_lo else 0
    none = RimFit(False, "", 0.0, 0.0, 0.0, np.zeros(0), np.zeros(0), None, search_limit_px=r_hi)
    if n_r < BAND_BINS_MIN:
        return replace(none, reason="outline band too narrow to search")
    phi, r, P = polar_map(img, cx, cy, r_lo, r_hi, n_r, blur=0.5 * dr if dr > 1 else 0.0)
    pol = _polarity(img, cx, cy, R)
    if not np.isfinite(P).all() or pol == 0.0:
        return replace(none, reason="outline band not searchable (cut by the border or no contrast)")
    D = P - np.median(P, axis=0, keepdims=True)
    D = gaussian_filter1d(D, 3.0, axis=0, mode="wrap")  # along the rim, as feature_map
    G = np.full(D.shape, -np.inf)
    S = np.zeros(D.shape)
    for s in sorted(set(NARROW_SCALES) | {f * R / dr for f in BAND_SCALES_R}):
        g = -pol * gaussian_filter1d(D, s, axis=1, order=2, mode="nearest") * s * s
        win = g > G
        G, S = np.where(win, g, G), np.where(win, s, S)
    med = np.median(G)
    Z = np.ascontiguousarray((G - med) / (1.4826 * np.median(np.abs(G - med)) + 1e-12))
    arc = 2 * np.pi * r_hi / len(phi) / dr
    path, score, null, prominence, null_prom = _path_search(Z, np.ascontiguousarray(S), int(np.ceil(2.0 * arc)) + 1, rng)
    log.debug("band path score %.2f null %.2f prominence %.2f null %.2f", score, null, prominence, null_prom)
    if not _coherent(score, null, prominence, null_prom):
        return replace(none, reason="no rim in the outline band", score=score, null_score=null, coverage=1.0)
    outer = path >= n_r - OUTER_LIMIT_BINS  # the band's bins are BAND_BIN_FRACTION of the main map's
    # Sub-bin: the parabola through the map's three values about the path (the bins quantise a side's sag,
    # 2-5 % of R, into a few steps, which the corner count would read as noise).
    i, j = np.arange(len(phi)), np.clip(path, 1, n_r - 2)
    off = np.where(path == j, _parabola_offset(Z[i, j - 1], Z[i, j], Z[i, j + 1]), 0.0)
    rr = np.interp(path + off, np.arange(n_r), r)  # the map's own radii (its bins span r_lo..r_hi)
    return RimFit(True, "", score, null, 1.0, phi, rr, None, cx, cy, float(np.mean(rr)), 0.5 * dr,
                  clipped_fraction=float(np.mean(outer)), search_limit_px=r_hi, at_limit=outer)


def _path_search(Z, S, kmax, rng):
    """Best closed path through Z and through three azimuth-scrambled copies (the null, searched in the
    same batch): (path, score, null score, prominence, null prominence)."""
    n_phi, n_r = Z.shape
    stack, scales = [Z], [S]
    for _ in range(3):
        shift = rng.integers(0, n_r, size=n_phi)
        idx = (np.arange(n_r)[None, :] + shift[:, None]) % n_r
        stack.append(np.take_along_axis(Z, idx, axis=1))
        scales.append(np.take_along_axis(S, idx, axis=1))
    paths, scores = best_path(np.stack(stack), kmax)
    ia = np.arange(n_phi)

    def half_of(Ss, pth):
        return np.maximum(6, np.round(2.0 * Ss[ia, pth])).astype(int)

    null = float(np.mean([float(sc) for sc in scores[1:]]))
    null_prom = float(np.mean([_prominence(Zs, pth, half_of(Ss, pth))
                               for Zs, Ss, pth in zip(stack[1:], scales[1:], paths[1:])]))
    return paths[0], float(scores[0]), null, _prominence(Z, paths[0], half_of(S, paths[0])), null_prom


def _coherent(score, null, prominence, null_prom) -> bool:
    """A rim is coherent (its path scores well above the best incoherent path through the same map) and
    narrow (it stands out of its radial neighbourhood more than the null path does)."""
    return score > 1.5 * null and score > null + 2.0 and prominence > null_prom + 1.5
