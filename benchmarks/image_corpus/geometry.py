"""Shapes for the validation corpus: procedural W-fold shells and aligned solver meshes.

Every shape is a closed triangulated shell in units of its sphere radius (R = 1), centred on the sphere
fitted to its undeformed part, with the depression axis along +z (towards the camera before any tilt).
This module shares no code with shellinfer.image or solver/observe.py (the methods under test).

Procedural shell (own construction). A point of the unit sphere at height z = cos(theta) is replaced by
    z' = smin(z, 2 c(phi, rho) - z; w),
the sphere mirrored through the plane of its rim (an inverted cap: Pogorelov's isometric inversion, the
paper's Sec. 2 depression), softened over a rim width w (smin = -w log(e^{-a/w} + e^{-b/w})). The rim seen
face-on is the curve rho_rim(phi) = r0 (1 + a g(phi)) with W corners (s-cone tips) at jittered azimuths;
c = sqrt(1 - rho_rim^2) on the rim, blended to its azimuthal mean towards the axis (no cone point at the
centre), so the inner surface carries W valleys running from the corners to the centre (the folds).
x and y are unchanged, so the shell stays a graph over its projection and never intersects itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter1d

RIM_RHO_MAX = 0.995  # deepest procedural rim, in R: dV/V ~ 0.84
ICOSPHERE_LEVEL = 6  # 40,962 vertices: rim width >= ~2 edge lengths at w = 0.02


@dataclass(frozen=True)
class Shape:
    """A closed shell, R = 1, sphere centre at the origin, depression axis +z, and its truth."""

    vertices: np.ndarray
    faces: np.ndarray
    source: str
    state: str  # spherical | axisymmetric | polygonal
    folds: int  # W (0 unless polygonal)
    dv_over_v: float
    rim_radius: float  # mean face-on crest radius in R (0 when spherical)
    notes: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FoldedRim:
    """A procedural rim seen face-on: W corners (s-cone tips) joined by straight sides, rounded, scaled to
    a relative peak-to-peak modulation `amplitude` around the mean radius r0 (in R)."""

    folds: int
    r0: float
    amplitude: float
    corner_width: float  # Gaussian rounding of the corners, fraction of the corner spacing 2 pi / W
    corners: np.ndarray  # corner azimuths (rad, increasing)
    heights: np.ndarray  # corner radii relative to each other (1 +- jitter)
    rim_width: float = 0.03  # softening of the crest, in R


def random_rim(rng, folds, r0, amplitude, jitter=0.1):
    """A FoldedRim with seeded jitter of the corner azimuths (fraction of the spacing) and heights (a
    fraction 2 jitter of the polygon's own side depth 1 - cos(pi/W), so corners stay corners)."""
    n = max(folds, 1)
    spacing = 2 * np.pi / n
    corners = rng.uniform(0, 2 * np.pi) + spacing * (np.arange(n) + rng.uniform(-jitter, jitter, n))
    return FoldedRim(
        folds=folds, r0=r0, amplitude=amplitude, corner_width=float(rng.uniform(0.04, 0.14)),
        corners=np.sort(corners), heights=1 + 2 * jitter * (1 - np.cos(np.pi / n)) * rng.uniform(-1, 1, n),
        rim_width=float(rng.uniform(0.02, 0.06)),
    )


_GRID = np.linspace(0, 2 * np.pi, 4096, endpoint=False)


def rim_profile(rim: FoldedRim, phi):
    """Face-on crest radius rho_rim(phi) (see FoldedRim)."""
    phi = np.asarray(phi, float)
    if rim.folds < 3 or rim.amplitude == 0:
        return np.full_like(phi, rim.r0)
    p = _polygon_radius(rim.corners, rim.heights, _GRID)
    sigma = rim.corner_width * (2 * np.pi / rim.folds) / (_GRID[1] - _GRID[0])
    p = gaussian_filter1d(p, sigma, mode="wrap")
    p = (p - p.mean()) / np.ptp(p)
    return np.interp(phi, _GRID, rim.r0 * (1 + rim.amplitude * p), period=2 * np.pi)


def _polygon_radius(corners, heights, phi):
    """Distance from the origin, along azimuth phi, to the polygon through the corner points."""
    pts = np.column_stack([heights * np.cos(corners), heights * np.sin(corners)])
    nxt = np.roll(pts, -1, axis=0)
    d = np.column_stack([np.cos(phi), np.sin(phi)])
    out = np.full(len(phi), np.inf)
    for a, b in zip(pts, nxt):
        e = b - a
        den = d[:, 0] * e[1] - d[:, 1] * e[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a[0] * e[1] - a[1] * e[0]) / den  # ray length to the edge's line
            s = (a[0] * d[:, 1] - a[1] * d[:, 0]) / den  # position along the edge
        ok = (t > 0) & (s >= -1e-9) & (s <= 1 + 1e-9)
        out[ok] = np.minimum(out[ok], t[ok])
    return out


def smin(a, b, w):
    """Smooth minimum of a and b over a width w (log-sum-exp), exact min as w -> 0."""
    m = np.minimum(a, b)
    return m - w * np.log(np.exp(-(a - m) / w) + np.exp(-(b - m) / w))


def procedural_shell(rim: FoldedRim | None, level=ICOSPHERE_LEVEL, source="procedural") -> Shape:
    """The unit sphere with the inverted cap of rim (None: the sphere itself)."""
    sphere = trimesh.creation.icosphere(subdivisions=level, radius=1.0)
    v = np.array(sphere.vertices, float)
    f = np.array(sphere.faces, np.int64)
    v0 = _volume(v, f)
    if rim is None:
        return Shape(v.astype(np.float32), f.astype(np.int32), source, "spherical", 0, 0.0, 0.0)
    rho = np.hypot(v[:, 0], v[:, 1])
    phi = np.arctan2(v[:, 1], v[:, 0])
    rho_rim = np.minimum(rim_profile(rim, phi), RIM_RHO_MAX)
    c_rim = np.sqrt(1 - rho_rim ** 2)
    c_mean = np.sqrt(1 - min(rim.r0, RIM_RHO_MAX) ** 2)
    blend = np.clip(rho / rho_rim, 0, 1) ** 2
    c_eff = c_mean + (c_rim - c_mean) * blend
    v[:, 2] = smin(v[:, 2], 2 * c_eff - v[:, 2], rim.rim_width)
    dv = 1 - _volume(v, f) / v0
    grid = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    state = "polygonal" if rim.folds >= 3 and rim.amplitude > 0 else "axisymmetric"
    return Shape(v.astype(np.float32), f.astype(np.int32), source, state,
                 rim.folds if state == "polygonal" else 0, float(dv),
                 float(np.mean(np.minimum(rim_profile(rim, grid), RIM_RHO_MAX))),
                 {"amplitude": rim.amplitude, "corner_width": rim.corner_width, "rim_width": rim.rim_width,
                  "corners": rim.corners % (2 * np.pi)})


def _volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def r0_for_dv(dv):
    """Face-on rim radius sin(theta) of an inverted cap of volume fraction dv:
    dV/V = (1 - cos theta)^2 (2 + cos theta) / 2 (the paper's isometric cap, Sec. 2)."""
    from scipy.optimize import brentq

    c = brentq(lambda c: (1 - c) ** 2 * (2 + c) / 2 - dv, 0.0, 1.0)
    return float(np.sqrt(1 - c * c))


# ---------------------------------------------------------------- solver meshes



FAR_SIDE = -0.2  # rest points with X . axis below this are beyond any rim up to dV/V 0.8 (theta < 82 deg)


def align_mesh(vertices, faces, rest_vertices, source=""):
    """Centre a solver mesh on the sphere fitted to its far side, scale to R = 1 and turn its depression
    axis to +z. The far side is chosen materially (the deformed shape can be far from a sphere): the
    material axis is the mean rest direction weighted by the inward displacement, and the far side the
    points whose rest direction lies more than FAR_SIDE beyond the rest centre against it; the axis points
    from the far side's mean through the fitted centre. rest_vertices (same
    order, e.g. the run's rest.ply) also give V0. Returns (vertices, faces, radius, dv_over_v, has_dimple)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    x0 = np.asarray(rest_vertices, float)
    # The rest surface's area centroid (a locally refined mesh crowds its vertices into the dimple:
    # their plain mean is pulled towards it and every rest direction tilts).
    tri = x0[f]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rest_dir = x0 - (areas[:, None] * tri.mean(1)).sum(0) / areas.sum()
    rest_dir /= np.linalg.norm(rest_dir, axis=1, keepdims=True)
    inward = np.clip(-((v - x0) * rest_dir).sum(1), 0, None)
    material_axis = _unit((rest_dir * inward[:, None]).sum(0))
    far = rest_dir @ material_axis < FAR_SIDE
    centre, radius = _sphere_fit(v[far])
    u = v - centre
    deficit = np.clip(radius - np.linalg.norm(u, axis=1), 0, None)
    has_dimple = bool(deficit.max() > 0.02 * radius)
    # the axis points away from the far side's mean (not along the dimple points: past dV/V ~ 0.3 the
    # bottom of the inverted cap crosses the centre)
    axis = -_unit(u[far].mean(0)) if has_dimple else np.array([0, 0, 1.0])
    u = u @ _rotation_to_z(axis).T / radius
    dv = 1 - _volume(v, f) / _volume(x0, f)
    return u.astype(np.float32), f.astype(np.int32), float(radius), float(dv), has_dimple


def _unit(a):
    return a / np.linalg.norm(a)


def _sphere_fit(p):
    """Algebraic least-squares sphere |p - c|^2 = R^2."""
    a = np.column_stack([2 * p, np.ones(len(p))])
    b = (p ** 2).sum(1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def _rotation_to_z(axis):
    """Rotation matrix taking unit vector axis to +z (Rodrigues)."""
    z = np.array([0, 0, 1.0])
    v = np.cross(axis, z)
    s, c = np.linalg.norm(v), float(axis @ z)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k * ((1 - c) / s ** 2)


def rotation(tilt_rad, azimuth_rad, spin_rad):
    """Spin about the shape's axis, then tilt the axis by tilt_rad towards azimuth_rad (image plane)."""
    cs, ss = np.cos(spin_rad), np.sin(spin_rad)
    spin = np.array([[cs, -ss, 0], [ss, cs, 0], [0, 0, 1.0]])
    tilt_axis = np.array([-np.sin(azimuth_rad), np.cos(azimuth_rad), 0.0])
    k = np.array([[0, -tilt_axis[2], tilt_axis[1]], [tilt_axis[2], 0, -tilt_axis[0]],
                  [-tilt_axis[1], tilt_axis[0], 0]])
    tilt = np.eye(3) + np.sin(tilt_rad) * k + (1 - np.cos(tilt_rad)) * k @ k
    return tilt @ spin


def load_npz_mesh(path):
    d = np.load(path)
    return d["vertices"], d["faces"]


def smooth_for_render(vertices, faces, iterations=1):
    """Loop subdivision of a coarse solver mesh so that its faceting does not show in shading."""
    v, f = trimesh.remesh.subdivide_loop(np.asarray(vertices, float), np.asarray(faces), iterations=iterations)
    return v, f
