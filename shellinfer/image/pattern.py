"""The W-fold pattern of a depression across the disc, band by band: W without a traced rim.

A polygonal depression shows W-fold structure in azimuth wherever it lies: the rim's corners (the rim
line moves in and out of a thin annulus W times a turn) and the W folds that run in from the s-cones
(Quilliet 2012 sec. 4), in every imaging mode with contrast. A sphere face-on shows azimuthal structure
only through the light (k <= 2, plus the tails of a terminator) and a round or tilted round rim only
through its offset (k = 1, 2 and a square wave's odd tail).

The disc is cut into thin annuli (``BAND_WIDTH_R``); in each the angular profile (each radius' azimuthal
mean removed, then averaged over the annulus' radii) gives a power spectrum B_k. Averaging over one wide
annulus (the former crease cue) loses the pattern wherever it is not the same at every radius: the rim
line's in-and-out motion cancels across the line, the folds of a tilted dimple converge off the capsule
centre, and a fold's two flanks alternate in sign. Per annulus, W is scored with the rim cue's nested
harmonic evidence (folds._evidence: W, 2W, 3W against a local floor, BIC price per harmonic) when the
W-th harmonic *stands out* of its spectrum:

- above its neighbours at W +- 1 and W +- 2 by ``PEAK_RATIO``: a comb, not a smooth (red) spectrum, and
  not one lobe of the sinc-like spectrum of a pattern with jumps (a terminator, a cast shadow);
  and above the 1/k^2 tail of the first harmonic, B_1 / W^2, which is what a pattern with jumps in
  azimuth (a half-lit disc, an off-centre ring crossing the annulus: a square wave) puts at W (the
  first harmonic itself, the light's and the tilt's, is never a neighbour);
- for even W, above the harmonics halfway between its multiples (W/2, 3W/2, ... up to
  ``INTERLEAVE_K_MAX``): a clamped cosine (Lambert light with a terminator) fills every even harmonic;
- or, under oblique light, as the pair of side bands W - 1 and W + 1 of a W-faceted dimple whose facets
  are lit by cos(phi - phi_light) (a staircase of a cosine: the power sits at W +- 1, the W-th is a
  dip), each standing out of its two outer neighbours (W >= 5);
- for W > W_MAX / 2 its 2W harmonic may stand in (the two flanks of each fold make 2W streaks, and 2W is
  no candidate of its own).

The evidence for W is the sum over annuli of the positive per-annulus evidence; a count needs
``EVIDENCE_MIN`` in total from at least ``BANDS_MIN`` annuli (a single annulus' comb is too easily a
fluke of one feature). The annuli that carry W bound where the pattern lies: the rim is at or just
outside the outermost (the folds end at the corners).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import FOLDS_MIN
from .folds import _chi2, _evidence
from .rim import OUTLINE_MARGIN, RIM_SEARCH_LO, polar_map, radial_bin

PATTERN_HI = 1.0 - OUTLINE_MARGIN  # outer end of the annuli, units of R: the rim search's limit at most
W_MAX = 15  # largest W scored (procedural and solver shells: 3-15)
HARMONICS_MAX = 48  # harmonics of each annulus' profile scored (3 W for W = 15 is 45)
BAND_WIDTH_R = 0.05  # annulus width, units of R ...
BAND_WIDTH_PX_MIN = 2.5  # ... and at least this many pixels (a capsule of 50 px: 0.05 R is 2.5 px)
SAMPLES_PER_BAND = 6  # radial samples averaged per annulus, at least (the rim map's bin where finer)
PEAK_RATIO = 2.0  # the W-th harmonic's power over each neighbour's (and over the 1/k^2 tail)
INTERLEAVE_K_MAX = 10  # halfway harmonics checked for even W: a clamped cosine's tail is k^-4 beyond
EVIDENCE_MIN = 10.0  # ln Bayes factor summed over annuli (the former crease cue's threshold)
BANDS_MIN = 2  # annuli that must carry W
LIGHT_K_MAX = 2  # harmonics of the light and of a tilt, not scored
N_PHI = 720
SIDE_BANDS_W_MIN = 5  # smallest W read from the side bands W +- 1


@dataclass(frozen=True)
class PatternCount:
    """W from the fold pattern: the count, its sd, a confidence (p(W)), the summed evidence, the annuli
    that carry it (inner and outer edge and the annulus width, units of R, and how many), and the fold
    angles (the phase of the W-th harmonic in the annulus that carries W most)."""

    folds: int
    folds_sd: float
    confidence: float
    evidence: float
    inner_r: float
    outer_r: float
    band_width: float
    bands: int
    angles_rad: tuple


def band_edges(R: float, lo: float = RIM_SEARCH_LO, hi: float = PATTERN_HI) -> np.ndarray:
    """Annulus edges (units of R) from ``lo`` to ``hi``: BAND_WIDTH_R wide, at least BAND_WIDTH_PX_MIN px."""
    width = max(BAND_WIDTH_R, BAND_WIDTH_PX_MIN / R)
    n = max(1, int(np.floor((hi - lo) / width + 1e-9)))
    return lo + width * np.arange(n + 1)


def band_spectra(img, cx, cy, R, edges) -> tuple[np.ndarray, np.ndarray]:
    """Per annulus (rows): the complex spectrum of its angular profile (harmonics 0..N_PHI/2), and a
    mask of the annuli seen on the whole turn (the others are not scored: a gap where the frame cuts the
    disc is a jump in azimuth, whose spectrum no comb test needs to face)."""
    # Radial step: the rim map's bin, or a sixth of an annulus where that is coarser (each annulus' profile is
    # a mean over its radii; SAMPLES_PER_BAND of them, anti-aliased by the blur, carry its pattern).
    dr = max(radial_bin(R), (edges[1] - edges[0]) * R / SAMPLES_PER_BAND)
    n_r = max(8, int(np.ceil((edges[-1] - edges[0]) * R / dr)) + 1)
    _, r, P = polar_map(img, cx, cy, edges[0] * R, edges[-1] * R, n_r, n_phi=N_PHI, blur=0.5 * dr if dr > 1 else 0.0)
    out, ok = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        S = P[:, (r >= a * R) & (r < b * R)]
        seen = np.all(np.isfinite(S), axis=1) if S.size else np.zeros(N_PHI, bool)
        ok.append(S.shape[1] > 0 and bool(seen.all()))
        if not ok[-1]:
            out.append(np.zeros(N_PHI // 2 + 1, complex))
            continue
        S = S - S.mean(axis=0, keepdims=True)  # every sample finite: the whole turn is seen
        q = S.mean(axis=1)
        out.append(np.fft.rfft(q - q.mean()))
    return np.array(out), np.array(ok)


def _beats(B: np.ndarray, w: int, others, tail: bool = True) -> bool:
    """B_w above PEAK_RATIO times each of ``others`` (harmonics > 1; the first is the light's and the
    tilt's) and, with ``tail``, above the first harmonic's 1/k^2 tail at w, B_1 / w^2."""
    ref = [B[j] for j in others if 1 < j < len(B)] + ([B[1] / w ** 2] if tail else [])
    return all(B[w] > PEAK_RATIO * x for x in ref)


def stands_out(B: np.ndarray, w: int) -> bool:
    """The W-th harmonic is a comb tooth: above W +- 1, W +- 2 and, for even W, the halfway harmonics."""
    if not _beats(B, w, (w - 2, w - 1, w + 1, w + 2)):
        return False
    halfway = [j for j in range(w // 2, INTERLEAVE_K_MAX + 1, w) if w % 2 == 0 and j > LIGHT_K_MAX]
    return all(B[w] > PEAK_RATIO * B[j] for j in halfway)


def side_bands(B: np.ndarray, w: int) -> bool:
    """W - 1 and W + 1 both teeth over their two outer neighbours, W itself PEAK_RATIO below both: the
    staircase-of-a-cosine spectrum of W facets under oblique light, B_{W+-1} ~ B_1 / (W +- 1)^2, so on
    the first harmonic's 1/k^2 tail (no tail test; a square wave, also on it, fails at its outer
    neighbour W - 3). W >= SIDE_BANDS_W_MIN, so that neither side band is a harmonic of the light."""
    lo, hi = w - 1, w + 1
    if w < SIDE_BANDS_W_MIN or hi + 2 >= len(B):
        return False
    return (PEAK_RATIO * B[w] < min(B[lo], B[hi]) and _beats(B, lo, (lo - 1, lo - 2), tail=False)
            and _beats(B, hi, (hi + 1, hi + 2), tail=False))


def band_evidence(F: np.ndarray) -> np.ndarray:
    """One annulus' spectrum F (complex, harmonics 0..): L(W) for W = 0..W_MAX, the nested evidence where
    the W-th harmonic stands out (or, for W > W_MAX / 2, the 2W-th: the two flanks of each fold make 2W
    streaks, and 2W is no candidate of its own), the side-band pair's where that fits, else at most 0."""
    B = np.abs(F) ** 2
    z2 = _chi2(B[:HARMONICS_MAX + 1])
    z2[:LIGHT_K_MAX + 1] = 0.0
    pen = np.log(N_PHI / 2.0)
    L_nested = _evidence(z2, N_PHI / 2.0)
    L = np.full(W_MAX + 1, -np.inf)
    for w in range(FOLDS_MIN, W_MAX + 1):
        tooth = stands_out(B, w) or (2 * w > W_MAX and 2 * w + 2 <= HARMONICS_MAX and stands_out(B, 2 * w))
        fund = L_nested[w] if tooth else -np.inf
        side = (z2[w - 1] + z2[w + 1]) / 2.0 - 2 * pen if side_bands(B, w) else -np.inf
        L[w] = max(fund, side, min(L_nested[w], 0.0))
    return L


def count_pattern(img, cx, cy, R, lo: float = RIM_SEARCH_LO, hi: float = PATTERN_HI) -> PatternCount | None:
    """W from the fold pattern in the annuli between ``lo`` R and ``hi`` R about (cx, cy) (module
    docstring); None when no W reaches EVIDENCE_MIN over BANDS_MIN annuli or the disc is cut."""
    edges = band_edges(R, lo, hi)
    if len(edges) - 1 < BANDS_MIN or edges[-1] > hi + 1e-9:
        return None
    F, seen = band_spectra(img, cx, cy, R, edges)
    if seen.sum() < BANDS_MIN:
        return None
    Ls = np.array([band_evidence(f) if s else np.full(W_MAX + 1, -np.inf) for f, s in zip(F, seen)])
    carry = Ls > 0
    total = np.where(carry, Ls, 0.0).sum(axis=0)
    total[:FOLDS_MIN] = -np.inf
    nb = carry.sum(axis=0)
    ok = (total >= EVIDENCE_MIN) & (nb >= BANDS_MIN)
    if not ok.any():
        return None
    ws = np.arange(W_MAX + 1)
    best = int(ws[ok][np.argmax(total[ok])])
    # p(W) over the candidates carried by enough annuli, "no pattern" at 0 (as folds.count_creases did).
    logs = np.concatenate([[0.0], total[ok]])
    p = np.exp(logs - logs.max())
    p /= p.sum()
    sd = float(np.sqrt(np.sum(p[1:] * (ws[ok] - best) ** 2) + p[0] * best ** 2))
    rows = np.nonzero(carry[:, best])[0]
    top = rows[np.argmax(Ls[rows, best])]
    phase = -np.angle(F[top, best]) / best
    angles = tuple(sorted(np.mod(phase + 2 * np.pi * np.arange(best) / best, 2 * np.pi).tolist()))
    return PatternCount(best, sd, float(p[1:][ws[ok] == best][0]), float(total[best]), float(edges[rows[0]]),
                        float(edges[rows[-1] + 1]), float(edges[1] - edges[0]), int(len(rows)), angles)
