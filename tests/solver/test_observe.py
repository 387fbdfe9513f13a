"""Shape observables on exact procedural shapes: a sphere, an inverted (mirrored) cap, and a
mirrored cap whose opening angle is modulated with W lobes (polygonal rim); the fold count W as the
rim's corners (solver/rim_corners.py) on them and on real deflations."""

import numpy as np
import pytest

from shellinfer.solver.energy import bending
from shellinfer.solver.mesh import build_reference
from shellinfer.solver.observe import observe_shape


@pytest.fixture(scope="module")
def geom():
    return build_reference(10242)


#: Ridge width of the procedural rims: a real rim is a ridge ~sqrt(d R) wide (0.1 R at d/R 0.01),
#: not a crease one edge wide whose discrete curvature is a mesh-scale spike.
RIDGE_WIDTH = 0.02


def _mirrored(x0, axis, theta0, W=0, amp=0.0, spin=0.3, width=RIDGE_WIDTH):
    """The cap beyond the opening angle theta0 (1 + amp cos W (phi - spin)) mirrored along the axis,
    its rim rounded over ``width`` (softplus; 0: a sharp crease)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    z = x0 @ axis
    phi = np.arctan2(x0 @ e2, x0 @ e1)
    theta_r = theta0 * (1 + amp * np.cos(W * (phi - spin)))
    zc = np.cos(theta_r)
    over = np.clip(z - zc, 0, None) if width == 0 else width * np.logaddexp(0.0, (z - zc) / width)
    return x0 - 2 * over[:, None] * axis[None, :]


def _observe(geom, x):
    c = bending.mean_curvature(x, geom.stencil, geom.faces)
    return observe_shape(x, geom.faces, geom.edges, d_over_r=0.01, face_curvature=c)


def test_sphere_is_spherical(geom):
    assert _observe(geom, geom.x0 * 0.97).state == "spherical"


@pytest.mark.parametrize("theta0", [0.6, 1.0, 1.3])
def test_axisymmetric_cap_geometry(geom, theta0):
    x = _mirrored(geom.x0, [0.2, -0.5, 0.8], theta0)
    ob = _observe(geom, x)
    assert ob.state == "axisymmetric" and ob.n_dimples == 1
    assert ob.rim_angle_rad == pytest.approx(theta0, abs=0.06)
    assert ob.depth_over_r == pytest.approx(2 * (1 - np.cos(theta0)), rel=0.05)
    assert np.dot(ob.axis, np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])) > 0.99


#: Most lobes read exactly on these caps at any orientation: over 16 random axes and spins
#: (docs/observe.md "Locally refined meshes") W 3-9 at 1.0 rad are exact, W 10-15 miss by one or two
#: on 1-3 of 16 (the mirror height's phi-dependence makes the caps' pole a W-fold cone whose ridges
#: cut the outline; the observer before the area weights missed as often); at 1.35 rad W 5 is
#: exact, W 8 one short on 1 of 16 (2 before).
EXACT_LOBES = 9
EXACT_LOBES_DEEP = 5


@pytest.mark.parametrize("W", range(3, 16))
def test_polygonal_cap_fold_count(geom, W):
    """W = 3..15 lobes (opening angle modulated by 6 %) on 10,242 vertices: exact up to EXACT_LOBES,
    within one fold above, and sure of it."""
    x = _mirrored(geom.x0, [0.7, 0.1, -0.7], 1.0, W=W, amp=0.06)
    ob = _observe(geom, x)
    assert ob.state == "polygonal"
    assert ob.folds_sd < 0.75 and ob.p_polygonal > 0.95
    if W <= EXACT_LOBES:
        assert ob.folds == W and len(ob.corner_azimuths) == W
    else:
        assert abs(ob.folds - W) <= 1


def test_two_dimples_are_reported(geom):
    x = _mirrored(geom.x0, [0, 0, 1], 0.5)
    x = _mirrored(x, [0, 0, -1], 0.5)
    ob = _observe(geom, x)
    assert ob.state == "multi" and ob.n_dimples == 2


@pytest.mark.parametrize("W,amp", [(2, 0.08), (6, 0.003)])
def test_oval_or_faint_undulation_is_not_polygonal(geom, W, amp):
    """Polygonal needs W >= 3 (m = 2 is an oval rim, not s-cones) and a rim amplitude of at
    least 1 % of its radius (opening angle modulation amp = 0.3 % gives ~0.2 %)."""
    x = _mirrored(geom.x0, [0.7, 0.1, -0.7], 1.0, W=W, amp=amp)
    ob = _observe(geom, x)
    assert ob.state == "axisymmetric"
    assert ob.folds == 0


def test_spherical_branch_ends_at_the_first_buckled_state():
    from types import SimpleNamespace

    from shellinfer.solver.deflate import on_spherical_branch

    rec = [SimpleNamespace(state=s) for s in ("spherical", "spherical", "axisymmetric", "polygonal", "spherical")]
    assert on_spherical_branch(rec[:2])
    assert not on_spherical_branch(rec[:3])
    # A deep state misread as spherical does not put the deflation back on the spherical branch.
    assert not on_spherical_branch(rec)
    assert not on_spherical_branch([])


@pytest.mark.parametrize("theta0,W,amp", [(t, W, a) for t in (1.35, 1.45, 1.52)
                                           for W, a in ((0, 0.0), (5, 0.04), (8, 0.03)) if not (t == 1.52 and W == 0)])
def test_deep_depression_with_rest_positions(geom, theta0, W, amp):
    """Opening angles 1.35-1.52 rad (a mirrored cap reaches dV/V 0.8 at ~1.40): the material
    criterion (inward motion along the rest normal) keeps the depression, the meridian-plane rim
    outline keeps W (face-on, the undulation vanishes near the equator)."""
    x = _mirrored(geom.x0, [0.7, 0.1, -0.7], theta0, W=W, amp=amp)
    c = bending.mean_curvature(x, geom.stencil, geom.faces)
    ob = observe_shape(x, geom.faces, geom.edges, d_over_r=0.01, face_curvature=c, x_rest=geom.x0)
    assert ob.state == ("polygonal" if W else "axisymmetric")
    assert ob.folds == W if W <= EXACT_LOBES_DEEP else abs(ob.folds - W) <= 1
    assert ob.rim_angle_rad == pytest.approx(theta0, abs=0.06)
    assert ob.depth_over_r == pytest.approx(2 * (1 - np.cos(theta0)), rel=0.1)


def test_axisymmetric_cap_past_the_range_is_flagged_uncertain(geom):
    """Known limit: an axisymmetric cap at 1.52 rad (dV/V 0.92, past the 0.8 the observer is built
    for) has an outline whose mesh-scale wiggles read as 3-4 corners; the count's sd says so."""
    x = _mirrored(geom.x0, [0.7, 0.1, -0.7], 1.52)
    c = bending.mean_curvature(x, geom.stencil, geom.faces)
    ob = observe_shape(x, geom.faces, geom.edges, d_over_r=0.01, face_curvature=c, x_rest=geom.x0)
    assert ob.folds == 0 or ob.folds_sd >= 0.5


def test_deep_depression_is_lost_without_rest_positions(geom):
    """The geometric criterion r < R_fit - delta: an inverted cap at 1.45 rad lies almost on the
    outer sphere (r^2 = R^2 - 4 s (1 - h) R) and the depression is lost (the old failure)."""
    x = _mirrored(geom.x0, [0.7, 0.1, -0.7], 1.45, width=0.0)
    assert _observe(geom, x).state == "spherical"


@pytest.mark.parametrize("turn_deg", [10.0, 30.0])
@pytest.mark.parametrize("theta0,W,amp", [(1.0, 5, 0.05), (1.45, 0, 0.0), (1.45, 8, 0.03)])
def test_material_criterion_survives_a_rigid_turn(geom, turn_deg, theta0, W, amp):
    """The gauge pins three vertices, not the depression, so a deep state turns as a whole
    (17-21 deg on 2,562-vertex runs at fvk 6.06e4, dV/V 0.5-0.7). A turned point lies R t^2 / 2
    inside its unrotated rest direction: before the outer part's rotation was fitted (Kabsch),
    a cap turned by 10 deg at 1.45 rad read `spherical`, and one turned by 30 deg at 1.0 rad too."""
    from scipy.spatial.transform import Rotation

    u = np.array([0.3, 0.9, 0.2]) / np.linalg.norm([0.3, 0.9, 0.2])
    Q = Rotation.from_rotvec(np.radians(turn_deg) * u).as_matrix()
    x = _mirrored(geom.x0, [0.7, 0.1, -0.7], theta0, W=W, amp=amp) @ Q.T + np.array([0.1, -0.2, 0.05])
    c = bending.mean_curvature(x, geom.stencil, geom.faces)
    ob = observe_shape(x, geom.faces, geom.edges, d_over_r=0.01, face_curvature=c, x_rest=geom.x0)
    assert ob.state == ("polygonal" if W else "axisymmetric") and ob.folds == W
    assert ob.rim_angle_rad == pytest.approx(theta0, abs=0.06)


@pytest.mark.parametrize("name,d_over_r,theta", [
    # turned by ~19 deg in the gauge frame: read `spherical` up to solver 0.5.0 (the rotation fit)
    ("fvk60600_nu0.5_v2562_cotangent_dv0.700.npz", 0.0122, (1.3, 1.6)),
    # outer part no longer spherical (residual scale 0.073 R, delta 0.58 R): read `spherical` in
    # solver 0.5.1 (delta now bounded by 0.3 of the deepest inward motion)
    ("fvk14930_nu0.5_v2562_dv0.726.npz", 0.0246, (1.4, 1.75)),
    # 10,242 vertices, delta 0.44 R left only 14 of 1,462 rim-band faces convex: read `spherical`
    # in solver 0.6.1 (the band now widens to the ridge); neighbours at 0.650 and 0.663 read an
    # oval depression at theta_rim 1.43 and 1.50, depth 1.53-1.54
    ("fvk86390_nu0.5_v10242_dv0.657.npz", 0.0102, (1.4, 1.55)),
])
def test_deep_solver_state_is_not_read_spherical(name, d_over_r, theta):
    """Real deep states (seed 0, nu 0.5, 2,562 or 10,242 vertices; vertices only, tests/data/solver_meshes/):
    fvk 6.06e4 with cotangent bending at dV/V 0.700, fvk 14930 (Koiter) at dV/V 0.726, fvk 86390 at 0.657. All are one
    depression (renders of the exported meshes); the shipped table's 14 deep `spherical` rows are
    this kind of failure."""
    from pathlib import Path

    data = Path(__file__).resolve().parents[1] / "data" / "solver_meshes"
    x = np.load(data / name)["vertices"].astype(float)
    g = build_reference(len(x))
    c = bending.mean_curvature(x, g.stencil, g.faces)
    ob = observe_shape(x, g.faces, g.edges, d_over_r=d_over_r, face_curvature=c, x_rest=g.x0)
    assert ob.state in ("axisymmetric", "polygonal") and ob.n_dimples == 1
    assert theta[0] < ob.rim_angle_rad < theta[1] and 1.4 < ob.depth_over_r < 1.8


@pytest.fixture(scope="module")
def geom_fine():
    return build_reference(40962)


def test_ridge_width_follows_the_crease_and_converges(geom, geom_fine):
    """observe.ridge_width on caps mirrored at 1.0 rad whose crease is rounded over w (softplus in z):
    it grows with w (by 1.6-1.8 per doubling: measured 0.030 -> 0.051 at w 0.04 -> 0.08, less than 2
    because the excess curvature on the cap's side is cut at zero), and a crease wider than a mesh edge
    reads the same on 10,242 and 40,962 vertices (1-4 %; 11 % at w 0.02, half an edge of 10,242)."""
    widths = (0.02, 0.04, 0.08)

    def read(g, w):
        return _observe(g, _mirrored(g.x0, [0.2, -0.5, 0.8], 1.0, width=w)).ridge_width_over_r

    coarse = np.array([read(geom, w) for w in widths])
    fine = np.array([read(geom_fine, w) for w in widths])
    assert np.all(np.isfinite(fine)) and np.all(np.diff(fine) > 0)
    assert np.all(fine[1:] / fine[:-1] > 1.4)
    assert np.allclose(coarse[1:], fine[1:], rtol=0.06)
