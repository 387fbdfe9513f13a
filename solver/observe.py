"""Shape observables of a deflated shell (Quilliet 2012, secs. 4.1-4.2): state, dimple axis, rim,
depth, folds W.

Pure functions of the current positions and the mesh. Every statistic over vertices is weighted by
the vertex's area (vertex_areas), so that a locally refined mesh reads as the same surface as a
uniform one (docs/observe.md "Locally refined meshes"). Method (docs/observe.md):
- a sphere is fitted to the outer (undeformed) part; vertices well inside it form the
  depressed region (with the rest positions: moved inward along their rest normal by more
  than delta; without: r < R_fit - delta), split into connected components
  (several significant components: state ``multi``, reported, not hidden, with the largest
  dimple's rim, depth and W);
- the dimple axis points from the sphere centre away from the centroid of the undeformed part
  (several dimples: the normal of the largest one's rim plane);
- the rim is the fold ridge around the depression: per azimuth, the band faces' mean position
  weighted by the squared mean curvature; its face-on radius is r_rim, its mean polar angle
  from the axis theta_rim;
- W is the number of s-cones, the corners of the rim where the folds meet it (sec. 4.1), counted
  by solver/rim_corners.py (the definition the image module shares) on the depression's outline
  seen along the axis: the level sets of the mean curvature between the concave inverted cap and
  the convex rim (the concave region's tips are the s-cones), radius rho / ((R + z) / 2R)^(1/2) per azimuth.
  ``polygonal`` when P(>= 3 visible corners) >= 1/2 (a polygon; two corners are an oval, one a
  lopsided rim; visible: sharp enough to be seen, a quarter of the prominence at which the rim
  loses convexity, rim_corners.VISIBLE_FRACTION), with folds_sd and p_polygonal from the corners'
  prominences against the outline's noise.
  The paper's second criterion, convex zones of the rim seen face-on, is recorded as
  ``rim_convexity`` = a_W W^2 / r_rim (a_W: the rim's mode-W amplitude in the meridian plane).
  Without face curvatures the outline is the level set of the inward displacement instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .energy import bending
from .energy.volume import volume as enclosed_volume
from .mesh import axis_frame, barycentric_vertex_areas, connectivity, face_areas, folded_edge_count, hinge_angles
from .rim_corners import RimCorners, count_rim_corners

NAN = float("nan")

#: Levels (times 1/R) of the vertex mean curvature whose level sets outline the depression: between
#: the inverted cap (-2/R, in the convention where the sphere has +2/R) and its boundary with the rim.
CURVATURE_LEVELS = (-1.0, -0.5, 0.0)
#: Without face curvatures: levels of the inward displacement, times the depression threshold delta.
OUTLINE_LEVELS = (0.1, 0.2, 0.35, 0.5)
#: Outline noise floor EDGE_NOISE h^2 / (R rho) (relative). Calibrated on axisymmetric mirrored caps
#: (opening angles 0.4-1.45 rad, three axes, 2,562 and 10,242 vertices): their outlines' largest
#: spurious prominences are 3.3-6.6 h^2 / (R rho); with rim_corners.NOISE_FACTOR = 3 the threshold is
#: 6 h^2 / (R rho) (1.5, as tried, reads some of these caps W = 3).
EDGE_NOISE = 2.0
#: The outline's radius r = rho / ((R + z) / 2R)^k: k = 0 is the face-on view (the eye's), k = 1 the
#: stereographic map from the antipode (no foreshortening of a rim near the equator). Measured on the
#: fvk 6.06e4, 2,562-vertex states at dV/V 0.6 (docs/observe.md): k = 1 reads a clear hexagon W = 3,
#: k = 0 a clear square W = 6; k = 1/2 reads both right, and the run's states at 0.15-0.43 W 6.
PROJECTION_EXPONENT = 0.5
#: The rim ridge's width (ridge_width) is measured over faces within this polar angle of the rim
#: (rad): wider than the ridge of the thickest shell tabled (fvk 1e3: sqrt(d/R) = 0.33, so an rms
#: half-width of ~0.1-0.15) and narrower than the distance to the dimple's bottom at dV/V >= 0.05.
RIDGE_WINDOW = 0.35
#: Azimuth sectors of the ridge measurement; the width is their median (the s-cones' folds, which
#: carry convex curvature into the cap, spoil a few sectors, not the median).
RIDGE_SECTORS = 36
#: Fewest convex faces a sector must have to give a width (a mesh edge across the ridge is no profile).
RIDGE_FACES_MIN = 6


@dataclass(frozen=True)
class ShapeObservation:
    state: str                      # spherical | axisymmetric | polygonal | multi
    n_dimples: int
    folds: int                      # W (0 unless polygonal; multi: the largest dimple's W)
    folds_candidate: int            # dominant mode even when not polygonal (diagnostic)
    fold_snr: float                 # median prominence of the W corners over the outline noise sd
    rim_convexity: float            # a_W W^2 / r_rim (> 1: the rim outline has convex zones)
    rim_radius_over_r: float
    rim_angle_rad: float
    depth_over_r: float
    axis: tuple
    sphere_radius: float
    folds_sd: float = 0.0           # sd of W given polygonal (rim_corners: from the corners' evidence)
    p_polygonal: float = 0.0        # P(the rim has >= 3 visible corners: a polygon)
    corner_azimuths: tuple = ()     # azimuths of the s-cones about the axis frame (mesh.axis_frame), rad
    ridge_width_over_r: float = float("nan")  # rms width of the rim ridge's excess curvature (ridge_width)


def vertex_areas(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Barycentric vertex areas (a third of each incident face's area), normalised to sum 1: the
    weights of every statistic over vertices, so that a mesh refined locally (vertices crowded into
    the dimple, refine.py) is read as the same surface as a uniform one."""
    w = barycentric_vertex_areas(x, faces)
    return w / w.sum()


def _weighted_quantile(v: np.ndarray, w: np.ndarray, q: float) -> float:
    """The q-quantile of v under weights w (the smallest v whose cumulative weight reaches q)."""
    order = np.argsort(v)
    cw = np.cumsum(w[order])
    return float(v[order][min(int(np.searchsorted(cw, q * cw[-1])), len(v) - 1)])


def fit_sphere(p: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Algebraic least-squares sphere |p|^2 = 2 c.p + (R^2 - |c|^2): (centre, radius), each point
    weighted by w (its area) when given."""
    A = np.column_stack([2 * p, np.ones(len(p))])
    b = (p**2).sum(1)
    if w is not None:
        sw = np.sqrt(w)
        A, b = A * sw[:, None], b * sw
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def _rotation(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Proper rotation Q minimising sum w_i |Q a_i - b_i|^2 (Kabsch: SVD of sum w_i a_i b_i^T)."""
    U, _, Vt = np.linalg.svd(a.T @ (w[:, None] * b))
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def observe_shape(x: np.ndarray, faces: np.ndarray, edges: np.ndarray, *, d_over_r: float,
                  face_curvature: np.ndarray | None = None, x_rest: np.ndarray | None = None) -> ShapeObservation:
    """``x_rest``: the rest positions in the same (gauge-fixed) frame, when known.

    Without it the depressed region is geometric: r < R_fit - delta from the fitted outer
    sphere. That fails for deep depressions: an inverted cap mirrored through the plane
    z = 1 - h lies at r^2 = R^2 - 4 s (1 - h) R (s: the height the point was mirrored by), so as
    the rim nears the equator (h -> R) the cap approaches the outer sphere itself and the
    depression disappears (measured: procedural caps lost from 1.45 rad, a solver cup at
    gamma = 1.49e4 misread from dV/V 0.72). With ``x_rest`` the criterion is material: a vertex
    is depressed when it has moved inward along its rest normal n0 by more than delta relative to
    the outer sphere, (x - c - R Q n0) . Q n0 < -delta (Q: the outer part's rigid rotation); the
    mirrored point's inward motion is 2 s z, large at any depth. The outer sphere (c, R) is fitted
    to the non-depressed vertices (seeded by the least displaced 40 %); tangential sliding of the
    material changes the test only at second order."""
    n = len(x)
    # Every statistic over vertices is weighted by the vertex's area (a locally refined mesh crowds
    # its vertices into the dimple: counted, they outvote the undeformed part and the sphere fit,
    # the seed and the scale follow the dimple; docs/observe.md "Locally refined meshes").
    wa = vertex_areas(x, faces)
    if x_rest is not None:
        # Rest normals from the rest sphere's centre (fitted: the vertices' mean is pulled toward a
        # refined region, which tilts every n0 and fits the outer sphere off-centre).
        c0, _ = fit_sphere(x_rest, vertex_areas(x_rest, faces))
        n0 = x_rest - c0
        n0 /= np.linalg.norm(n0, axis=1, keepdims=True)
        moved = np.linalg.norm(x - x_rest, axis=1)
        outer = moved <= _weighted_quantile(moved, wa, 0.4)
        rounds = 6

        def residual(c, R, outer):
            # Inward motion along the rest normal, relative to the outer sphere, after the rigid
            # rotation Q that best carries the outer part's rest directions onto its current ones
            # (Kabsch): the gauge pins three vertices, not the depression, so a deep state turns
            # as a whole (17-21 deg at dV/V 0.5-0.7 on 2,562-vertex runs at fvk 6.06e4), and a
            # turned point lies R t^2 / 2 inside its unrotated rest direction (read `spherical`).
            Q = _rotation(n0[outer], x[outer] - c, wa[outer])
            n_rot = n0 @ Q.T
            return np.einsum("ij,ij->i", x - c - R * n_rot, n_rot)
    else:
        r = np.linalg.norm(x - wa @ x, axis=1)  # from the surface's centroid (area-weighted)
        outer = r >= _weighted_quantile(r, wa, 0.6)
        rounds = 3

        def residual(c, R, outer):  # distance from the outer sphere
            return np.linalg.norm(x - c, axis=1) - R
    for _ in range(rounds):
        c, R = fit_sphere(x[outer], wa[outer])
        resid = residual(c, R, outer)
        scale = 1.4826 * _weighted_quantile(np.abs(resid[outer]), wa[outer], 0.5) + 1e-12
        outer = np.abs(resid) < max(4 * scale, 1e-4)
    # delta: 8 outer-part scales, but at most 0.3 of the deepest inward motion (a mirrored cap moves
    # 2 s z inward, up to ~2 R): in deep states the outer part is no longer a sphere (dV/V 0.73 at
    # fvk 14930 on 2,562 vertices: scale 0.073 R, 8 scale = 0.58 R), and 8 scale would cut the
    # depression at the bottom of its rim, where the band below carries no ridge. Never below
    # 2 d/R (a deformation shallower than the shell's thickness is not a depression) or 0.02.
    deepest = -_weighted_quantile(resid, wa, 0.002)
    delta = max(0.02, 2.0 * d_over_r, min(8.0 * scale, 0.3 * deepest))
    dimple = resid < -delta
    none = ShapeObservation("spherical", 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), R)
    if dimple.sum() < 6 or wa[dimple].sum() < 0.002:
        return none
    # Connected components of the depressed region.
    e = edges[dimple[edges[:, 0]] & dimple[edges[:, 1]]]
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ncomp, labels = connected_components(adj, directed=False)
    counts = np.bincount(labels[dimple], minlength=ncomp)
    sizes = np.bincount(labels[dimple], weights=wa[dimple], minlength=ncomp)  # areas
    big = np.nonzero((counts >= 6) & (sizes >= 0.1 * sizes.max()))[0]
    n_dimples = len(big)
    main = labels == np.argmax(sizes)
    main &= dimple
    if n_dimples == 1:
        # The undeformed rest of the shell is centred opposite the depression: robust for any
        # depth (the depressed vertices' own centroid flips for caps deeper than ~60 deg).
        u = (x[~dimple] - c) / np.linalg.norm(x[~dimple] - c, axis=1, keepdims=True)
        axis = -(wa[~dimple, None] * u).sum(0)
    else:
        axis = _rim_plane_normal(x - c, edges, main, wa)
    axis, e1, e2 = axis_frame(axis)
    q = x - c
    z = q @ axis
    rho = np.hypot(q @ e1, q @ e2)
    phi = np.arctan2(q @ e2, q @ e1)
    # Several dimples: the main one's rim and W (the others' rims would mix into its azimuth bins).
    rim = _rim_curve(x, faces, edges, c, (axis, e1, e2), dimple if n_dimples == 1 else main, face_curvature)
    if rim is None:
        return none
    phi_bin, rho_bin, z_bin = rim
    th_bin = np.arctan2(rho_bin, z_bin)
    r_rim = float(rho_bin.mean())
    # Opening angle: the rim's mean polar angle (asin(r_rim / R) is ill-conditioned near the equator).
    theta = float(th_bin.mean())
    # Depth: from the undeformed sphere's pole (z = R) to the bottom of the depression.
    near_axis = main & (rho < 0.3 * max(r_rim, 1e-6))
    z_bottom = float(z[near_axis].min() if near_axis.any() else z[main].min())
    depth = (R - z_bottom) / R
    # W: the corners of the rim seen along the axis, the rim as its polar angle per azimuth (an
    # azimuthal-equidistant map: no foreshortening up to and past the equator).
    seeds = (main, outer & ~dimple)
    if face_curvature is not None:
        # Vertex mean curvature (mean over the faces around each vertex), in units of 1/R.
        vc = np.bincount(faces.ravel(), weights=np.repeat(face_curvature, 3), minlength=n)
        vc /= np.maximum(np.bincount(faces.ravel(), minlength=n), 1)
        outline = _depression_outline(x, edges, c, (axis, e1, e2), vc * R, CURVATURE_LEVELS, seeds, R)
    else:
        outline = _depression_outline(x, edges, c, (axis, e1, e2), resid / delta, [-f for f in OUTLINE_LEVELS],
                                      seeds, R)
    if outline is None:
        state = "multi" if n_dimples > 1 else "axisymmetric"
        return ShapeObservation(state, n_dimples, 0, 0, 0.0, 0.0, r_rim / R, theta, depth, tuple(axis), R)
    rc = count_rim_corners(outline[0], outline[1], noise_floor=outline[2])
    state = "multi" if n_dimples > 1 else ("polygonal" if rc.folds else "axisymmetric")
    width = NAN if face_curvature is None else ridge_width(x, faces, face_curvature, c, R, (axis, e1, e2),
                                                           phi_bin, th_bin)
    return ShapeObservation(
        state, n_dimples, rc.folds, rc.folds_candidate, _corner_snr(rc),
        _rim_convexity(rho_bin, z_bin, rc.folds_candidate), r_rim / R, theta, depth, tuple(axis), R,
        folds_sd=rc.folds_sd, p_polygonal=rc.p_polygonal, corner_azimuths=rc.corner_azimuths,
        ridge_width_over_r=width)


def ridge_width(x: np.ndarray, faces: np.ndarray, face_curvature: np.ndarray, c: np.ndarray, R: float,
                frame: tuple, phi_bin: np.ndarray, th_bin: np.ndarray) -> float:
    """The rim ridge's width, R-relative: the rms spread, across the rim, of the curvature in excess
    of the sphere's (the ridge turns the surface from the sphere onto the inverted cap; Pogorelov's
    ridge has the width sqrt(d R) up to a factor, Quilliet 2012 sec. 2). Per azimuth sector, the
    faces within RIDGE_WINDOW of the rim's polar angle theta_rim(phi) (the rim curve ``phi_bin``,
    ``th_bin``) are weighted by area x max(k R - 2, 0) (k: ``face_curvature``, 2/R on the sphere,
    negative on the cap; ``c``: the sphere's centre) and the weighted sd of their offsets across the rim taken; the width is the
    sectors' median. NaN where fewer than half the sectors have RIDGE_FACES_MIN convex faces. An
    unresolved ridge (one or two edges across) reads about the mesh's edge length: compare with it."""
    axis, e1, e2 = frame
    q = x[faces].mean(1) - c
    f_phi = np.arctan2(q @ e2, q @ e1)
    f_th = np.arctan2(np.hypot(q @ e1, q @ e2), q @ axis)
    order = np.argsort(phi_bin)
    ph, th = phi_bin[order], th_bin[order]
    rim_th = np.interp(f_phi, ph, th, period=2 * np.pi)
    # Offsets across the ridge, not along the meridian: where the rim runs obliquely to the azimuth
    # (a polygon's sides, d theta / d phi != 0) a meridian crosses it at a slant, longer by
    # sqrt(theta'^2 + sin^2 theta) / sin theta.
    dph = np.diff(np.concatenate([ph[-1:] - 2 * np.pi, ph, ph[:1] + 2 * np.pi]))
    slope_mid = np.diff(np.concatenate([th[-1:], th, th[:1]])) / dph
    slope = 0.5 * (slope_mid[:-1] + slope_mid[1:])
    f_slope = np.interp(f_phi, ph, slope, period=2 * np.pi)
    sin_th = np.sin(rim_th)
    off = (f_th - rim_th) * sin_th / np.sqrt(f_slope**2 + sin_th**2)
    w = face_areas(x, faces) * np.clip(face_curvature * R - 2.0, 0.0, None)
    near = (np.abs(off) < RIDGE_WINDOW) & (w > 0)
    sector = ((f_phi[near] + np.pi) / (2 * np.pi) * RIDGE_SECTORS).astype(int) % RIDGE_SECTORS
    off, w = off[near], w[near]
    count = np.bincount(sector, minlength=RIDGE_SECTORS)
    wsum = np.bincount(sector, weights=w, minlength=RIDGE_SECTORS)
    mean = np.bincount(sector, weights=w * off, minlength=RIDGE_SECTORS) / np.where(wsum > 0, wsum, 1.0)
    var = np.bincount(sector, weights=w * (off - mean[sector]) ** 2, minlength=RIDGE_SECTORS)
    ok = count >= RIDGE_FACES_MIN
    if ok.sum() < RIDGE_SECTORS / 2:
        return NAN
    return float(np.median(np.sqrt(var[ok] / wsum[ok])))


def _rim_plane_normal(q: np.ndarray, edges: np.ndarray, region: np.ndarray, wa: np.ndarray) -> np.ndarray:
    """Axis of a dimple among several: the normal of the plane fitted (area-weighted) to its boundary
    vertices (q: positions about the sphere centre), pointing away from the dimple's own vertices
    (the inverted cap hangs below its rim's plane, at any depth). The undeformed part is no longer
    opposite one dimple, and a deep dimple's centroid lies on the far side of the centre."""
    cut = region[edges[:, 0]] != region[edges[:, 1]]
    ring = np.zeros(len(q), bool)
    ring[edges[cut].ravel()] = True
    ring &= region
    w = wa[ring] / wa[ring].sum()
    centroid = w @ q[ring]
    d = q[ring] - centroid
    normal = np.linalg.eigh((w[:, None] * d).T @ d)[1][:, 0]  # smallest variance
    below = (wa[region] / wa[region].sum()) @ q[region] - centroid
    return normal if normal @ below <= 0 else -normal


def _corner_snr(rc: RimCorners) -> float:
    """Median prominence of the W most prominent corners over the rim's noise sd (0 without corners)."""
    if rc.folds_candidate == 0:
        return 0.0
    top = np.sort(np.asarray(rc.prominences))[::-1][:rc.folds_candidate]
    return float(np.median(top) / max(rc.noise, 1e-12))


def _rim_convexity(rho_bin: np.ndarray, z_bin: np.ndarray, m: int) -> float:
    """a_m m^2 / r_rim, a_m the rim's mode-m amplitude in the meridian plane, sqrt(a_rho^2 + a_z^2):
    a sine undulation of the rim seen face-on loses convexity above 1 (Quilliet 2012, sec. 4.1)."""
    if m == 0 or m >= len(rho_bin) // 2:
        return 0.0
    nb = len(rho_bin)
    a_m = np.hypot(np.abs(np.fft.rfft(rho_bin)[m]), np.abs(np.fft.rfft(z_bin)[m])) * 2 / nb
    return float(a_m * m**2 / rho_bin.mean())


def _component_containing(region: np.ndarray, seed: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The vertices of ``region`` connected (through region edges) to a vertex of ``seed & region``."""
    n = len(region)
    e = edges[region[edges[:, 0]] & region[edges[:, 1]]]
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    keep = np.unique(labels[seed & region])
    return region & np.isin(labels, keep)


def _outline_at(x, edges, c, frame, field, level, seeds, R, nb):
    """Radius r (PROJECTION_EXPONENT) of the point farthest from the axis per azimuth bin (NaN where
    empty) of the level set field = level
    between the component of {field < level} holding the depressed vertices and the component of
    {field >= level} holding the undeformed ones (``seeds``: the two masks; linear interpolation along
    the edges joining them), with the mean length and face-on radius of those edges. Choosing the
    boundary by its two sides, not by radius, keeps a deep state's inverted cap, whose bottom lies
    near the projection point, out of the outline."""
    axis, e1, e2 = frame
    a, b = edges[:, 0], edges[:, 1]
    inside = _component_containing(field < level, seeds[0], edges)
    outside = _component_containing(field >= level, seeds[1], edges)
    leave = (inside[a] & outside[b]) | (inside[b] & outside[a])
    ia, ib = a[leave], b[leave]
    if len(ia) < 8:
        return np.full(nb, np.nan), 0.0, 1.0
    t = np.clip((level - field[ia]) / (field[ib] - field[ia] + 1e-300), 0.0, 1.0)
    p = x[ia] + t[:, None] * (x[ib] - x[ia]) - c
    phi = np.arctan2(p @ e2, p @ e1)
    rho = np.hypot(p @ e1, p @ e2)
    r = rho / np.maximum((R + p @ axis) / (2 * R), 1e-6) ** PROJECTION_EXPONENT
    bins = ((phi + np.pi) / (2 * np.pi) * nb).astype(int) % nb
    # Per bin the point farthest from the axis: a deep state's inverted walls hang inside the rim
    # (smaller rho) but below it, where r = rho / (R + z) would put them outside.
    order = np.lexsort((rho, bins))
    last = order[np.r_[bins[order][1:] != bins[order][:-1], True]]
    out = np.full(nb, np.nan)
    out[bins[last]] = r[last]
    h = float(np.linalg.norm(x[ia] - x[ib], axis=1).mean())
    return out, h, float(rho.mean())


def _depression_outline(x, edges, c, frame, field, levels, seeds, R):
    """The depression's outline seen along the axis as (phi, r, noise floor) per azimuth bin, or None.

    The outline is the level set of a vertex field (the mean curvature: the inverted cap is concave,
    its rim convex, and the concave region's tips are the s-cones) at ``levels``, around the
    component below the level that holds the seed (the depressed vertices); per azimuth bin its
    outermost point. r = rho / ((R + z) / 2R)^PROJECTION_EXPONENT: between the face-on radius and the
    stereographic one from the undeformed pole's antipode (conformal; a chord between two s-cones
    maps inward, so straight rim sides keep their corners up to the equator). Each level's outline
    is normalised by its mean radius and the levels averaged (interpolation errors average out, the
    corners do not). Noise floor: a level set interpolated
    linearly along edges of length h on a surface of curvature ~1/R is misplaced by ~h^2 / R
    (EDGE_NOISE h^2 / R, relative to the face-on radius)."""
    nb = int(np.clip(np.count_nonzero(np.diff(seeds[0][edges], axis=1)) // 2, 16, 192))
    profiles, floors = [], []
    for level in levels:
        r, h, rho = _outline_at(x, edges, c, frame, field, level, seeds, R, nb)
        if np.count_nonzero(np.isfinite(r)) >= 8:
            profiles.append(r / np.nanmean(r))
            floors.append(EDGE_NOISE * h**2 / (R * rho))  # relative: dr / r = d rho / rho
    if not profiles:
        return None
    prof = np.array(profiles)
    counts = np.isfinite(prof).sum(0)
    ok = counts > 0
    stack = np.where(ok, np.nansum(prof, axis=0) / np.maximum(counts, 1), np.nan)
    phi = (np.arange(nb) + 0.5) * (2 * np.pi / nb) - np.pi
    return phi[ok], stack[ok], float(np.mean(floors))


def _rim_curve(x, faces, edges, c, frame, dimple, face_curvature):
    """The rim ridge as (phi, rho, z) per azimuth bin about the axis, or None.

    Band: the vertices within a few rings of the depressed region's boundary. Per azimuth bin the
    ridge is the band faces' mean position weighted by the squared (positive) mean curvature
    (without curvature, the band's mean position). It gives r_rim and theta_rim; the fold count
    uses the depression's outline instead (:func:`_depression_outline`)."""
    axis, e1, e2 = frame
    n = len(x)
    boundary = np.zeros(n, bool)
    cut = dimple[edges[:, 0]] != dimple[edges[:, 1]]
    boundary[edges[cut].ravel()] = True
    in_band = boundary.copy()

    def grow_ring():
        touched = in_band[edges[:, 0]] | in_band[edges[:, 1]]
        in_band[edges[touched].ravel()] = True

    for _ in range(2):  # grow by two rings: the fold ridge lies just inside the boundary
        grow_ring()
    nb = int(np.clip(boundary.sum(), 24, 192))
    for extra in range(7):
        band_faces = np.nonzero(in_band[faces].all(1))[0]
        fc = x[faces[band_faces]].mean(1) - c
        f_phi = np.arctan2(fc @ e2, fc @ e1)
        # Weights: face area (a refined band has more, smaller faces) times the squared convex curvature.
        w = face_areas(x, faces[band_faces])
        if face_curvature is not None:
            w = w * face_curvature[band_faces].clip(0) ** 2
        bins = ((f_phi + np.pi) / (2 * np.pi) * nb).astype(int) % nb
        wsum = np.bincount(bins, weights=w, minlength=nb)
        if (wsum > 0).sum() >= 8 or extra == 6:
            break
        # No positively curved face around the region's boundary: delta put it on the inner
        # slope of a deep depression, below the rim (10,242-vertex fvk 86390 state at dV/V 0.657:
        # delta 0.44 R, 14 of 1,462 band faces convex). Widen the band ring by ring (at most 6)
        # until it reaches the rim's ridge; until solver 0.6.1 such a state read `spherical`.
        grow_ring()
    ok = wsum > 0
    if ok.sum() < 8:
        return None
    f_rho = np.hypot(fc @ e1, fc @ e2)
    f_z = fc @ axis
    # The rim as a curve in the meridian planes, (rho, z) per azimuth: its face-on radius alone
    # hides an undulation near the equator, where the rim moves along z (d rho = cos(theta) R d theta).
    rho_bin = np.bincount(bins, weights=w * f_rho, minlength=nb)[ok] / wsum[ok]
    z_bin = np.bincount(bins, weights=w * f_z, minlength=nb)[ok] / wsum[ok]
    # Bin azimuths as circular means (a bin straddling -pi would average to 0).
    phi_bin = np.angle(np.bincount(bins, weights=w * np.cos(f_phi), minlength=nb)[ok]
                       + 1j * np.bincount(bins, weights=w * np.sin(f_phi), minlength=nb)[ok])
    return phi_bin, rho_bin, z_bin


@dataclass(frozen=True)
class SurfaceObservation:
    """Observables of one closed triangulated shell from any program (:func:`observe_surface`).

    Lengths in the input's units (``*_input``) and over the reference radius R0 (``*_over_r``).
    ``dv_source``: where V0 came from ("rest mesh", "radius", or "outer sphere": V0 = 4/3 pi R_fit^3
    with R_fit the sphere fitted to the undeformed part, which neglects that part's pre-buckling
    compression, ~3 DeltaP R (1 - nu) / (2 Y2D) in volume: < 1e-2 for fvk >= 1e3 at DeltaP ~ DeltaP_L).
    ``hinge_angle_max_deg`` / ``folded_edges`` (dihedral angles past 90 deg): how well the mesh
    resolves the shape (mesh.hinge_angles; docs/solver.md "Folded faces")."""

    vertices: int
    faces: int
    reference_radius_input: float
    dv_over_v: float
    dv_source: str
    state: str
    n_dimples: int
    folds: int
    folds_candidate: int
    fold_snr: float
    folds_sd: float
    p_polygonal: float
    rim_radius_over_r: float
    rim_angle_rad: float
    depth_over_r: float
    mean_edge_over_r: float
    hinge_angle_max_deg: float
    folded_edges: int


def observe_surface(x: np.ndarray, faces: np.ndarray, *, d_over_r: float = 0.0, x_rest: np.ndarray | None = None,
                    radius: float | None = None) -> SurfaceObservation:
    """State, W, rim and depth (:func:`observe_shape`, the observer of the solver and the tables)
    of a deflated shell given as any closed, outward-oriented triangle mesh, in any units and
    frame, with DeltaV/V = 1 - V / V0.

    V0 and the reference radius R0 (V0 = 4/3 pi R0^3) come from ``x_rest`` (the same mesh at rest,
    vertex for vertex: then the depressed region is also found materially, as in the solver), else
    from ``radius``, else from the sphere fitted to the undeformed part (see
    :class:`SurfaceObservation`). The shape is centred and scaled to R0 = 1 before observing (the
    observer's thresholds are in units of R). ``d_over_r``: the shell's d/R where known (a
    depression shallower than 2 d is not one); 0 leaves the observer's 0.02 R floor.
    """
    x = np.asarray(x, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    opposite, stencil, edges = connectivity(faces)
    volume = enclosed_volume(x, faces)
    if not volume > 0:
        raise ValueError("the mesh encloses no positive volume (faces oriented inward?)")

    centre = x.mean(0)
    # Mean curvature at the volume-equivalent radius; it scales as 1/length (rescaled below).
    rv = (3 * volume / (4 * np.pi)) ** (1 / 3)
    c_rv = bending.mean_curvature((x - centre) / rv, stencil, faces)
    if x_rest is not None:
        x_rest = np.asarray(x_rest, dtype=float)
        if x_rest.shape != x.shape:
            raise ValueError(f"rest mesh has {len(x_rest)} vertices, the shell {len(x)}")
        v0 = enclosed_volume(x_rest, faces)
        if not v0 > 0:
            raise ValueError("the rest mesh encloses no positive volume")
        r0, source = (3 * v0 / (4 * np.pi)) ** (1 / 3), "rest mesh"
    elif radius is not None:
        r0, source = float(radius), "radius"
    else:
        # First pass at the volume-equivalent radius, then rescale by the fitted outer sphere.
        first = observe_shape((x - centre) / rv, faces, edges, d_over_r=d_over_r, face_curvature=c_rv)
        r0, source = first.sphere_radius * rv, "outer sphere"
    xs = (x - centre) / r0
    xr = None if x_rest is None else (x_rest - x_rest.mean(0)) / r0
    ob = observe_shape(xs, faces, edges, d_over_r=d_over_r, face_curvature=c_rv * (r0 / rv), x_rest=xr)
    theta = hinge_angles(xs, faces, opposite)
    el = np.linalg.norm(xs[edges[:, 0]] - xs[edges[:, 1]], axis=1)
    return SurfaceObservation(
        vertices=len(x), faces=len(faces), reference_radius_input=float(r0),
        dv_over_v=float(1.0 - volume / (4.0 / 3.0 * np.pi * r0**3)), dv_source=source,
        state=ob.state, n_dimples=ob.n_dimples, folds=ob.folds, folds_candidate=ob.folds_candidate,
        fold_snr=ob.fold_snr, folds_sd=ob.folds_sd, p_polygonal=ob.p_polygonal,
        rim_radius_over_r=ob.rim_radius_over_r, rim_angle_rad=ob.rim_angle_rad, depth_over_r=ob.depth_over_r,
        mean_edge_over_r=float(el.mean()),
        hinge_angle_max_deg=float(np.degrees(theta.max())), folded_edges=folded_edge_count(theta),
    )
