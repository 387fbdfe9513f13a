"""Mesh-resolution diagnostics (solver 0.7.2): hinge angles, and Newton's guards against a
factorisation made singular by faces folded flat or nearly singular steps."""

import logging

import numpy as np
import pytest

from shellinfer.solver import Material
from shellinfer.solver.mesh import _opposite_vertices, build_reference, hinge_angles
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSettings, NewtonSolver


def _polyhedron(x, faces):
    x = np.asarray(x, float)
    faces = np.asarray(faces)
    # Outward orientation, as the icosphere's.
    c = x.mean(axis=0)
    for k, f in enumerate(faces):
        if np.cross(x[f[1]] - x[f[0]], x[f[2]] - x[f[0]]) @ (x[f[0]] - c) < 0:
            faces[k] = f[::-1]
    return x, faces, _opposite_vertices(faces)


@pytest.mark.parametrize("name, x, faces, angle", [
    # Turning angle = pi - interior dihedral: tetrahedron arccos(-1/3), octahedron arccos(1/3).
    ("tetrahedron", [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]],
     [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], np.arccos(-1 / 3)),
    ("octahedron", [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
     [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.arccos(1 / 3)),
])
def test_hinge_angles_of_regular_polyhedra(name, x, faces, angle):
    x, faces, opp = _polyhedron(x, faces)
    assert hinge_angles(x, faces, opp) == pytest.approx(np.full(faces.shape, angle), abs=1e-12)


def _folded_pair(g):
    """Rest icosphere with one neighbour vertex moved so that its face lies flat on face 0."""
    x = g.x0.copy()
    a, b, c, y = g.faces[0, 1], g.faces[0, 2], g.faces[0, 0], g.opposite[0, 0]
    u = (x[b] - x[a]) / np.linalg.norm(x[b] - x[a])
    foot = lambda q: x[a] + ((q - x[a]) @ u) * u  # noqa: E731
    perp_c, perp_y = x[c] - foot(x[c]), x[y] - foot(x[y])
    x[y] = foot(x[y]) + perp_c / np.linalg.norm(perp_c) * np.linalg.norm(perp_y)
    return x


def test_rest_sphere_hinges_are_small_and_a_folded_pair_reads_pi():
    g = build_reference(642)
    theta = hinge_angles(g.x0, g.faces, g.opposite)
    # Turning angle ~ the distance of face centroids over R, edge / sqrt(3) (edge 0.15 R at 642 vertices).
    assert 0.3 * g.mean_edge_length < theta.min() and theta.max() < 0.8 * g.mean_edge_length
    folded = hinge_angles(_folded_pair(g), g.faces, g.opposite)
    assert np.degrees(folded[0, 0]) == pytest.approx(180.0, abs=1e-6)
    assert np.count_nonzero(folded > np.pi - 1e-6) == 2  # the one edge, seen from both faces


def test_a_transient_flat_fold_relaxes_and_a_persistent_one_ends_the_attempt(caplog):
    """At fvk 2000 the stretching of the moved vertex's faces unfolds the pair within a few
    iterations: the default guard (10 consecutive flat iterations) leaves that solve alone. With a
    guard that counts every hinge as flat, the attempt stops after the set count, unconverged."""
    model = build_model(Material(2000, 0.3), 642)
    v_t = model.volume0 * 0.99
    solver = NewtonSolver(model)
    x = solver.project(_folded_pair(model.geometry), v_t)
    eq = solver.solve(x, v_t, np.random.default_rng(0))
    assert eq.converged and eq.stable
    assert hinge_angles(eq.x, model.geometry.faces, model.geometry.opposite).max() < np.radians(20)

    strict = NewtonSolver(model, NewtonSettings(flat_fold_deg=0.0, flat_fold_iterations=3))
    with caplog.at_level(logging.INFO, logger="shellinfer.solver.newton"):
        eq = strict.solve(x, v_t, np.random.default_rng(0))
    assert not eq.converged and eq.iterations == 3
    assert "faces folded flat" in caplog.text


def test_no_long_step_is_taken_without_an_energy_check(monkeypatch):
    """Until 0.7.2 a Newton step whose line search found no descent was taken whole (meant for
    round-off near convergence); with a near-singular factorisation that jump can be many edges
    (fvk 86390: the energy rose from ~200 to 5.8e4 kappa in one attempt). Now such a step is
    taken only when it moves no vertex more than ``unchecked_step_edges``; a longer one ends the
    attempt. Here every line search is made to fail, from a start ~2 edges away from equilibrium."""
    model = build_model(Material(2000, 0.3), 642)
    h = model.geometry.mean_edge_length
    v_t = model.volume0 * 0.99
    rng = np.random.default_rng(3)
    x0 = model.geometry.x0 * (1 + 2.0 * h * rng.uniform(-1, 1, (len(model.geometry.x0), 1)))
    solver = NewtonSolver(model)
    x0 = solver.project(x0, v_t)
    monkeypatch.setattr(NewtonSolver, "_damped_step", lambda self, x, d, v, trust: (x, trust, False))
    eq = solver.solve(x0, v_t, np.random.default_rng(0))
    assert not eq.converged
    moved = np.linalg.norm(eq.x - x0, axis=1).max()
    assert moved <= solver.settings.unchecked_step_edges * h * (1 + 1e-9)


def test_a_run_can_end_at_its_first_folded_state_and_resume_past_it(tmp_path):
    """stop_when_folded (table runs): the run ends at its first equilibrium with folded edges; the
    flag is not part of the checkpoint's fingerprint (it only says where to stop, like dv_max), so
    the same run resumes past that state without it, with the same equilibria up to there.
    A 162-vertex shell at fvk 2e5 folds at dV/V ~0.13 (measured: one edge at 110 deg)."""
    from shellinfer.solver import simulate

    kw = dict(vertices=162, dv_max=0.3, out_dir=tmp_path, mesh_dv=(), final_mesh=False, checkpoint_every_s=0)
    first = simulate(2e5, 0.5, stop_when_folded=True, **kw)
    df = first.trajectory
    assert first.summary["stop_reason"].startswith("faces folded at dV/V")
    assert df["folded_edges"].iloc[-1] > 0 and (df["folded_edges"].iloc[:-1] == 0).all()
    assert df["dv_over_v"].iloc[-1] < 0.3
    assert first.summary["settings"]["stop_when_folded"] is True
    again = simulate(2e5, 0.5, stop_when_folded=True, resume=True, **kw)  # stops where it stood
    assert len(again.trajectory) == len(df)
    on = simulate(2e5, 0.5, stop_when_folded=False, resume=True, **kw)
    assert on.summary["stop_reason"] == "reached dv_max"
    assert np.allclose(on.trajectory["pressure_over_landau"].iloc[:len(df)], df["pressure_over_landau"])
