"""Independent fold count W on a shell mesh (the examiner's truth; shares nothing with solver/observe.py).

Rim definition: the crest. The shell (R = 1, sphere centre at the origin, depression axis +z, see
geometry.align_mesh) is sampled as a height field z(rho, phi) by casting rays along -z on a polar grid;
on each azimuth the crest is the highest point of the profile (the inverted cap rises from the dimple's
bottom to the crest, the sphere falls beyond it), refined by a parabola. S-cone tips are the corners of
that curve, found two ways and merged (a tip found by both, or twice, within MERGE_DEG of azimuth is one):
- radial-excursion maxima: local maxima of the crest radius rho_c(phi) (the corners of a regular
  polygonal rim are its farthest points), counted on the circularly smoothed curve with a prominence of
  at least PROMINENCE of the mean crest radius; they find rounded corners, but a corner on a straight
  side of a lopsided rim (one side seen towards the silhouette, the other towards the axis) is no
  radial maximum (session 16's eye check: fvk 6.06e4 at dV/V 0.38-0.43; fvk 86390 at 0.657, where the
  fifth corner sits near the silhouette between two farther ones);
- sharp turns: points where the crest curve, drawn in the plane, turns by TURN_MIN_DEG more than a
  circle would over an arc of TURN_ARC of its length (a corner is a kink: a regular W-gon turns 360/W
  deg at each), after Gaussian smoothing over TURN_SMOOTH of the length or TURN_SMOOTH_EDGES mesh edges
  (the crest's facet texture); they find kinks wherever they lie, but not rounded corners, nor the
  corners of a regular polygon of more than ~12 sides (their turns are spread below TURN_MIN_DEG),
  which the radial maxima find.
A fold ending at a corner notches it, which splits its turn into two peaks ~10-13 deg apart: merged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from render import intersector

N_PHI = 360
RHO_STEP = 0.004
RHO_MAX = 1.2  # beyond R: deep states bulge the outline (up to ~1.1 R)
SMOOTH_EDGES = 0.5  # circular smoothing of rho_c(phi): half a mesh edge along the rim (mesh texture)
SMOOTH_MIN_DEG = 1.0
PROMINENCE = 0.008  # corner prominence, fraction of the mean crest radius
SUBDIVIDE = 2  # Loop subdivision steps before counting on a solver mesh
MIN_DEPTH = 0.02  # a dimple shallower than this (in R, below the sphere) is no depression
MIN_RISE = 0.01  # the crest must stand this much above the profile's inner end
MIN_MODULATION = 0.02  # polygonal only if the crest radius varies by +-2 % (half peak-to-peak) or more
TURN_ARC = 1 / 45  # window of the sharp-turn test, fraction of the crest's length (8 deg of a circle)
TURN_SMOOTH = 1 / 150  # Gaussian sd of the crest's smoothing before the turn test, fraction of its length,
TURN_SMOOTH_EDGES = 1.0  # ... or this many mesh edges if longer (a 2,562-vertex crest turns 10-14 deg at facets)
TURN_MIN_DEG = 15.0  # excess turn over the window that makes a kink (a sine rim at its convexity limit: ~7)
TURN_SAMPLES = 720  # uniform arc-length samples of the crest for the turn test
MERGE_DEG = 14.4  # tips closer than this in azimuth are one (0.6 of the 24 deg between corners at W = 15)


@dataclass(frozen=True)
class RimCount:
    state: str  # spherical | axisymmetric | polygonal
    folds: int  # W: radial-excursion maxima and sharp turns, merged (0 unless polygonal)
    folds_curvature: int  # sharp turns alone (cross-check)
    rim_radius: float  # mean crest radius, R
    modulation: float  # (max - min) / 2 of the smoothed crest radius, relative to its mean
    depth: float  # deepest point below the sphere, R
    phi: np.ndarray  # azimuths (rad)
    rho: np.ndarray  # smoothed crest radius per azimuth (NaN where no crest)
    tips: np.ndarray  # azimuths of the counted tips


def height_field(vertices, faces, n_phi=N_PHI):
    """Top surface z(rho, phi) on the polar grid (NaN where a ray misses)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    caster, _ = intersector(mesh)
    phi = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    rho = np.arange(RHO_STEP, RHO_MAX, RHO_STEP)
    pp, rr = np.meshgrid(phi, rho, indexing="ij")
    origins = np.column_stack([(rr * np.cos(pp)).ravel(), (rr * np.sin(pp)).ravel(), np.full(rr.size, 3.0)])
    dirs = np.tile([0, 0, -1.0], (len(origins), 1))
    tri, ray, loc = caster.intersects_id(origins, dirs, multiple_hits=True, return_locations=True)
    z = np.full(rr.size, -np.inf)
    np.maximum.at(z, ray, loc[:, 2])
    z[~np.isfinite(z)] = np.nan
    return phi, rho, z.reshape(rr.shape)


def crest(rho, z):
    """Crest radius per azimuth (parabolic peak of z along rho); NaN where the profile does not rise."""
    out = np.full(z.shape[0], np.nan)
    for i, prof in enumerate(z):
        if not np.isfinite(prof).any():
            continue
        k = int(np.nanargmax(prof))
        last = int(np.flatnonzero(np.isfinite(prof))[-1])
        if k == 0 or k >= last or prof[k] - np.nanmin(prof[:k + 1]) < MIN_RISE:
            continue
        a, b, c = prof[k - 1], prof[k], prof[k + 1]
        den = a - 2 * b + c
        shift = 0.5 * (a - c) / den if den < 0 else 0.0
        out[i] = rho[k] + np.clip(shift, -0.5, 0.5) * (rho[1] - rho[0])
    return out


def count_tips(phi, rho_c, smooth_rad, edge=0.0):
    """Tips of the closed crest curve rho_c(phi): radial-excursion maxima of the curve smoothed over
    smooth_rad (Gaussian sd, radians) merged with its sharp turns (module docstring; edge: the mesh's
    mean edge length, R, which sets the turn test's smoothing on a coarse mesh). Returns the
    smoothed radius, the merged tips' azimuths and the number of sharp turns (the cross-check)."""
    n = len(phi)
    sigma = smooth_rad / (2 * np.pi / n)
    r = gaussian_filter1d(rho_c, sigma, mode="wrap")
    mean = float(np.mean(r))
    tiled = np.concatenate([r, r, r])
    peaks, _ = find_peaks(tiled, prominence=PROMINENCE * mean, distance=max(1, n // 40))
    radial = phi[np.sort(peaks[(peaks >= n) & (peaks < 2 * n)] - n)]
    turns = sharp_turns(phi, rho_c, TURN_SMOOTH_EDGES * edge)
    return r, merge_azimuths(np.concatenate([radial, turns]), np.radians(MERGE_DEG)), len(turns)


def sharp_turns(phi, rho_c, smooth_min=0.0):
    """Azimuths of the kinks of the closed curve rho_c(phi): local maxima of its turn over an arc of
    TURN_ARC of its length in excess of a circle's (2 pi TURN_ARC), at least TURN_MIN_DEG, after a
    Gaussian smoothing over TURN_SMOOTH of the length or smooth_min (R), the longer."""
    x, y = rho_c * np.cos(phi), rho_c * np.sin(phi)
    xc, yc = np.r_[x, x[0]], np.r_[y, y[0]]
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(xc), np.diff(yc)))]
    m = TURN_SAMPLES
    g = np.arange(m) * s[-1] / m
    sd = max(TURN_SMOOTH * m, smooth_min / s[-1] * m)  # in samples
    xg = gaussian_filter1d(np.interp(g, s, xc), sd, mode="wrap")
    yg = gaussian_filter1d(np.interp(g, s, yc), sd, mode="wrap")
    heading = np.arctan2(np.roll(yg, -1) - np.roll(yg, 1), np.roll(xg, -1) - np.roll(xg, 1))
    step = np.angle(np.exp(1j * (np.roll(heading, -1) - heading)))  # turn per sample, in (-pi, pi]
    half = max(1, int(round(TURN_ARC * m / 2)))
    width = 2 * half + 1
    turn = np.convolve(np.r_[step[-half:], step, step[:half]], np.ones(width), "valid")
    excess = np.degrees(turn - 2 * np.pi * width / m)
    tiled = np.concatenate([excess, excess, excess])
    peaks, _ = find_peaks(tiled, height=TURN_MIN_DEG, distance=width)
    peaks = peaks[(peaks >= m) & (peaks < 2 * m)] - m
    return np.sort(np.mod(np.arctan2(yg[peaks], xg[peaks]), 2 * np.pi))


def merge_azimuths(azimuths, tol):
    """Circular single-linkage merge: azimuths (rad) closer than tol become one (their circular mean)."""
    a = np.sort(np.mod(np.asarray(azimuths, float), 2 * np.pi))
    if len(a) < 2:
        return a
    gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
    if (gaps < tol).all():
        return np.array([float(np.angle(np.exp(1j * a).mean())) % (2 * np.pi)])
    start = int(np.argmax(gaps >= tol)) + 1  # a cluster begins after a wide gap
    a, gaps = np.roll(a, -start), np.roll(gaps, -start)
    out, group = [], [a[0]]
    for value, gap_before in zip(a[1:], gaps[:-1]):
        if gap_before < tol:
            group.append(value)
        else:
            out.append(float(np.angle(np.exp(1j * np.array(group)).mean())) % (2 * np.pi))
            group = [value]
    out.append(float(np.angle(np.exp(1j * np.array(group)).mean())) % (2 * np.pi))
    return np.sort(out)


def rim_plane_axis(vertices, faces, iterations=2):
    """Turn an aligned shell so that +z is the normal of the plane best fitting its crest points (the
    deficit-weighted axis leans where the dimple is lopsided). Returns the rotated vertices."""
    v = np.asarray(vertices, float)
    for _ in range(iterations):
        phi, rho, z = height_field(v, faces)
        rc = crest(rho, z)
        ok = np.isfinite(rc)
        if ok.mean() < 0.9:
            return v
        zc = np.array([np.interp(r, rho, z[i]) for i, r in zip(np.flatnonzero(ok), rc[ok])])
        pts = np.column_stack([rc[ok] * np.cos(phi[ok]), rc[ok] * np.sin(phi[ok]), zc])
        normal = np.linalg.svd(pts - pts.mean(0))[2][2]
        normal *= np.sign(normal[2])
        v = v @ rotation_to_z(normal).T
    return v


def rotation_to_z(axis):
    """Rotation matrix taking unit vector axis to +z (Rodrigues)."""
    z = np.array([0, 0, 1.0])
    w = np.cross(axis, z)
    s, c = np.linalg.norm(w), float(axis @ z)
    if s < 1e-12:
        return np.eye(3)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return np.eye(3) + k + k @ k * ((1 - c) / s ** 2)


def count_folds(vertices, faces, subdivide=0) -> RimCount:
    """The examiner's state and W of an aligned shell; subdivide: Loop subdivision steps first (a coarse
    solver mesh's flat facets make the crest jump by up to an edge length between azimuths)."""
    edge = float(np.mean(trimesh.Trimesh(vertices, faces, process=False).edges_unique_length))
    if subdivide:
        vertices, faces = trimesh.remesh.subdivide_loop(np.asarray(vertices, float), faces, iterations=subdivide)
    phi, rho, z = height_field(vertices, faces)
    sphere = np.sqrt(np.clip(1 - rho ** 2, 0, None))
    depth = float(np.nanmax(sphere[None, :] - z))
    empty = np.array([])
    if depth < MIN_DEPTH:
        return RimCount("spherical", 0, 0, 0.0, 0.0, depth, phi, np.full(len(phi), np.nan), empty)
    rho_c = crest(rho, z)
    if np.isnan(rho_c).mean() > 0.1:
        return RimCount("spherical", 0, 0, 0.0, 0.0, depth, phi, rho_c, empty)
    good = np.isfinite(rho_c)
    rho_c = np.interp(phi, phi[good], rho_c[good], period=2 * np.pi)
    smooth = max(np.radians(SMOOTH_MIN_DEG), SMOOTH_EDGES * edge / float(np.mean(rho_c)))
    r, tips, w_curv = count_tips(phi, rho_c, smooth, edge)
    mean = float(np.mean(r))
    modulation = float((r.max() - r.min()) / 2 / mean)
    w = len(tips)
    state = "polygonal" if w >= 3 and modulation >= MIN_MODULATION else "axisymmetric"
    return RimCount(state, w if state == "polygonal" else 0, w_curv, mean, modulation, depth, phi, r, tips)
