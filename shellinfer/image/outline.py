"""Find capsules in a grey image and fit their outlines.

A capsule's silhouette is a closed, near-circular edge. Its polarity depends on the imaging mode (a bright
shell on a dark field, dark steep edges in bright field, a bright membrane in fluorescence) and, under
reflected light, only part of it shows (the lit side; the shadowed side can match the background). So the
detector is built on edge geometry, not on one mode's intensity statistics:

1. Work on a copy reduced to <= 800 px on its long side (INTER_AREA: averaging, no aliasing).
2. Edges: Canny on the Gaussian-smoothed copy, thresholds in units of the gradient noise (so a faint
   capsule next to a bright one is kept), with the unit gradient direction at each edge pixel.
3. Circle votes (gradient Hough): each edge pixel votes for centres at distance r along +-its gradient
   (either polarity), for every radius, weighted so that a full circle scores the same at any radius.
   Votes are kept per octave of radius, on a grid and blur that grow with the octave (direction errors
   displace a vote in proportion to r). Local maxima are centre proposals; a partial arc (border cut,
   shadowed side) still votes for its centre.
4. Radial support about each proposal: for each radius and each polarity (intensity rising or falling
   outwards) the fraction of the visible azimuths that carry an edge pixel whose gradient is radial. The
   outline is the outermost concentric edge with enough support above its local level; inner ones are
   the depression's rim or the shell's own shading. A ring of opposite-polarity edges just inside it is a
   halo (see `_halo_inner_edge`) when the interior lies on the other side of the background than the ring.
5. Proposals that describe the same capsule, or whose centre lies inside a better-supported capsule, are
   merged away.
6. Outline at full resolution: radial intensity profiles from the candidate's centre; on each ray the
   strongest edge of the outline's polarity near the candidate radius (sub-pixel by parabola) is the
   silhouette; a robust geometric circle fit gives centre and radius with uncertainties from the residuals.
   Rays without such an edge (the shadowed side under reflected light, neighbours, the frame) are left out.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from .fitting import CircleFit, fit_circle, outline_modulation
from .outline_region import ray_profiles, refine_outermost, region_candidates

log = logging.getLogger(__name__)

WORK_SIDE = 800
EDGE_SIGMA = 1.2  # Gaussian smoothing before the gradient, working px
CANNY_HI, CANNY_LO = 5.0, 2.5  # hysteresis thresholds in gradient-noise sigmas ...
# ... and at least these fractions of the strong edges' gradient (99th percentile of the pixels above
# CANNY_HI sigmas): smooth shading on a large shell (and its 8-bit contour steps) is many noise sigmas
# but a small fraction of a silhouette's step.
EDGE_REL_HI, EDGE_REL_LO = 0.12, 0.06
NOISE_STRIDE = 2  # the noise model is fitted on every 2nd pixel in each direction
MAX_EDGE_PIXELS = 40000  # strongest edge pixels kept for voting (cost bound on textured fields)
OCTAVE_BASE = 6.0  # smallest proposal radius, working px; octave j covers [6, 12) * 2^j
VOTES_PER_RADIUS = 8  # an arc of radius r votes with about this many pixels per radian at most
PROPOSALS_PER_OCTAVE = 6
ALIGN_MIN = 0.85  # |cos| between the gradient and the radial direction for an edge pixel to support a circle
N_AZ = 72  # azimuth bins of the radial support (5 degrees)
RADIUS_BIN = 0.01  # relative width of the radial support's radius bins (final pass) ...
COARSE_BIN = 0.04  # ... and in the first pass about a proposal (its centre is a vote cell off: ~4 % of r)
SUPPORT_MIN = 0.25  # fraction of the visible azimuths an outline must cover (half the lit side of a limb)
SUPPORT_EXCESS_MIN = 0.2  # ... above the support level of nearby radii (random texture)
SUPPORT_ABS_MIN = 0.12  # ... and this fraction of the full circle (a neighbour's arc in a border-cut view)
VISIBLE_MIN = 0.3  # fraction of the outline inside the frame for a candidate to be kept
HALO_GAP = 0.75  # a halo's inner edge lies within [HALO_GAP, 1) x the outermost edge's radius
HALO_INTERIOR_MIN = 0.2  # |interior - background| >= this fraction of |ring - background| for a halo
CONCENTRIC = 0.1  # centre distance / smaller radius below which two candidates share a centre
OUTER_SUPPORT_REL = 0.35
OVERLAP_MAX = 0.25
EDGE_ROUNDER = 0.5  # an edge candidate replaces the region cue's only when its outline's rms / r is below this x
RAY_WINDOW = 0.06  # per-ray search for the silhouette within (1 +- RAY_WINDOW) x the candidate radius
RAY_OUTER_FRAC = 1.0  # on a ray, the outermost edge maximum at least this fraction of its strongest
REFIT_STRENGTH_MIN = 0.4  # edge pixels for the centre refit: at least this x the 75th percentile of strength
RAY_EDGE_MIN = 0.5  # a ray's edge must reach this fraction of the typical (median) silhouette edge
RAY_NOISE_MIN = 4.0  # ... and this many sigmas of the radial-derivative noise


@dataclass(frozen=True)
class Candidate:
    """A capsule candidate found at working scale, reported in full-resolution pixels.

    polarity: +1 when the intensity rises outwards across the outline (dark capsule or dark edge on a
    brighter field), -1 when it falls, 0 unknown. support: fraction of the visible azimuths carrying
    the outline edge at working scale.
    """

    x: float
    y: float
    r: float
    label: int
    touches_border: bool
    polarity: int = 0
    support: float = float("nan")
    halo: bool = False  # the outline is the inner edge of a halo ring (edge cue, see _halo_inner_edge)


@dataclass(frozen=True)
class EdgeMap:
    """Edge pixels of the working copy: positions, unit gradient (pointing to brighter), noise level."""

    x: np.ndarray
    y: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    strength: np.ndarray  # gradient magnitude in noise units
    shape: tuple
    noise: float  # gradient noise sigma per component (intensity per working px)


def working_copy(img: np.ndarray, max_side: int = WORK_SIDE):
    """(reduced image, scale) with scale = reduced / full size (<= 1)."""
    import cv2

    s = min(1.0, max_side / max(img.shape))
    if s >= 1.0:
        return img.astype(np.float32, copy=False), 1.0
    w, h = max(16, round(img.shape[1] * s)), max(16, round(img.shape[0] * s))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA), w / img.shape[1]


def noise_level(work: np.ndarray, sm: np.ndarray) -> np.ndarray:
    """Pixel noise sigma as a function of intensity, evaluated at every pixel of ``sm``.

    Photon noise grows with the signal (a bright shell on a dark field is noisier than the field), so
    one global level would turn the shell's noise into edges. Model sigma^2 = a + b I (Poisson-Gaussian),
    fitted by count-weighted least squares to the robust scatter of the high-pass residual in 16
    intensity bins (bins made mostly of edge pixels are rare and weigh little).
    """
    import cv2

    # The model's statistics from every NOISE_STRIDE-th pixel in each direction (its 16 bins' scatter
    # needs far fewer pixels than the working copy holds; it is evaluated at every pixel below).
    res = (work - cv2.GaussianBlur(work, (0, 0), 1.0))[::NOISE_STRIDE, ::NOISE_STRIDE].ravel()
    v = sm[::NOISE_STRIDE, ::NOISE_STRIDE].ravel()
    lo, hi = np.percentile(v, [0.5, 99.5])
    edges = np.linspace(lo, hi + 1e-9, 17)
    b = np.clip(np.digitize(v, edges) - 1, 0, 15)
    order = np.argsort(b.astype(np.uint8), kind="stable")  # 16 keys: a radix sort, same order
    counts = np.bincount(b, minlength=16)
    starts = np.concatenate([[0], np.cumsum(counts)])
    xs, ys, ws = [], [], []
    for k in range(16):
        if counts[k] >= 200:
            r = res[order[starts[k]:starts[k + 1]]]
            xs.append(0.5 * (edges[k] + edges[k + 1]))
            ys.append((1.4826 * np.median(np.abs(r - np.median(r)))) ** 2)
            ws.append(counts[k])
    floor = (1e-4 * float(hi - lo)) ** 2 + 1e-24
    if len(xs) < 2:
        return np.full(sm.shape, np.sqrt(max(ys[0] if ys else 0.0, floor)), np.float32)
    A = np.column_stack([np.ones(len(xs)), xs]) * np.sqrt(ws)[:, None]
    (a, slope), *_ = np.linalg.lstsq(A, np.array(ys) * np.sqrt(ws), rcond=None)
    var = np.clip(a + slope * np.clip(sm, lo, hi), max(floor, 0.25 * min(ys)), None)
    return np.sqrt(var).astype(np.float32)


def edge_map(work: np.ndarray) -> EdgeMap:
    """Canny edges with thresholds in units of the local gradient noise (either polarity, any contrast)."""
    import cv2

    sm = cv2.GaussianBlur(work.astype(np.float32), (0, 0), EDGE_SIGMA)
    gx = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    mag = np.hypot(gx, gy)
    # Gradient in units of the local pixel noise, then of its own typical noise level (Rayleigh median =
    # 1.177 sigma: most pixels are background or smooth shading).
    sig = noise_level(work, sm)
    gx, gy = gx / sig, gy / sig
    z = mag / sig
    noise = max(float(np.median(z)) / 1.177, 1e-12)
    # Canny on int16 derivatives scaled so that one noise sigma is 64 units.
    k = 64.0 / noise
    dx = np.clip(gx * k, -32767, 32767).astype(np.int16)
    dy = np.clip(gy * k, -32767, 32767).astype(np.int16)
    strong = z[z > CANNY_HI * noise]
    q = float(np.percentile(strong, 99)) / noise if strong.size else 0.0
    hi, lo = max(CANNY_HI, EDGE_REL_HI * q), max(CANNY_LO, EDGE_REL_LO * q)
    edges = cv2.Canny(dx, dy, lo * 64.0, hi * 64.0, L2gradient=True)
    ys, xs = np.nonzero(edges)
    m = z[ys, xs]
    if len(xs) > MAX_EDGE_PIXELS:
        keep = np.argsort(m)[-MAX_EDGE_PIXELS:]
        ys, xs, m = ys[keep], xs[keep], m[keep]
    ux, uy = gx[ys, xs] / m, gy[ys, xs] / m
    return EdgeMap(xs.astype(np.float32), ys.astype(np.float32), ux, uy, m / noise, work.shape, noise)


def _octave_votes(e: EdgeMap, j: int):
    """Centre votes of radii in octave j on a grid of 2^(j-2) px (>= 1), blurred; (accumulator, cell size)."""
    import cv2

    H, W = e.shape
    cell = 2 ** max(j - 2, 0)
    gh, gw = H // cell + 1, W // cell + 1
    n = len(e.x)
    r_lo = OCTAVE_BASE * 2 ** j
    idx, wts = [], []
    for r in np.arange(r_lo, 2 * r_lo, cell):
        # An arc of radius r needs only ~VOTES_PER_RADIUS pixels per radian to vote its centre: subsample
        # and reweight (m / r per vote: a full circle then weighs 2 pi at any r).
        m = max(1, int(r // VOTES_PER_RADIUS))
        sel = slice(int(r) % m, n, m)
        for sign in (1.0, -1.0):
            cx = (e.x[sel] + sign * r * e.ux[sel]) / cell
            cy = (e.y[sel] + sign * r * e.uy[sel]) / cell
            ok = (cx >= 0) & (cy >= 0) & (cx < gw) & (cy < gh)
            idx.append(cy[ok].astype(np.int64) * gw + cx[ok].astype(np.int64))
            wts.append(np.full(idx[-1].size, m / r))
    acc = np.bincount(np.concatenate(idx), np.concatenate(wts), minlength=gh * gw)
    acc = acc.reshape(gh, gw).astype(np.float32)
    return cv2.GaussianBlur(acc, (0, 0), 1.5), cell


def centre_proposals(e: EdgeMap, r_min: float, r_max: float):
    """Local maxima of the per-octave vote maps: [(x, y, r_lo)] in working px (r_lo: the octave's lower
    radius), best first within each octave, smallest octave first."""
    import cv2

    out = []
    j = 0
    while OCTAVE_BASE * 2 ** j < r_max:
        if OCTAVE_BASE * 2 ** (j + 1) > r_min:
            acc, cell = _octave_votes(e, j)
            peaks = (acc >= cv2.dilate(acc, np.ones((5, 5), np.uint8))) & (acc > 0.05 * acc.max() + 1e-9)
            ys, xs = np.nonzero(peaks)
            order = np.argsort(acc[ys, xs])[::-1][:PROPOSALS_PER_OCTAVE]
            for i in order:
                out.append(((xs[i] + 0.5) * cell - 0.5, (ys[i] + 0.5) * cell - 0.5, OCTAVE_BASE * 2 ** j))
        j += 1
    return out


@dataclass(frozen=True)
class RadialSupport:
    """Support of concentric circles about (cx, cy): per radius bin and polarity (+1 rising outwards)."""

    cx: float
    cy: float
    radii: np.ndarray  # bin centres, working px
    rising: np.ndarray  # fraction of visible azimuths with a radial edge, intensity rising outwards
    falling: np.ndarray
    visible: np.ndarray  # fraction of each circle inside the frame
    bin_width: float = RADIUS_BIN

    def of(self, polarity: int) -> np.ndarray:
        return self.rising if polarity > 0 else self.falling


def radial_support(e: EdgeMap, cx: float, cy: float, r_min: float, r_max: float,
                   bin_width: float = RADIUS_BIN) -> RadialSupport:
    """Fraction of visible azimuths (5-degree bins) with an edge at radius r whose gradient is radial
    (radius bins of relative width ``bin_width``, a circle counted in two adjacent bins)."""
    H, W = e.shape
    q = np.log1p(bin_width)
    nb = max(int(np.log(r_max / r_min) / q) + 1, 1)
    radii = r_min * np.exp((np.arange(nb) + 0.5) * q)
    dx, dy = e.x - cx, e.y - cy
    d = np.hypot(dx, dy)
    sel = (d >= r_min) & (d < r_max)
    dx, dy, d = dx[sel], dy[sel], d[sel]
    c = (e.ux[sel] * dx + e.uy[sel] * dy) / d
    b = (np.log(d / r_min) / q).astype(np.int64)
    az = ((np.arctan2(dy, dx) + np.pi) / (2 * np.pi) * N_AZ).astype(np.int64) % N_AZ
    a = np.linspace(-np.pi, np.pi, N_AZ, endpoint=False) + np.pi / N_AZ
    px = cx + radii[:, None] * np.cos(a)[None, :]
    py = cy + radii[:, None] * np.sin(a)[None, :]
    inside = (px >= 1) & (py >= 1) & (px <= W - 2) & (py <= H - 2)
    n_vis = inside.sum(1)
    sup = []
    for pol in (1, -1):
        occ = np.zeros((nb + 1, N_AZ), bool)
        s = pol * c >= ALIGN_MIN
        occ[b[s], az[s]] = True
        occ = occ[:-1] | occ[1:]  # a circle between two bins
        sup.append(np.where(n_vis >= VISIBLE_MIN * N_AZ, (occ & inside).sum(1) / np.maximum(n_vis, 1), 0.0))
    return RadialSupport(cx, cy, radii, sup[0], sup[1], n_vis / N_AZ, bin_width)


def _peaks(s: np.ndarray, visible: np.ndarray, bin_width: float) -> np.ndarray:
    """Radius bins where the support is a local maximum, high enough and above its surroundings."""
    half = max(int(round(0.25 / bin_width)), 3)  # +-25 % in radius: the local level of random texture
    c = np.concatenate([[0.0], np.cumsum(np.pad(s, half, mode="edge"))])
    level = (c[2 * half + 1:] - c[:-2 * half - 1]) / (2 * half + 1)
    lm = np.ones(len(s), bool)
    for k in range(1, max(2, int(round(0.02 / bin_width))) + 1):
        lm[k:] &= s[k:] >= s[:-k]
        lm[:-k] &= s[:-k] > s[k:]
    return np.nonzero(lm & (s >= SUPPORT_MIN) & (s - level >= SUPPORT_EXCESS_MIN) & (s * visible >= SUPPORT_ABS_MIN))[0]


def _ring_levels(work, cx, cy, r_in, r_out):
    """Median intensity of the interior (0.3-0.7 r_in), the ring (r_in..r_out) and the field outside."""
    import cv2

    a = np.linspace(0, 2 * np.pi, 90, endpoint=False)

    def med(r0, r1):
        rr = np.linspace(r0, r1, 8)
        xs = (cx + rr[:, None] * np.cos(a)).astype(np.float32)
        ys = (cy + rr[:, None] * np.sin(a)).astype(np.float32)
        v = cv2.remap(work, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else np.nan

    return med(0.3 * r_in, 0.7 * r_in), med(r_in, r_out), med(1.1 * r_out, 1.3 * r_out)


def _halo_inner_edge(work, sup: RadialSupport, peaks, j_out: int):
    """Bin of the object's edge when the outermost edge (bin j_out) is the outer flank of a halo, else None.

    A phase halo is a ring of the opposite contrast to the object just outside it (a dark object gets a
    bright halo, a bright one a dark halo). A ring of edges [inner, outer] of opposite polarities is
    therefore a halo when the interior differs from the field outside in the sense opposite to the ring;
    a ring of the same sense as the interior (a fluorescent membrane, the dark steep edge of a
    bright-field shell, whose interior is close to or darker than the field) is the capsule's own edge.
    """
    r_out = sup.radii[j_out]
    pol_out = 1 if sup.rising[j_out] >= sup.falling[j_out] else -1
    inner = [j for j in peaks if HALO_GAP * r_out <= sup.radii[j] < 0.99 * r_out
             and sup.of(-pol_out)[j] >= SUPPORT_MIN]
    if not inner:
        return None
    j_in = min(inner)
    interior, ring, field = _ring_levels(work, sup.cx, sup.cy, sup.radii[j_in], r_out)
    if not np.all(np.isfinite([interior, ring, field])) or ring == field:
        return None
    ring_sense = np.sign(ring - field)
    if np.sign(interior - field) == -ring_sense and abs(interior - field) >= HALO_INTERIOR_MIN * abs(ring - field):
        return j_in
    return None


def outline_from_support(work, e: EdgeMap, sup: RadialSupport):
    """(radius, polarity, support, halo) of the capsule outline about a proposal, working px; None if none."""
    both = np.maximum(sup.rising, sup.falling)
    peaks = sorted(set(_peaks(sup.rising, sup.visible, sup.bin_width))
                   | set(_peaks(sup.falling, sup.visible, sup.bin_width)))
    if not peaks:
        return None
    j = max(peaks)
    j_halo = _halo_inner_edge(work, sup, peaks, j)
    if j_halo is not None:
        pol = -(1 if sup.rising[j] >= sup.falling[j] else -1)
        j = j_halo
    else:
        pol = 1 if sup.rising[j] >= sup.falling[j] else -1
    return float(sup.radii[j]), pol, float(both[j]), j_halo is not None


def _refit(e: EdgeMap, cx, cy, r, pol, tol=0.04):
    """Circle fit to the edge pixels of polarity pol within tol x r of r about (cx, cy); None if too few."""
    dx, dy = e.x - cx, e.y - cy
    d = np.hypot(dx, dy) + 1e-9
    c = pol * (e.ux * dx + e.uy * dy) / d
    sel = (np.abs(d - r) <= max(1.5, tol * r)) & (c >= ALIGN_MIN)
    if sel.sum() < 12:
        return None
    # Under oblique light the shading's own edges near the terminator are weak next to the lit limb's step.
    sel &= e.strength >= REFIT_STRENGTH_MIN * np.percentile(e.strength[sel], 75)
    return fit_circle(e.x[sel], e.y[sel])


def _candidate(work, e: EdgeMap, x, y, r_lo, r_max):
    """Follow one proposal (voted by circles of radius >= r_lo) to an outline: support, outline choice,
    refit of the centre, and support again about the refitted centre when it moved."""
    # The voting circle (radius in [r_lo, 2 r_lo)) is the outline, a rim inside it (>= 0.3 R) or a halo
    # just outside it.
    lo, hi = 0.7 * r_lo, min(r_max, 7.0 * r_lo)
    best = None
    for bin_width in (COARSE_BIN, RADIUS_BIN):
        sup = radial_support(e, x, y, lo, hi, bin_width)
        out = outline_from_support(work, e, sup)
        if out is None:
            break
        r, pol, s, halo = out
        fit = _refit(e, x, y, r, pol, tol=bin_width + 0.02)
        if fit is None or np.hypot(fit.x - x, fit.y - y) > 0.5 * r:
            break
        x, y = fit.x, fit.y
        # A soft edge (a matte limb fading into the field) spreads over several fine bins: the coarse
        # result stands when the fine pass finds no peak.
        best = (x, y, fit.r, pol, s, halo)
    return best


def _merge(found):
    """One candidate per capsule. Concentric candidates (centres within CONCENTRIC x the smaller radius)
    are the outline and features inside it (a rim, a highlight): the larger is kept if its support is at
    least OUTER_SUPPORT_REL of the inner one's (a limb lit on one side against a bright dimple). Otherwise the
    best-supported first, dropping any candidate that overlaps a kept one by more than OVERLAP_MAX of the
    smaller radius."""
    kept = []
    for f in sorted(found, key=lambda f: -f[4]):
        # Capsules may touch, not overlap (overlapping ones are not supported): a circle cutting deep into
        # a better-supported one is built from its arcs.
        clash = [i for i, k in enumerate(kept)
                 if np.hypot(f[0] - k[0], f[1] - k[1]) < f[2] + k[2] - OVERLAP_MAX * min(f[2], k[2])]
        if not clash:
            kept.append(f)
        elif len(clash) == 1:
            k = kept[clash[0]]
            concentric = np.hypot(f[0] - k[0], f[1] - k[1]) < CONCENTRIC * min(f[2], k[2])
            if concentric and f[2] > k[2] and f[4] >= OUTER_SUPPORT_REL * k[4]:
                kept[clash[0]] = f
    return kept


def edge_candidates(img: np.ndarray, *, min_radius_px: float = 8.0):
    """Candidates of the edge cue (steps 1-5 above), full-resolution pixels, and the working scale."""
    work, s = working_copy(img)
    H, W = work.shape
    e = edge_map(work)
    r_min = max(min_radius_px * s, 4.0)
    r_max = 0.75 * max(H, W)
    found = []
    if len(e.x) >= 12:
        for x, y, r_lo in centre_proposals(e, r_min, r_max):
            # A proposal at the centre of a capsule already found at this octave or beyond adds nothing.
            if any(np.hypot(x - f[0], y - f[1]) < max(3.0, 0.1 * f[2]) and f[2] >= r_lo for f in found):
                continue
            c = _candidate(work, e, x, y, r_lo, r_max)
            if c is not None and c[2] >= r_min:
                found.append(c)
    cands = []
    for x, y, r, pol, sup, halo in _merge(found):
        touches = bool(x - r < 1 or y - r < 1 or x + r > W - 2 or y + r > H - 2)
        # Working pixel centres map to full-resolution (i + 0.5) / s - 0.5.
        cands.append(Candidate((x + 0.5) / s - 0.5, (y + 0.5) / s - 0.5, r / s, 0, touches, pol, sup, halo))
    return cands, s


def _overlap(a, b) -> bool:
    return np.hypot(a.x - b.x, a.y - b.y) < a.r + b.r - OVERLAP_MAX * min(a.r, b.r)


def _inside(c, shape) -> bool:
    """Whether the candidate's disc lies wholly inside the frame (full-resolution pixels)."""
    return c.x - c.r >= 0 and c.y - c.r >= 0 and c.x + c.r <= shape[1] and c.y + c.r <= shape[0]


def _roundness(img, cand, others, fits):
    """Relative residual of the refined outline (rms / r); inf when the refinement fails."""
    fit = refine_outline(img, cand, others, fits=fits)
    return fit.rms / fit.r if fit is not None else np.inf


def find_candidates(img: np.ndarray, *, min_radius_px: float = 8.0, fits: dict | None = None):
    """Capsule candidates (full-resolution pixels), a working-scale label image of their discs, the scale.

    Two cues: closed edges (edge_candidates) and regions differing from a smooth background
    (outline_region.region_candidates, polarity 0). Where they describe the same capsule (overlapping
    discs) the region cue's is kept unless the edge cue's refined outline is clearly rounder (EDGE_ROUNDER:
    the region cue's background fit and outermost-edge rule fail on large capsules, partial limbs and
    halos; the edge cue fails on matte limbs that fade into the field without a step).
    ``fits``: a dict that keeps the outlines refined while judging the cues (refine_outline's memo).
    """
    import cv2

    edge, s = edge_candidates(img, min_radius_px=min_radius_px)
    region = [Candidate(x, y, r, 0, t) for x, y, r, t in region_candidates(img, min_radius_px=min_radius_px)]
    out = list(edge)
    for rc in region:
        rivals = [c for c in out if _overlap(c, rc)]
        others = [o for o in out if o not in rivals]
        r_rc = _roundness(img, rc, others, fits) if rivals else np.inf
        # The region cue cannot tell a halo from the capsule: a halo-corrected edge outline stands, and
        # so does one clearly rounder than the region cue's. Several rivals are each judged so (two
        # spurious border-cut edge circles over one large capsule must not hide it).
        # A halo correction that needs the image border (the capsule it would belong to lies partly
        # outside the frame) does not outrank a region seen whole.
        standing = [ec for ec in rivals
                    if (ec.halo and (_inside(rc, img.shape) <= _inside(ec, img.shape)))
                    or _roundness(img, ec, [o for o in out if o is not ec], fits) < EDGE_ROUNDER * r_rc]
        if not standing:
            out = [o for o in out if o not in rivals] + [rc]
    H, W = round(img.shape[0] * s), round(img.shape[1] * s)
    labels = np.zeros((H, W), np.int32)
    cands = []
    for lab, c in enumerate(out, start=1):
        cv2.circle(labels, (int(round((c.x + 0.5) * s - 0.5)), int(round((c.y + 0.5) * s - 0.5))),
                   int(round(c.r * s)), lab, -1)
        cands.append(replace(c, label=lab))
    return cands, labels, s


def refine_outline(img: np.ndarray, cand: Candidate, others=(), *, n_rays: int | None = None,
                   fits: dict | None = None) -> CircleFit | None:
    """Sub-pixel outline: on each ray the strongest edge of the candidate's polarity near its radius, then
    a robust circle fit (twice: the second pass about the first fit's centre).

    ``others``: Candidates whose discs are masked out of this capsule's rays (neighbours in the field).
    A region-cue candidate (polarity 0) is refined by outline_region.refine_outermost.
    ``fits``: a memo (dict) for one image: the result depends only on the candidate's centre, radius and
    polarity, the neighbours' discs and n_rays, so find_candidates' refinements serve measure_array's.
    """
    if fits is None:
        return _refine(img, cand, others, n_rays)
    key = (cand.x, cand.y, cand.r, cand.polarity, tuple(sorted((o.x, o.y, o.r) for o in others)), n_rays)
    if key not in fits:
        fits[key] = _refine(img, cand, others, n_rays)
    return fits[key]


def _refine(img, cand, others, n_rays):
    if cand.polarity == 0:
        return refine_outermost(img, cand, others, n_rays=n_rays)
    fit = _refine_once(img, cand, others, n_rays)
    if fit is None:
        return None
    again = _refine_once(img, replace(cand, x=fit.x, y=fit.y, r=fit.r), others, n_rays)
    return again if again is not None else fit


def _refine_once(img, cand: Candidate, others, n_rays):
    r0 = cand.r
    # Sampling step scales with the capsule so that big capsules cost the same (the blur below
    # keeps the profile free of aliasing).
    step = max(0.5, r0 / 400.0)
    n_rays = n_rays or int(np.clip(2 * np.pi * r0 / 3.0, 90, 720))
    half = max(RAY_WINDOW * r0, 4.0)
    radii = np.arange(r0 - half - 3 * step, r0 + half + 3 * step, step)
    phi, prof, bad = ray_profiles(img, cand, others, radii, n_rays, step)
    g = np.gradient(np.where(bad, np.nan, prof), step, axis=1)
    if cand.polarity == 0:
        g = np.abs(g)
    else:
        g = cand.polarity * g
    # Derivative noise from the difference between neighbouring rays (a few px of arc apart: the edge is
    # the same on both, the noise is not), robustly.
    dg = np.diff(g, axis=0)
    dg = dg[np.isfinite(dg)]
    noise = 1.4826 * np.median(np.abs(dg)) / np.sqrt(2.0) if dg.size > 50 else 0.0
    g[~np.isfinite(g)] = -np.inf
    win = np.abs(radii - r0) <= half
    is_max = np.zeros_like(g, dtype=bool)
    is_max[:, 1:-1] = (g[:, 1:-1] >= g[:, :-2]) & (g[:, 1:-1] >= g[:, 2:])
    gw = np.where(is_max & win[None, :], g, -np.inf)
    # The outermost maximum within RAY_OUTER_FRAC of the ray's strongest: a matte limb fades outwards, its
    # steepest point lies inside the silhouette.
    top = gw.max(axis=1, keepdims=True)
    outer = gw >= RAY_OUTER_FRAC * np.where(top > 0, top, np.inf)
    j = np.where(outer.any(axis=1), len(radii) - 1 - np.argmax(outer[:, ::-1], axis=1), 0)
    best = gw[np.arange(n_rays), j]
    ok = np.isfinite(best) & (best > 0)
    if ok.sum() < 12:
        return None
    typical = np.median(best[ok])
    ok &= best >= max(RAY_EDGE_MIN * typical, RAY_NOISE_MIN * noise)
    # A ray that runs off the image or into a neighbour near the edge cannot be trusted.
    ok &= ~bad[np.arange(n_rays), np.clip(j + 2, 0, len(radii) - 1)]
    idx = np.nonzero(ok)[0]
    if len(idx) < 12:
        return None
    jj = j[idx]
    a, b, c = g[idx, jj - 1], g[idx, jj], g[idx, jj + 1]
    den = a - 2 * b + c
    with np.errstate(invalid="ignore", divide="ignore"):
        off = np.where(np.isfinite(den) & (den < 0), 0.5 * (a - c) / den, 0.0)
    r = radii[jj] + np.clip(np.nan_to_num(off), -1, 1) * step
    ex = cand.x + r * np.cos(phi[idx])
    ey = cand.y - r * np.sin(phi[idx])
    # Rays closer than ~2 px of arc (the blur) share their noise.
    corr = max(1.0, 2.0 / (2 * np.pi * r0 / n_rays))
    fit = fit_circle(ex, ey, corr_len=corr)
    if fit is None:
        return None
    # A sphere's silhouette is a circle whatever its depression, as long as the rim stays inside it; a
    # polygonal outline means the depression's corners push the silhouette out (measure.py).
    amp, k = outline_modulation(ex, ey, fit, corr_len=corr)
    return replace(fit, modulation=amp, modulation_order=k)
