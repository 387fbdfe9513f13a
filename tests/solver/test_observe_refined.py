"""The mesh observer on locally refined meshes (solver/refine.py: vertices crowded into the dimple):
the reading must be that of the surface, not of the vertex density (docs/observe.md "Locally
refined meshes")."""

from pathlib import Path

import numpy as np
import pytest

from shellinfer.solver.energy import bending
from shellinfer.solver.mesh import build_reference
from shellinfer.solver.observe import observe_shape
from shellinfer.solver.refine import adaptive_mesh, mark_band, refine

DATA = Path(__file__).resolve().parents[1] / "data" / "solver_meshes"
AXIS = np.array([0.7, 0.1, -0.7]) / np.linalg.norm([0.7, 0.1, -0.7])


def _mirrored(x0, axis, theta0, W=0, amp=0.0, spin=0.3, width=0.02):
    """The cap beyond the opening angle theta0 (1 + amp cos W (phi - spin)) mirrored along the axis,
    its rim rounded over ``width`` (softplus), as in test_observe.py."""
    e1 = np.cross(axis, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    z = x0 @ axis
    zc = np.cos(theta0 * (1 + amp * np.cos(W * (np.arctan2(x0 @ e2, x0 @ e1) - spin))))
    return x0 - 2 * (width * np.logaddexp(0.0, (z - zc) / width))[:, None] * axis[None, :]


@pytest.fixture(scope="module")
def chain():
    """The 2,562-vertex icosphere and two levels refined inside polar angle 1.3 rad about AXIS
    (2,562 / 5,499 / 17,088 vertices: the dimple's faces 4 and 16 times smaller than the rest)."""
    meshes = [adaptive_mesh(build_reference(2562))]
    for _ in range(2):
        meshes.append(refine(meshes[-1], mark_band(meshes[-1].geometry, AXIS, 0.0, 1.3)).fine)
    return [m.geometry for m in meshes]


def _observe(g, x, rest):
    c = bending.mean_curvature(x, g.stencil, g.faces)
    return observe_shape(x, g.faces, g.edges, d_over_r=0.01, face_curvature=c, x_rest=g.x0 if rest else None)


@pytest.mark.parametrize("rest", [False, True])
@pytest.mark.parametrize("theta0,W,amp", [(0.9, 0, 0.0), (0.9, 5, 0.06), (1.2, 6, 0.05)])
def test_the_same_cap_reads_the_same_on_refined_meshes(chain, theta0, W, amp, rest):
    """A mirrored cap on the uniform mesh and on the two refined ones: the same state, W, axis, rim
    angle and depth (before the area weights the refined meshes' counted vertices outvoted the
    undeformed part: the axis flipped, rim 2.2 rad for 0.94, depth 1.28 for 0.76)."""
    obs = [_observe(g, _mirrored(g.x0, AXIS, theta0, W, amp), rest) for g in chain]
    coarse = obs[0]
    assert coarse.state == ("polygonal" if W else "axisymmetric")
    for ob in obs[1:]:
        assert (ob.state, ob.folds) == ("polygonal" if W else "axisymmetric", W)
        assert np.dot(ob.axis, AXIS) > np.cos(np.radians(2.0))
        assert ob.rim_angle_rad == pytest.approx(coarse.rim_angle_rad, abs=0.03)
        assert ob.depth_over_r == pytest.approx(coarse.depth_over_r, abs=0.03)


def test_refined_solver_state_reads_the_hexagon_seen():
    """Level 1 of the resolved-W study (benchmarks/resolved_w.py: the fvk 6.06e4, nu 0.5 state at
    dV/V 0.6 refined once in its dimple and relaxed, 6,410 vertices, 2,356 of the 5,120 coarse faces
    marked): a hexagon with six s-cones on the render along its axis. Before the area weights the
    observer read W 4 along a wrong axis (rim 2.50 rad) with the rest mesh, W 3 without."""
    d = np.load(DATA / "fvk60600_nu0.5_dv0.6_refined_v6410.npz")
    coarse = adaptive_mesh(build_reference(2562))
    g = refine(coarse, np.unpackbits(d["marked"], count=len(coarse.geometry.faces)).astype(bool)).fine.geometry
    assert g.n_vertices == len(d["x"]) == 6410
    with_rest, without = _observe(g, d["x"], True), _observe(g, d["x"], False)
    for ob in (with_rest, without):
        assert (ob.state, ob.folds) == ("polygonal", 6) and ob.p_polygonal > 0.95
    assert np.dot(with_rest.axis, without.axis) > np.cos(np.radians(3.0))
    assert with_rest.rim_angle_rad == pytest.approx(without.rim_angle_rad, abs=0.05)
    assert with_rest.depth_over_r == pytest.approx(without.depth_over_r, abs=0.05)
