"""The fold count W as the number of corners of a depression's rim (Quilliet 2012, sec. 4.1: the
s-cones are the corners of the rim where the folds meet it).

One definition for every front end: a closed rim curve, sampled as polar coordinates (azimuth phi,
radius r) about a provisional centre in the plane seen along the dimple axis (meshes: the polar angle
from the axis as r, an azimuthal-equidistant map; images: the rim in pixels, its foreshortening
undone by the caller). Numpy only. Method:

- the curve is re-centred on its least-squares circle (an off-centre axis adds an m = 1 mode that
  moves a corner's radius by more than its excursion), resampled on a uniform azimuth grid by
  periodic linear interpolation, and a strong m = 2 mode (an oval, which hides the corners on its
  flanks) is subtracted, as a harmonic or as an ellipse; a smooth subtraction leaves kinks, the
  corners, in place;
- the sampling noise sigma of r is estimated from the input samples' second differences
  (median absolute deviation: robust to the corners themselves, which are a minority of samples);
- dips narrower than CLOSING_FRACTION of the shortest side are filled (a morphological closing: a
  fold meeting the rim notches the outline at the corner itself);
- the corners are the local maxima of r (a polygon's vertices are its points farthest from the
  centre: r = a / cos(phi - phi_k) on a side), smoothed at a named fraction of the shortest side
  considered (2 pi / FOLDS_MAX); each maximum's topographic prominence p_i (height above the higher of
  the two saddles that separate it from a higher maximum) is its evidence;
- a maximum is a corner with probability Phi((p_i - t) / (sqrt(2) sigma)), t = max(NOISE_FACTOR sigma,
  MIN_PROMINENCE r_mean) (sqrt(2): a prominence is a difference of two noisy radii); the count is the
  sum of these independent Bernoulli variables (a Poisson-binomial distribution), from which come W
  (the most probable count >= FOLDS_MIN) and its sd;
- whether the rim is a polygon at all is a question of shape, not of evidence: a resolved rim can be
  measurably but invisibly non-circular (a 10,242-vertex rim with 0.6-0.8 % modes m = 2, 3, 5 has
  three corners 2-3 % high, 7 sigma, and is round to the eye). The paper's second buckling is where
  "the rim presents convex zones under axial observation" (Quilliet 2012, sec. 4.1): a rim
  r = 1 + a cos(W phi) loses convexity at a (W^2 - 1) = 1, its corners then 2 / (W^2 - 1) above its
  saddles. A corner is *visible* with probability Phi((p_i - t_W) / (sqrt(2) sigma)), t_W = max(t,
  VISIBLE_FRACTION 2 / (W^2 - 1) g_W r_mean) (W: the most probable count; g_W: the smoothing's
  attenuation of mode W), and P(polygonal) = P(>= FOLDS_MIN visible corners). Fewer than three
  corners is not a polygon (one: an off-centre or lopsided rim; two: an oval).

Limits: a regular W-gon's corners stand (1/cos(pi/W) - 1) r out of its sides, 2.2 % at W = 15: a rim
sampled coarser than that (2,562-vertex meshes, edge 0.07 R) cannot show W >= ~12; rounded
corners (sides bowed outward) lower the prominence, never the count, until the rim is a circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Fewest corners that make a polygon (conventions.FOLDS_MIN; the solver does not import shellinfer).
FOLDS_MIN = 3
#: Most corners the counter resolves; sets the smoothing scale and the resampling grid.
FOLDS_MAX = 15
#: Uniform azimuth samples of the resampled rim (>= 12 per side at FOLDS_MAX).
GRID = 192
#: Gaussian smoothing of the resampled rim, as a fraction of the shortest side 2 pi / FOLDS_MAX.
SMOOTH_FRACTION = 0.15
#: Closing window half-width (notches filled), as a fraction of the shortest side 2 pi / FOLDS_MAX.
CLOSING_FRACTION = 0.1
#: A corner's prominence must exceed this many noise sd ...
NOISE_FACTOR = 3.0
#: ... and this fraction of the mean rim radius (a 1 % sine amplitude, the image module's floor, is a
#: 2 % peak-to-saddle height; a regular 15-gon's corners stand 2.2 % out, ~1 % after smoothing).
MIN_PROMINENCE = 0.005
#: A polygon is seen when its corners stand VISIBLE_FRACTION of the convexity limit 2 / (W^2 - 1) above
#: its saddles (module docstring). Measured by eye on the 10,242-vertex deflation at fvk 9330, nu 0.3
#: (docs/observe.md): round at dV/V 0.255 (corners 3.7, 3.0, 2.4 % high; mode 5 at 1.1 %), a rounded
#: pentagon at 0.275 (4.8, 4.4, 3.9, 2.2 %; mode 5 at 1.7 %, a (W^2 - 1) = 0.42), clear at 0.295 (0.71).
#: 0.25 puts 0.275 on the polygonal side; a regular 15-gon's 2.2 % corners stay 6x above it.
VISIBLE_FRACTION = 0.25
#: The m = 2 (oval) mode is removed only above this amplitude over the mean radius: a lopsided rim,
#: one bulge of 10 % over 0.3 rad, has an m = 2 amplitude of ~1 %, whose removal would raise two flank
#: maxima of its own; a rim seen 45 deg off its axis has 17 %.
OVAL_MIN = 0.03


@dataclass(frozen=True)
class RimCorners:
    """Corners of a closed rim curve (:func:`count_rim_corners`). Lengths over the mean rim radius."""

    folds: int                  # W: the most probable count >= FOLDS_MIN, 0 when P(polygonal) < 1/2
    folds_candidate: int        # the most probable count >= FOLDS_MIN whatever P(polygonal)
    folds_sd: float             # sd of the count given count >= FOLDS_MIN
    p_polygonal: float          # P(>= FOLDS_MIN visible corners): the rim is a polygon
    count_probabilities: tuple  # P(count = k), k = 0, 1, ..., number of maxima
    corner_azimuths: tuple      # azimuths (rad, about the re-centred curve) of maxima with P > 1/2
    corner_probabilities: tuple  # P(corner) of every maximum, in azimuth order
    prominences: tuple          # prominence of every maximum, over the mean radius
    noise: float                # sampling noise sd of the radius, over the mean radius
    threshold: float            # prominence a corner must exceed, over the mean radius
    visible_threshold: float    # prominence a corner must exceed to make a polygon, over the mean radius
    mean_radius: float          # in the input's units
    centre_shift: tuple         # (dx, dy) of the fitted centre from the input's origin, input units


def _normal_cdf(u: np.ndarray) -> np.ndarray:
    """Phi(u) through the error function (numpy has none: Abramowitz-Stegun 7.1.26, |error| < 1.5e-7)."""
    s = np.sign(u)
    a = np.abs(u) / np.sqrt(2.0)
    t = 1.0 / (1.0 + 0.3275911 * a)
    poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))))
    return 0.5 * (1.0 + s * (1.0 - poly * np.exp(-a * a)))


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Centre of the algebraic least-squares circle (Kasa): x^2 + y^2 = 2 a x + 2 b y + c."""
    A = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(A, x**2 + y**2, rcond=None)
    return float(sol[0]), float(sol[1])


def _without_m2(v: np.ndarray) -> np.ndarray:
    f = np.fft.rfft(v)
    f2 = np.zeros_like(f)
    f2[2] = f[2]
    return v - np.fft.irfft(f2, n=len(v))


def _remove_oval(r: np.ndarray) -> np.ndarray:
    """Uniformly sampled r without its oval when the m = 2 mode exceeds OVAL_MIN of the mean (a
    regular W-gon, W >= 3, has none). Two forms of an oval, whichever leaves the smaller variance:
    r = r0 + a cos 2 phi (the mode subtracted from r) or an ellipse, r^-2 = A + B cos 2 phi (the mode
    subtracted from r^-2: the ellipse becomes a circle exactly); either leaves the other's shape a
    second-order m = 4 residue. Corners, kinks of the curve, survive both smooth subtractions."""
    f = np.fft.rfft(r)
    if np.abs(f[2]) <= OVAL_MIN * abs(f[0]) / 2:
        return r
    harmonic = _without_m2(r)
    inv = _without_m2(r**-2.0)
    if not (inv > 0).all():
        return harmonic
    ellipse = inv**-0.5
    ellipse *= harmonic.mean() / ellipse.mean()
    return harmonic if harmonic.var() <= ellipse.var() else ellipse


def _periodic_resample(phi: np.ndarray, r: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    grid = np.arange(n) * (2 * np.pi / n) - np.pi
    order = np.argsort(phi)
    return grid, np.interp(grid, phi[order], r[order], period=2 * np.pi)


def _smooth(r: np.ndarray, width: float) -> np.ndarray:
    """Periodic Gaussian smoothing of uniformly sampled values, width in samples (via the FFT)."""
    m = np.fft.rfftfreq(len(r)) * 2 * np.pi
    return np.fft.irfft(np.fft.rfft(r) * np.exp(-0.5 * (m * width) ** 2), n=len(r))


def _closing(r: np.ndarray, half: int) -> np.ndarray:
    """Morphological closing of a periodic sequence (running max, then running min, over 2 half + 1
    samples): fills dips narrower than the window and leaves wider features. A fold meeting the rim
    notches the outline at the very corner it makes (the fold's ridge cuts into the depression's
    edge), which would split that corner's maximum in two."""
    if half < 1:
        return r
    shifts = range(-half, half + 1)
    dil = np.max([np.roll(r, k) for k in shifts], axis=0)
    return np.min([np.roll(dil, k) for k in shifts], axis=0)


def _noise_sd(phi: np.ndarray, r: np.ndarray) -> float:
    """Noise sd of r from second differences of the samples in azimuth order (var(d2) = 6 sigma^2)."""
    order = np.argsort(phi)
    rr = r[order]
    d2 = np.roll(rr, -1) - 2 * rr + np.roll(rr, 1)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def _lowest_before_higher(path: np.ndarray, height: float) -> float:
    higher = path > height
    end = int(np.argmax(higher)) if higher.any() else len(path) - 1
    return float(path[:end + 1].min())


def _periodic_maxima_prominence(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the strict local maxima of a periodic sequence and their topographic prominences."""
    n = len(r)
    start = int(np.argmax(r))
    s = np.roll(r, -start)  # the global maximum first: no path to a higher peak wraps past it
    is_max = (s > np.roll(s, 1)) & (s >= np.roll(s, -1))
    is_max[0] = True  # a plateau's first sample, or a constant sequence's only maximum
    peaks = np.nonzero(is_max)[0]
    ext = np.concatenate([s, s[:1]])
    prom = np.empty(len(peaks))
    for k, i in enumerate(peaks):
        if i == 0:
            prom[k] = s[0] - s.min()
            continue
        # Lowest point on the way to the first strictly higher sample on each side; without one
        # (a tie with the global maximum) the way runs to the global maximum itself.
        saddle = max(_lowest_before_higher(ext[:i + 1][::-1], s[i]), _lowest_before_higher(ext[i:], s[i]))
        prom[k] = s[i] - saddle
    return (peaks + start) % n, prom


def _visible_prominence(folds: int) -> float:
    """VISIBLE_FRACTION of the convexity limit of a W-fold rim, 2 / (W^2 - 1) (r = 1 + a cos(W phi) is
    convex for a (W^2 - 1) < 1; its peak-to-saddle height is 2 a), times the attenuation of mode W by
    the Gaussian smoothing the prominences are measured after (over the mean radius)."""
    width = SMOOTH_FRACTION * 2 * np.pi / FOLDS_MAX  # rad
    return VISIBLE_FRACTION * 2.0 / (folds**2 - 1) * float(np.exp(-0.5 * (folds * width) ** 2))


def _poisson_binomial(p: np.ndarray) -> np.ndarray:
    """P(sum of independent Bernoulli(p_i) = k), k = 0..len(p)."""
    dist = np.array([1.0])
    for pi in p:
        dist = np.concatenate([dist * (1 - pi), [0.0]]) + np.concatenate([[0.0], dist * pi])
    return dist


def count_rim_corners(phi: np.ndarray, r: np.ndarray, *, noise_floor: float = 0.0,
                      remove_oval: bool = True) -> RimCorners:
    """Corners of the closed rim curve sampled at azimuths ``phi`` (rad) and radii ``r`` (> 0) about a
    provisional centre; samples in any order, at least 8 distinct azimuths. ``noise_floor``: the
    smallest noise sd of r the front end knows its rim to have (in r's units: a mesh's level-set
    interpolation error, an image's sub-pixel edge error), used when the samples' own estimate is
    smaller (neighbouring samples taken from the same mesh edge are correlated and hide it).
    ``remove_oval``: first subtract the curve's oval (m = 2 mode) where it exceeds OVAL_MIN of the
    mean radius: a rim drawn out into an oval (by a foreshortening, or a deep state flattened into a
    lemon) otherwise hides the corners on its flanks, which are then no local maxima of r; an oval
    alone becomes a circle (no corners, as it should). See the module docstring."""
    phi = np.asarray(phi, dtype=float)
    r = np.asarray(r, dtype=float)
    if phi.shape != r.shape or phi.ndim != 1 or len(phi) < 8:
        raise ValueError("the rim needs at least 8 samples (phi, r) of the same length")
    if not (np.isfinite(phi).all() and np.isfinite(r).all() and (r > 0).all()):
        raise ValueError("rim samples must be finite, with positive radii")
    x, y = r * np.cos(phi), r * np.sin(phi)
    cx, cy = _fit_circle(x, y)
    x, y = x - cx, y - cy
    phi_c, r_c = np.arctan2(y, x), np.hypot(x, y)
    r_mean = float(r_c.mean())
    sigma = max(_noise_sd(phi_c, r_c), float(noise_floor))
    grid, rg = _periodic_resample(phi_c, r_c, GRID)
    if remove_oval:
        rg = _remove_oval(rg)
    rs = _smooth(_closing(rg, int(round(CLOSING_FRACTION * GRID / FOLDS_MAX))), SMOOTH_FRACTION * GRID / FOLDS_MAX)
    idx, prom = _periodic_maxima_prominence(rs)
    order = np.argsort(grid[idx])
    idx, prom = idx[order], prom[order]
    threshold = max(NOISE_FACTOR * sigma, MIN_PROMINENCE * r_mean)
    p = _normal_cdf((prom - threshold) / (np.sqrt(2.0) * sigma + 1e-12 * r_mean))
    dist = _poisson_binomial(p)
    k = np.arange(len(dist))
    poly = k >= FOLDS_MIN
    if poly.any() and dist[poly].sum() > 0:
        cond = dist[poly] / dist[poly].sum()
        candidate = int(k[poly][np.argmax(cond)])
        mean = float((k[poly] * cond).sum())
        sd = float(np.sqrt(max(((k[poly] - mean) ** 2 * cond).sum(), 0.0)))
    else:
        candidate, sd = 0, 0.0
    visible = max(threshold, _visible_prominence(candidate) * r_mean) if candidate else threshold
    q = _normal_cdf((prom - visible) / (np.sqrt(2.0) * sigma + 1e-12 * r_mean))
    p_poly = float(_poisson_binomial(q)[FOLDS_MIN:].sum())
    return RimCorners(
        folds=candidate if p_poly >= 0.5 else 0, folds_candidate=candidate, folds_sd=sd, p_polygonal=p_poly,
        count_probabilities=tuple(float(v) for v in dist), corner_azimuths=tuple(float(v) for v in grid[idx][p > 0.5]),
        corner_probabilities=tuple(float(v) for v in p), prominences=tuple(float(v) for v in prom / r_mean),
        noise=sigma / r_mean, threshold=threshold / r_mean, visible_threshold=visible / r_mean, mean_radius=r_mean,
        centre_shift=(cx, cy))
