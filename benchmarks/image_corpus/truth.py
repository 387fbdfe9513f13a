"""Independent fold count W on a shell mesh (the examiner's truth; shares nothing with solver/observe.py).

Rim definition: the crest. The shell (R = 1, sphere centre at the origin, depression axis +z, see
geometry.align_mesh) is sampled as a height field z(rho, phi) by casting rays along -z on a polar grid;
on each azimuth the crest is the highest point of the profile (the inverted cap rises from the dimple's
bottom to the crest, the sphere falls beyond it), refined by a parabola. S-cone tips are the corners of
that curve: local maxima of the crest radius rho_c(phi) (radial-excursion maxima; the corners of a
polygonal rim are its farthest points), counted on the circularly smoothed curve with a prominence of at
least PROMINENCE of the mean crest radius. A second count, maxima of the projected curve's curvature,
is kept as a cross-check (they disagree where corners are rounded or sides bulge).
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


@dataclass(frozen=True)
class RimCount:
    state: str  # spherical | axisymmetric | polygonal
    folds: int  # W from radial-excursion maxima (0 unless polygonal)
    folds_curvature: int  # W from curvature maxima (cross-check)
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


def count_tips(phi, rho_c, smooth_rad):
    """Radial-excursion maxima and curvature maxima of the closed crest curve rho_c(phi), smoothed over
    smooth_rad (Gaussian sd, radians)."""
    n = len(phi)
    sigma = smooth_rad / (2 * np.pi / n)
    r = gaussian_filter1d(rho_c, sigma, mode="wrap")
    mean = float(np.mean(r))
    tiled = np.concatenate([r, r, r])
    peaks, _ = find_peaks(tiled, prominence=PROMINENCE * mean, distance=max(1, n // 40))
    tips = np.sort(peaks[(peaks >= n) & (peaks < 2 * n)] - n)
    kappa = _curvature(phi, r)
    kt = np.concatenate([kappa, kappa, kappa])
    kpk, _ = find_peaks(kt, prominence=0.25 / mean, distance=max(1, n // 40))
    return r, tips, int(((kpk >= n) & (kpk < 2 * n)).sum())


def _curvature(phi, r):
    d = phi[1] - phi[0]
    r1 = (np.roll(r, -1) - np.roll(r, 1)) / (2 * d)
    r2 = (np.roll(r, -1) - 2 * r + np.roll(r, 1)) / d ** 2
    return (r ** 2 + 2 * r1 ** 2 - r * r2) / (r ** 2 + r1 ** 2) ** 1.5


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
    r, tips, w_curv = count_tips(phi, rho_c, smooth)
    mean = float(np.mean(r))
    modulation = float((r.max() - r.min()) / 2 / mean)
    w = len(tips)
    state = "polygonal" if w >= 3 and modulation >= MIN_MODULATION else "axisymmetric"
    return RimCount(state, w if state == "polygonal" else 0, w_curv, mean, modulation, depth, phi, r, phi[tips])
