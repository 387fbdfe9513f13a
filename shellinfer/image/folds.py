"""Count the s-cone folds W of a depression from three cues, reconciled by model comparison.

Cues (Quilliet 2012 sec. 4: W = number of maxima of the rim's azimuthal undulation):

1. rim spectrum: Fourier amplitudes A_k of the rim curve r(phi) with their standard errors;
2. rim corners: the number of prominent maxima of r(phi) (a check, not used in the evidence);
3. fold streaks: the angular intensity profile in an annulus inside the rim (0.35 .. 0.85 r_rim(phi)),
   radial shading removed; its spectrum B_k, normalised by its high-frequency floor. A fold often shows two
   streaks (both flanks), i.e. strong 2W, 4W... and weak W harmonics.

For each candidate W (3 .. 30) the log evidence against "no modulation" is, per cue, summed over the first
three harmonics m W:  L(W) = sum_m (Z^2_{mW} / 2 - ln N_eff), Z^2 = |c_{mW}|^2 / var (chi^2 with 2 dof
under noise), -ln N_eff being the BIC price of the harmonic's two parameters. Sub-harmonics (W/2) pay for
their empty odd harmonics, the doubled count 2W lacks the strong fundamental of the rim: this is how the
2W streaks are kept from doubling the count. p(W) ~ exp(L_rim + L_int) with "axisymmetric" at L = 0 gives
the count, its sd and a confidence.

Whether the rim is a polygon at all is decided on its shape too (the definition the mesh observer uses,
solver/rim_corners.py): the located rim points have W visible corners when they stand a fraction of the
W-fold convexity limit 2 / (W^2 - 1) above their saddles (Quilliet 2012 sec. 4.1). A rim whose corners
are plain but whose spectrum is spread by a few mislocated points (the path jumping to a neighbouring
feature for some azimuths raises every harmonic's local floor) is polygonal by its corners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import FOLDS_MIN
from ..solver.rim_corners import RimCorners, count_rim_corners
from .rim import CLIPPED_MIN, RimFit, polar_map

W_MIN, W_MAX = FOLDS_MIN, 30
N_HARM = 3
EVIDENCE_MIN = 5.0  # ln Bayes factor: "very strong" on the Kass-Raftery scale
# Smallest W-th rim harmonic, relative to the rim radius, read as folding. s-cone rims undulate by
# several per cent (procedural test shapes: >= 2.4 %); a significant but sub-per-cent undulation is
# shading, pixel or mesh texture (a solver bowl on its icosahedral 2,562-vertex mesh: 0.4 %, W = 5).
MODULATION_MIN = 0.01
FOURIER_ORDER_CREASES = 48  # harmonics of the crease profile scored (3 W for W = 15 is 45)
# Fewest located rim points (of the 720 azimuths) the corner counter is given: a rim seen on less than
# about a third of its turn leaves gaps wider than a side of most polygons.
CORNER_POINTS_MIN = 240
# Azimuths per block of rim points handed to the corner counter as one (median) point: neighbouring
# points share the feature map's along-rim smoothing (Gaussian, 3 azimuths), so the counter's noise, from
# second differences, is that of independent points only across blocks this long (4 degrees; a 15-gon's
# side is 24), and a median ignores a few points located on a neighbouring feature.
CORNER_BLOCK = 8
# Fewest blocks a rim's corners are counted over: below 8 (45 deg a block) even W = 3's three corners and
# three sides have fewer than three blocks each, and a maximum is not told from a sample's noise.
CORNER_BLOCKS_MIN = 8


@dataclass(frozen=True)
class FoldCount:
    state: str  # "axisymmetric" or "polygonal"
    folds: int | None
    folds_sd: float
    confidence: float
    angles_rad: tuple
    evidence: float
    cue_rim: int | None
    cue_corners: int | None
    cue_streaks: int | None
    by_corners: bool = False  # polygonal by the rim's visible corners alone (the spectrum did not decide)


def _chi2(amp2: np.ndarray, half: int = 8) -> np.ndarray:
    """Per-harmonic chi^2 (2 dof) against the local noise floor: the median of |c_j|^2 over
    0 < |j - k| <= half, j >= 2 (peaks are sparse, so the median is the noise; a median of chi^2_2 is
    2 ln 2 times the per-component variance). Correlated noise makes the floor rise towards low k; a
    local floor follows it where a single white-noise level would not."""
    amp2 = np.asarray(amp2, float)
    K = len(amp2) - 1
    out = np.zeros(K + 1)
    if K < 3:  # no neighbour j >= 2 besides k itself: no floor (the former loop's infinite median)
        return out
    k = np.arange(2, K + 1)[:, None]
    j = k + np.concatenate([np.arange(-half, 0), np.arange(1, half + 1)])[None, :]
    valid = (j >= 2) & (j <= K)
    med = np.nanmedian(np.where(valid, amp2[np.clip(j, 0, K)], np.nan), axis=1)
    out[2:] = 2 * np.log(2) * amp2[2:] / np.maximum(med, 1e-30)
    return out


def _evidence(z2: np.ndarray, n_eff: float) -> np.ndarray:
    """L(W) for W = 0..len-1 from per-harmonic chi^2 values z2[k] (k = 0..K)."""
    K = len(z2) - 1
    L = np.full(W_MAX + 1, -np.inf)
    pen = np.log(max(n_eff, 2.0))
    for w in range(W_MIN, W_MAX + 1):
        if w > K:
            break
        # Nested models: the fundamental alone, then with its 2nd and 3rd harmonics; keep the best.
        terms = np.cumsum([z2[m * w] / 2.0 - pen for m in range(1, N_HARM + 1) if m * w <= K])
        L[w] = terms.max()
    return L


def _streak_profile_frame(img, rim: RimFit, ellipse):
    """As _streak_profile, in a tilted dimple's own frame: the annulus 0.35..0.85 of the rim, mapped
    through the rim's ellipse (image point = ellipse.from_frame(t, f rho(t)))."""
    import cv2

    rho = rim.curve(rim.phi) / ellipse.a
    fr = np.linspace(0.35, 0.85, 24)
    T = np.repeat(rim.phi[:, None], len(fr), 1)
    x, y = ellipse.from_frame(T.ravel(), (fr[None, :] * rho[:, None]).ravel())
    S = cv2.remap(np.asarray(img, np.float32), x.reshape(T.shape).astype(np.float32), y.reshape(T.shape).astype(np.float32),
                  cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan).astype(float)
    S = S - np.nanmean(S, axis=0, keepdims=True)
    q = np.nanmean(S, axis=1)
    return np.nan_to_num(q - np.nanmean(q))


def _streak_profile(img, cx, cy, rim: RimFit):
    """Angular profile of the annulus 0.35..0.85 r_rim(phi) with each radius' azimuthal mean removed."""
    rr = rim.curve(rim.phi)
    fr = np.linspace(0.35, 0.85, 24)
    r_max = float(np.max(rr))
    dr = max(1.0, r_max / 256.0)
    phi, r, P = polar_map(img, cx, cy, 0.35 * r_max * 0.8, 0.85 * r_max, 96, n_phi=len(rim.phi),
                          blur=0.5 * dr if dr > 1 else 0.0)
    # Follow the rim's shape: for each azimuth pick the radii fr * r_rim(phi).
    pos = (fr[None, :] * rr[:, None] - r[0]) / (r[1] - r[0])
    i = np.arange(len(phi))[:, None]
    j = np.clip(pos, 0, len(r) - 1.001)
    j0 = np.floor(j).astype(int)
    t = j - j0
    S = P[i, j0] * (1 - t) + P[i, j0 + 1] * t
    S = S - np.nanmean(S, axis=0, keepdims=True)
    q = np.nanmean(S, axis=1)
    return np.nan_to_num(q - np.nanmean(q))


def find_peaks_circular(d: np.ndarray, prominence: float) -> int:
    """Number of maxima of a periodic sequence standing ``prominence`` above the deeper of the minima
    that separate them from their higher neighbours (the usual topographic prominence)."""
    n = len(d)
    i = np.arange(n)
    is_max = (d >= np.roll(d, 1)) & (d > np.roll(d, -1))
    count = 0
    for j in i[is_max]:
        higher = np.nonzero(d > d[j])[0]
        if higher.size == 0:
            count += 1
            continue
        fwd = (higher - j) % n
        bwd = (j - higher) % n
        a, b = int(fwd.min()), int(bwd.min())
        left = d[(j - np.arange(b + 1)) % n].min()
        right = d[(j + np.arange(a + 1)) % n].min()
        count += d[j] - max(left, right) >= prominence
    return int(count)


def _corner_count(rim: RimFit) -> int | None:
    c = rim.curve
    dense = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    k = np.arange(len(c.coef_cos))
    keep = k >= 2
    d = np.sum((c.coef_cos * keep) * np.cos(np.outer(dense, k)) + (c.coef_sin * keep) * np.sin(np.outer(dense, k)), axis=1)
    span = d.max() - d.min()
    if span < 4 * c.sigma / np.sqrt(max(c.n_eff / (2 * len(k)), 1.0)):
        return None
    return find_peaks_circular(d, 0.3 * span)


def rim_corners(rim: RimFit, noise_px: float) -> RimCorners | None:
    """The corner count of the located rim points (solver.rim_corners.count_rim_corners) in blocks of
    CORNER_BLOCK azimuths; None when fewer than CORNER_POINTS_MIN points are located or the rim is
    censored (at the outer search limit on more than CLIPPED_MIN of azimuths: corners beyond the limit
    are not located, and the 10,242-vertex W = 5 state's Lambert and specular renders, 18-21 % at the
    limit, gave 3 and 9). The few points at the limit of an uncensored rim are kept (a bound from below:
    leaving them out would bridge a corner by a chord, a dip). ``noise_px``: the points' sub-pixel
    location error (half a radial bin), the noise floor of the count."""
    ok = np.isfinite(rim.r_px) & (rim.r_px > 0)
    n = len(rim.phi) // CORNER_BLOCK * CORNER_BLOCK
    if ok.sum() < CORNER_POINTS_MIN or n < CORNER_BLOCKS_MIN * CORNER_BLOCK or rim.clipped_fraction > CLIPPED_MIN:
        return None
    # Blocks of CORNER_BLOCK azimuths: the median radius of the located points at their mean azimuth,
    # kept where at least half the block is located.
    ok = ok[:n].reshape(-1, CORNER_BLOCK)
    r = np.where(ok, rim.r_px[:n].reshape(ok.shape), np.nan)
    phi = np.where(ok, rim.phi[:n].reshape(ok.shape), np.nan)
    keep = ok.sum(axis=1) >= CORNER_BLOCK // 2
    if keep.sum() < CORNER_BLOCKS_MIN:
        return None
    return count_rim_corners(np.nanmean(phi[keep], axis=1), np.nanmedian(r[keep], axis=1), noise_floor=noise_px)


def band_corners(rim: RimFit, noise_px: float) -> RimCorners | None:
    """The corner count of a rim found in the outline band (rim.find_band_rim), in blocks of CORNER_BLOCK
    azimuths as rim_corners, but with the points at the outer limit kept: there the corners run out towards
    the silhouette beyond the search, so each corner is a plateau at the limit, still one maximum of r
    between two sagging sides (a bound from below, as rim_corners keeps the few of an uncensored rim)."""
    n = len(rim.phi) // CORNER_BLOCK * CORNER_BLOCK
    if n < CORNER_BLOCKS_MIN * CORNER_BLOCK or not np.isfinite(rim.r_px[:n]).all():
        return None
    r = np.median(rim.r_px[:n].reshape(-1, CORNER_BLOCK), axis=1)
    phi = rim.phi[:n].reshape(-1, CORNER_BLOCK).mean(axis=1)
    return count_rim_corners(phi, r, noise_floor=noise_px)


def count_folds(img: np.ndarray, cx: float, cy: float, rim: RimFit, ellipse=None, noise_px: float = 0.5) -> FoldCount:
    """W, its sd and confidence, and the corner angles, from a found rim (see module docstring).

    ``ellipse`` (fitting.EllipseFit): the rim is given in a tilted dimple's own frame (tilt.rim_in_frame:
    phi is the frame's angle t), and the streak annulus is read through that ellipse; the angles returned
    are then frame angles t. ``noise_px``: the rim points' location error (rim_corners)."""
    c = rim.curve
    amp2 = c.coef_cos ** 2 + c.coef_sin ** 2
    z2_rim = _chi2(amp2)
    # The look-elsewhere price per harmonic: ln of the number of independent azimuths (N/2 frequencies).
    n_eff = len(rim.phi) / 2.0
    L_rim = _evidence(z2_rim, n_eff)

    q = _streak_profile(img, cx, cy, rim) if ellipse is None else _streak_profile_frame(img, rim, ellipse)
    B = np.abs(np.fft.rfft(q)) ** 2
    K = len(c.coef_cos) - 1
    z2_int = _chi2(B[:K + 1])
    z2_int[:3] = 0.0  # illumination gradients and tilt live in k <= 2
    L_int = _evidence(z2_int, n_eff)

    # A cue that sees nothing (no streaks in this imaging mode) is absent, not evidence against.
    L = L_rim + np.clip(L_int, 0.0, None)
    ws = np.arange(W_MAX + 1)
    ok = np.isfinite(L)
    # W is defined by the rim's corners (Quilliet 2012): a count the rim itself does not support at all
    # (lighting or texture streaks only) is not a fold count.
    L = np.where(L_rim > 0, L, -np.inf)
    ok = np.isfinite(L)
    if not ok.any():
        best_rim = float(np.nanmax(np.where(np.isfinite(L_rim), L_rim, np.nan)))
        by_corners = _by_corners(rim, noise_px, L_rim, q, best_rim, None, None)
        if by_corners is not None:
            return by_corners
        return FoldCount("axisymmetric", None, float("nan"), float(1.0 / (1.0 + np.exp(min(best_rim, 50.0)))), (),
                         best_rim, None, _corner_count(rim), None)
    best = int(ws[ok][np.argmax(L[ok])])
    Lmax = float(L[best])
    okf = np.isfinite(L_rim)
    cue_rim = int(ws[okf][np.argmax(L_rim[okf])]) if np.nanmax(L_rim[okf]) > EVIDENCE_MIN else None
    cue_int = int(ws[okf][np.argmax(L_int[okf])]) if np.nanmax(L_int[okf]) > EVIDENCE_MIN else None
    cue_cor = _corner_count(rim)
    a_w = float(np.hypot(c.coef_cos[best], c.coef_sin[best])) if best < len(c.coef_cos) else 0.0
    if Lmax < EVIDENCE_MIN or a_w < MODULATION_MIN * float(c.coef_cos[0]):
        by_corners = _by_corners(rim, noise_px, L_rim, q, Lmax, cue_rim, cue_int)
        if by_corners is not None:
            return by_corners
        return FoldCount("axisymmetric", None, float("nan"), float(1.0 / (1.0 + np.exp(min(Lmax, 50.0)))), (), Lmax,
                         cue_rim, cue_cor, cue_int)
    logs = np.concatenate([[0.0], L[ok]])
    p = np.exp(logs - logs.max())
    p /= p.sum()
    cand = np.concatenate([[0], ws[ok]])
    pw = p[1:]
    var_p = float(np.sum(pw * (ws[ok] - best) ** 2) + p[0] * best ** 2)
    # Cue disagreement: streak counts near 2W are the known doubling, not a disagreement.
    cues = [cue_rim, cue_cor]
    if cue_int is not None:
        cues.append(cue_int / 2.0 if abs(cue_int - 2 * best) <= 1 and abs(cue_int - best) > 1 else cue_int)
    cues = [x for x in cues if x is not None]
    dev = np.array([x - best for x in cues], float) if cues else np.zeros(0)
    var_c = float(np.mean(dev ** 2)) if dev.size else 0.0
    agree = float(np.mean(np.abs(dev) <= 1)) if dev.size else 1.0
    sd = float(np.sqrt(var_p + var_c))
    conf = float(p[cand == best][0] * agree)
    angles = _corner_angles(rim, best, q)
    return FoldCount("polygonal", best, sd, conf, angles, Lmax, cue_rim, cue_cor, cue_int)


def _by_corners(rim: RimFit, noise_px: float, L_rim: np.ndarray, q: np.ndarray, evidence: float,
                cue_rim, cue_int) -> FoldCount | None:
    """The count where the rim spectrum alone does not make the rim a polygon but its shape does: at
    least FOLDS_MIN visible corners (corners.p_polygonal >= 1/2; module docstring). W is the corner
    counter's most probable count or a neighbour of it, whichever the rim spectrum supports best (a
    rounded corner beside a mislocated point can be split or merged); sd from the count's distribution
    and that choice, confidence p_polygonal times the fraction of cues within one fold. None otherwise."""
    corners = rim_corners(rim, noise_px)
    if corners is None or corners.p_polygonal < 0.5:
        return None
    cand = corners.folds_candidate
    near = [w for w in (cand - 1, cand, cand + 1) if W_MIN <= w <= W_MAX and np.isfinite(L_rim[w])]
    best = max(near, key=lambda w: L_rim[w]) if near else cand
    cues = [x for x in (cue_rim, cue_int / 2.0 if cue_int is not None and abs(cue_int - 2 * best) <= 1 else cue_int)
            if x is not None]
    dev = np.array([x - best for x in cues], float)
    agree = float(np.mean(np.abs(dev) <= 1)) if dev.size else 1.0
    var_c = float(np.mean(dev ** 2)) if dev.size else 0.0
    sd = float(np.sqrt(corners.folds_sd ** 2 + (best - cand) ** 2 + var_c))
    return FoldCount("polygonal", best, sd, corners.p_polygonal * agree, _corner_angles(rim, best, q),
                     evidence, cue_rim, cand, cue_int, by_corners=True)


def _corner_angles(rim: RimFit, w: int, q: np.ndarray) -> tuple:
    """Corner azimuths: phase of the W-th rim harmonic, each refined to the rim's local maximum."""
    c = rim.curve
    if w < len(c.coef_cos) and np.hypot(c.coef_cos[w], c.coef_sin[w]) > 2 * c.se_cos[w]:
        phase = np.arctan2(c.coef_sin[w], c.coef_cos[w]) / w
        k = np.arange(len(c.coef_cos))
        keep = k >= 2
        dense = np.linspace(0, 2 * np.pi, 2880, endpoint=False)
        d = np.sum((c.coef_cos * keep) * np.cos(np.outer(dense, k)) + (c.coef_sin * keep) * np.sin(np.outer(dense, k)), axis=1)
        out = []
        for j in range(w):
            a0 = phase + 2 * np.pi * j / w
            win = np.abs(np.angle(np.exp(1j * (dense - a0)))) <= np.pi / (2 * w)
            out.append(float(dense[win][np.argmax(d[win])]))
        return tuple(sorted(np.mod(out, 2 * np.pi)))
    # Rim nearly round: take the phase of the streak profile's W-th harmonic.
    f = np.fft.rfft(q)
    phase = -np.angle(f[w]) / w
    return tuple(sorted(np.mod(phase + 2 * np.pi * np.arange(w) / w, 2 * np.pi)))


# Crease count without a rim (deep depressions, rim in the outline band): the angular intensity profile of
# the annulus CREASE_BAND (units of R, about the capsule centre) must show W-fold structure with this ln
# Bayes factor (stricter than EVIDENCE_MIN: no rim supports it), for W in W_MIN..CREASE_W_MAX.
CREASE_BAND = (0.4, 0.85)
CREASE_EVIDENCE_MIN = 10.0
CREASE_W_MAX = 15
CREASE_PEAK_RATIO = 2.0


@dataclass(frozen=True)
class CreaseCount:
    folds: int
    folds_sd: float
    confidence: float
    evidence: float
    angles_rad: tuple


def crease_profile(img, cx, cy, R, n_phi: int = 720) -> np.ndarray:
    """Angular profile of the annulus CREASE_BAND x R about (cx, cy), each radius' azimuthal mean removed."""
    lo, hi = CREASE_BAND
    dr = max(1.0, R / 256.0)
    _, _, P = polar_map(img, cx, cy, lo * R, hi * R, max(8, int((hi - lo) * R / dr)), n_phi=n_phi,
                        blur=0.5 * dr if dr > 1 else 0.0)
    P = P - np.nanmean(P, axis=0, keepdims=True)
    q = np.nanmean(P, axis=1)
    return np.nan_to_num(q - np.nanmean(q))


def count_creases(img, cx, cy, R) -> CreaseCount | None:
    """W from the fold creases alone, where no rim was found inside the searched band.

    A fold is a radial crease running in from its s-cone (Quilliet 2012 sec. 4), so a depression whose rim
    lies in the outline band (deep states) still shows W radial streaks across the disc in any imaging
    mode with contrast, where a sphere shows none (its shading varies with azimuth only through the
    lighting, k <= 2). The streak spectrum is scored with the rim's nested-harmonic evidence (W, 2W, 3W);
    None when no W in W_MIN..CREASE_W_MAX reaches CREASE_EVIDENCE_MIN.
    """
    q = crease_profile(img, cx, cy, R)
    B = np.abs(np.fft.rfft(q)) ** 2
    K = min(FOURIER_ORDER_CREASES, len(B) - 1)
    z2 = _chi2(B[:K + 1])
    z2[:3] = 0.0
    L = _evidence(z2, len(q) / 2.0)
    L[CREASE_W_MAX + 1:] = -np.inf
    ok = np.isfinite(L)
    if not ok.any() or np.max(L[ok]) < CREASE_EVIDENCE_MIN:
        return None
    ws = np.arange(len(L))[ok]
    best = int(ws[np.argmax(L[ok])])
    # W narrow creases make a comb: the W-th harmonic is a peak over its neighbours. A smooth, localised
    # shading feature (a specular highlight in the annulus) has a smooth red spectrum that the local floor
    # alone would read as a low W.
    if not B[best] > CREASE_PEAK_RATIO * max(B[best - 1], B[best + 1]):
        return None
    logs = np.concatenate([[0.0], L[ok]])
    p = np.exp(logs - logs.max())
    p /= p.sum()
    sd = float(np.sqrt(np.sum(p[1:] * (ws - best) ** 2) + p[0] * best ** 2))
    f = np.fft.rfft(q)
    phase = -np.angle(f[best]) / best
    angles = tuple(sorted(np.mod(phase + 2 * np.pi * np.arange(best) / best, 2 * np.pi)))
    return CreaseCount(best, sd, float(p[1:][ws == best][0]), float(L[best]), angles)
