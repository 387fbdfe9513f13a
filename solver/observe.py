"""Shape observables of a deflated shell (Quilliet 2012, secs. 4.1-4.2): state, dimple axis, rim,
depth, folds W.

Pure functions of the current positions and the mesh. Method:
- a sphere is fitted to the outer (undeformed) part; vertices well inside it form the
  depressed region (with the rest positions: moved inward along their rest normal by more
  than delta; without: r < R_fit - delta), split into connected components
  (several significant components: state ``multi``, reported, not hidden);
- the dimple axis points from the sphere centre away from the centroid of the undeformed part;
- the rim is the fold ridge around the depression: per azimuth, the centroid of the
  squared mean curvature over the faces of the band around the region's boundary.
  Its face-on radius is r_rim, its mean polar angle from the axis theta_rim; the rim outline
  is the ridge's position (rho, z) in the meridian plane per azimuth, whose mode amplitude
  a_W = sqrt(a_rho^2 + a_z^2) is tested below (face-on alone, a_rho = cos(theta) R a_theta
  vanishes as the rim nears the equator);
- W is the dominant azimuthal Fourier mode (m >= 2) of the depth undulation in an annulus
  inside the rim (folds run inwards from the s-cones); the depression is ``polygonal``
  when axisymmetry is lost (Quilliet 2012, sec. 4.1, first criterion): a mode W >= 3 (a
  polygon; m = 2 is an oval rim) stands out of both the interior spectrum and the rim
  outline's own noise floor (SNR > snr_threshold) with a rim amplitude a_W >= min_amplitude
  r_rim (1 %, the image module's floor as well). The paper's second criterion, convex
  zones of the rim seen face-on, is recorded as ``rim_convexity`` = a_W W^2 / r_rim (a sine
  undulation of the rim loses convexity above 1) but not required: on 10,242-vertex
  deflations (gamma 9330, nu 0.3) the W = 5 mode reaches SNR 25-40 and a_W/r_rim 3-4 % at
  dV/V 0.3-0.6, where the paper finds polygonal shapes with W_deflated = 5.1, while
  a_W W^2 / r_rim stays at 0.6-0.75.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .energy import bending
from .energy.volume import volume as enclosed_volume
from .mesh import axis_frame, connectivity, folded_edge_count, hinge_angles


@dataclass(frozen=True)
class ShapeObservation:
    state: str                      # spherical | axisymmetric | polygonal | multi
    n_dimples: int
    folds: int                      # W (0 unless polygonal)
    folds_candidate: int            # dominant mode even when not polygonal (diagnostic)
    fold_snr: float                 # peak / median of the interior spectrum
    rim_convexity: float            # a_W W^2 / r_rim (> 1: the rim outline has convex zones)
    rim_radius_over_r: float
    rim_angle_rad: float
    depth_over_r: float
    axis: tuple
    sphere_radius: float


def _fit_sphere(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic least-squares sphere: |p|^2 = 2 c.p + (R^2 - |c|^2)."""
    A = np.column_stack([2 * p, np.ones(len(p))])
    b = (p**2).sum(1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def _rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Proper rotation Q minimising sum |Q a_i - b_i|^2 (Kabsch: SVD of sum a_i b_i^T)."""
    U, _, Vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def observe_shape(x: np.ndarray, faces: np.ndarray, edges: np.ndarray, *, d_over_r: float,
                  face_curvature: np.ndarray | None = None, snr_threshold: float = 6.0,
                  min_amplitude: float = 0.01, x_rest: np.ndarray | None = None) -> ShapeObservation:
    """``x_rest``: the rest positions in the same (gauge-fixed) frame, when known.

    Without it the depressed region is geometric: r < R_fit - delta from the fitted outer
    sphere. That fails for deep depressions: an inverted cap mirrored through the plane
    z = 1 - h lies at r^2 = R^2 - 4 s (1 - h) R (s: the height the point was mirrored by), so as
    the rim nears the equator (h -> R) the cap approaches the outer sphere itself and the
    depression disappears (measured: procedural caps lost from 1.45 rad, a solver cup at
    gamma = 1.49e4 misread from dV/V 0.72). With ``x_rest`` the criterion is material: a vertex
    is depressed when it has moved inward along its rest normal n0 by more than delta relative to
    the outer sphere, (x - c - R Q n0) . Q n0 < -delta (Q: the outer part's rigid rotation); the
    mirrored point's inward motion is 2 s z, large at any depth. The outer sphere (c, R) is fitted to the non-depressed vertices (seeded
    by the least displaced 40 %); tangential sliding of the material changes the test only at
    second order."""
    n = len(x)
    if x_rest is not None:
        n0 = x_rest - x_rest.mean(0)
        n0 /= np.linalg.norm(n0, axis=1, keepdims=True)
        moved = np.linalg.norm(x - x_rest, axis=1)
        outer = moved <= np.quantile(moved, 0.4)
        rounds = 6

        def residual(c, R, outer):
            # Inward motion along the rest normal, relative to the outer sphere, after the rigid
            # rotation Q that best carries the outer part's rest directions onto its current ones
            # (Kabsch): the gauge pins three vertices, not the depression, so a deep state turns
            # as a whole (17-21 deg at dV/V 0.5-0.7 on 2,562-vertex runs at fvk 6.06e4), and a
            # turned point lies R t^2 / 2 inside its unrotated rest direction (read `spherical`).
            Q = _rotation(n0[outer], x[outer] - c)
            n_rot = n0 @ Q.T
            return np.einsum("ij,ij->i", x - c - R * n_rot, n_rot)
    else:
        r = np.linalg.norm(x - x.mean(0), axis=1)
        outer = r >= np.quantile(r, 0.6)
        rounds = 3

        def residual(c, R, outer):  # distance from the outer sphere
            return np.linalg.norm(x - c, axis=1) - R
    for _ in range(rounds):
        c, R = _fit_sphere(x[outer])
        resid = residual(c, R, outer)
        scale = 1.4826 * np.median(np.abs(resid[outer])) + 1e-12
        outer = np.abs(resid) < max(4 * scale, 1e-4)
    # delta: 8 outer-part scales, but at most 0.3 of the deepest inward motion (a mirrored cap moves
    # 2 s z inward, up to ~2 R): in deep states the outer part is no longer a sphere (dV/V 0.73 at
    # fvk 14930 on 2,562 vertices: scale 0.073 R, 8 scale = 0.58 R), and 8 scale would cut the
    # depression at the bottom of its rim, where the band below carries no ridge. Never below
    # 2 d/R (a deformation shallower than the shell's thickness is not a depression) or 0.02.
    deepest = float(-np.quantile(resid, 0.002))
    delta = max(0.02, 2.0 * d_over_r, min(8.0 * scale, 0.3 * deepest))
    dimple = resid < -delta
    none = ShapeObservation("spherical", 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), R)
    if dimple.sum() < max(6, 0.002 * n):
        return none
    # Connected components of the depressed region.
    e = edges[dimple[edges[:, 0]] & dimple[edges[:, 1]]]
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ncomp, labels = connected_components(adj, directed=False)
    sizes = np.bincount(labels[dimple], minlength=ncomp)
    big = np.nonzero(sizes >= max(6, 0.1 * sizes.max()))[0]
    n_dimples = len(big)
    main = labels == np.argmax(sizes)
    main &= dimple
    if n_dimples == 1:
        # The undeformed rest of the shell is centred opposite the depression: robust for any
        # depth (the depressed vertices' own centroid flips for caps deeper than ~60 deg).
        u = (x[~dimple] - c) / np.linalg.norm(x[~dimple] - c, axis=1, keepdims=True)
        axis = -u.mean(0)
    else:
        axis = (x[main] - c).mean(0)
    axis, e1, e2 = axis_frame(axis)
    q = x - c
    z = q @ axis
    rho = np.hypot(q @ e1, q @ e2)
    phi = np.arctan2(q @ e2, q @ e1)
    # Rim band: faces touching the region boundary and their neighbours' ring.
    boundary = np.zeros(n, bool)
    cut = dimple[edges[:, 0]] != dimple[edges[:, 1]]
    boundary[edges[cut].ravel()] = True
    in_band = boundary.copy()

    def grow_ring():
        touched = in_band[edges[:, 0]] | in_band[edges[:, 1]]
        in_band[edges[touched].ravel()] = True

    for _ in range(2):  # grow by two rings: the fold ridge lies just inside the boundary
        grow_ring()
    for extra in range(7):
        band_faces = np.nonzero(in_band[faces].all(1))[0]
        fc = x[faces[band_faces]].mean(1) - c
        f_rho = np.hypot(fc @ e1, fc @ e2)
        f_phi = np.arctan2(fc @ e2, fc @ e1)
        w = (np.ones(len(band_faces)) if face_curvature is None else face_curvature[band_faces].clip(0) ** 2)
        nb = int(np.clip(len(band_faces) // 12, 16, 96))
        bins = ((f_phi + np.pi) / (2 * np.pi) * nb).astype(int) % nb
        wsum = np.bincount(bins, weights=w, minlength=nb)
        if (wsum > 0).sum() >= 8 or extra == 6:
            break
        # No positively curved face around the region's boundary: delta put it on the inner
        # slope of a deep depression, below the rim (10,242-vertex fvk 86390 state at dV/V 0.657:
        # delta 0.44 R, 14 of 1,462 band faces convex). Widen the band ring by ring (at most 6)
        # until it reaches the rim's ridge; until solver 0.6.1 such a state read `spherical`.
        grow_ring()
    rho_bin = np.bincount(bins, weights=w * f_rho, minlength=nb) / np.maximum(wsum, 1e-300)
    # The rim as a curve in the meridian planes, (rho, z) per azimuth: its face-on radius alone
    # hides an undulation near the equator, where the rim moves along z (d rho = cos(theta) R d theta).
    f_z = fc @ axis
    z_bin = np.bincount(bins, weights=w * f_z, minlength=nb) / np.maximum(wsum, 1e-300)
    ok = wsum > 0
    if ok.sum() < 8:
        return none
    centers = (np.arange(nb) + 0.5) / nb * 2 * np.pi - np.pi
    rho_bin = np.interp(centers, centers[ok], rho_bin[ok], period=2 * np.pi)
    z_bin = np.interp(centers, centers[ok], z_bin[ok], period=2 * np.pi)
    th_bin = np.arctan2(rho_bin, z_bin)
    r_rim = float(rho_bin.mean())
    # Opening angle: the rim's mean polar angle (asin(r_rim / R) is ill-conditioned near the equator).
    theta = float(th_bin.mean())
    # Depth: from the undeformed sphere's pole (z = R) to the bottom of the depression.
    near_axis = main & (rho < 0.3 * max(r_rim, 1e-6))
    z_bottom = float(z[near_axis].min() if near_axis.any() else z[main].min())
    depth = (R - z_bottom) / R
    if n_dimples > 1:
        return ShapeObservation("multi", n_dimples, 0, 0, 0.0, 0.0, r_rim / R, theta, depth, tuple(axis), R)
    # Fold count: depth undulation inside the rim, against the axisymmetric mean profile.
    ann = main & (rho > 0.45 * r_rim) & (rho < 0.9 * r_rim)
    m_max = int(min(40, nb // 2 - 1))
    snr, m_star, conv, rel_amp = 0.0, 0, 0.0, 0.0
    if ann.sum() > 4 * m_max:
        nr = 12
        rb = np.clip(((rho[ann] / r_rim - 0.45) / 0.45 * nr).astype(int), 0, nr - 1)
        zmean = np.bincount(rb, weights=z[ann], minlength=nr) / np.maximum(np.bincount(rb, minlength=nr), 1)
        dz = z[ann] - zmean[rb]
        ms = np.arange(1, m_max + 1)
        spec = np.abs(np.exp(-1j * np.outer(ms, phi[ann])) @ dz) / ann.sum()
        cand = spec[1:]  # m >= 2 (m = 1 is a tilt of the axis estimate)
        k = int(np.argmax(cand))
        m_star = k + 2
        snr = float(cand[k] / (np.median(cand) + 1e-300))
        # Rim outline spectrum: the mode must stand out of the outline's own noise floor.
        # Amplitude of the rim's displacement in the meridian plane, sqrt(a_rho^2 + a_z^2): the
        # face-on amplitude for shallow rims, not suppressed near the equator.
        rim_spec = np.hypot(np.abs(np.fft.rfft(rho_bin)), np.abs(np.fft.rfft(z_bin))) * 2 / nb
        a_w = rim_spec[m_star] if m_star < len(rim_spec) else 0.0
        floor = np.median(rim_spec[2:m_max + 1]) + 1e-12 * r_rim
        snr = float(min(snr, a_w / floor))
        conv = float(a_w * m_star**2 / r_rim)
        rel_amp = float(a_w / r_rim)
    polygonal = m_star >= 3 and snr > snr_threshold and rel_amp >= min_amplitude
    return ShapeObservation("polygonal" if polygonal else "axisymmetric", 1, m_star if polygonal else 0,
                            m_star, snr, conv, r_rim / R, theta, depth, tuple(axis), R)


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
        fold_snr=ob.fold_snr, rim_radius_over_r=ob.rim_radius_over_r, rim_angle_rad=ob.rim_angle_rad,
        depth_over_r=ob.depth_over_r, mean_edge_over_r=float(el.mean()),
        hinge_angle_max_deg=float(np.degrees(theta.max())), folded_edges=folded_edge_count(theta),
    )
