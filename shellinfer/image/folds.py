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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import FOLDS_MIN
from .rim import RimFit, polar_map

W_MIN, W_MAX = FOLDS_MIN, 30
N_HARM = 3
EVIDENCE_MIN = 5.0  # ln Bayes factor: "very strong" on the Kass-Raftery scale
# Smallest W-th rim harmonic, relative to the rim radius, read as folding. s-cone rims undulate by
# several per cent (procedural test shapes: >= 2.4 %); a significant but sub-per-cent undulation is
# shading, pixel or mesh texture (a solver bowl on its icosahedral 2,562-vertex mesh: 0.4 %, W = 5).
MODULATION_MIN = 0.01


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


def _chi2(amp2: np.ndarray, half: int = 8) -> np.ndarray:
    """Per-harmonic chi^2 (2 dof) against the local noise floor: the median of |c_j|^2 over
    0 < |j - k| <= half, j >= 2 (peaks are sparse, so the median is the noise; a median of chi^2_2 is
    2 ln 2 times the per-component variance). Correlated noise makes the floor rise towards low k; a
    local floor follows it where a single white-noise level would not."""
    K = len(amp2) - 1
    out = np.zeros(K + 1)
    for k in range(2, K + 1):
        j = np.arange(max(2, k - half), min(K, k + half) + 1)
        j = j[j != k]
        med = np.median(amp2[j]) if j.size else np.inf
        out[k] = 2 * np.log(2) * amp2[k] / max(med, 1e-30)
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


def count_folds(img: np.ndarray, cx: float, cy: float, rim: RimFit) -> FoldCount:
    """W, its sd and confidence, and the corner angles, from a found rim (see module docstring)."""
    c = rim.curve
    amp2 = c.coef_cos ** 2 + c.coef_sin ** 2
    z2_rim = _chi2(amp2)
    # The look-elsewhere price per harmonic: ln of the number of independent azimuths (N/2 frequencies).
    n_eff = len(rim.phi) / 2.0
    L_rim = _evidence(z2_rim, n_eff)

    q = _streak_profile(img, cx, cy, rim)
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
