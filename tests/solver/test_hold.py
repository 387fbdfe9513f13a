"""The dimple-position constraints (newton.py ``hold_dimple``) and the k-column bordered
system they need: the assembled bordered matrix equals the dense one, a held equilibrium
keeps the constraints, its inertia is k = 3 when stable, and the holding force is small
next to the pressure (it only replaces the icosphere's lattice force on the dimple)."""

import numpy as np
import pytest
import scipy.sparse as sp

from shellinfer.solver.deflate import mirror_buckled
from shellinfer.solver.linalg import BorderedPattern
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import Continuation, NewtonSolver, find_equilibrium


def test_bordered_pattern_with_three_columns_matches_dense():
    rng = np.random.default_rng(3)
    n = 30
    M = sp.random(n, n, density=0.2, random_state=4) + sp.identity(n)
    M = (M + M.T).tocsc()
    M.sort_indices()
    pinned = np.array([0, 7])
    pat = BorderedPattern(M.indptr, M.indices, pinned, k=3)
    G = rng.standard_normal((n, 3))
    mu = 0.3
    K = pat.assemble_upper(M.data, G, mu).toarray()
    full = np.triu(K) + np.triu(K, 1).T
    A = M.toarray() + mu * np.eye(n)
    A[pinned, :] = 0.0
    A[:, pinned] = 0.0
    A[pinned, pinned] = 1.0
    Gp = G.copy()
    Gp[pinned] = 0.0
    ref = np.block([[A, Gp], [Gp.T, np.zeros((3, 3))]])
    np.testing.assert_allclose(full, ref, atol=1e-14)
    with pytest.raises(ValueError):
        pat.assemble_upper(M.data, G[:, :1], mu)


def test_held_buckled_equilibrium():
    mat = Material(9330, 0.5)
    m = build_model(mat, 2562)
    solver = NewtonSolver(m)
    rng = np.random.default_rng(0)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    v_t = m.volume0 * (1 - 0.06)
    x = m.project_volume(mirror_buckled(m, v_t, axis), v_t)
    hold = solver.hold_at(x, axis)
    C, targets = solver.hold_columns(hold.axis), hold.targets
    np.testing.assert_allclose(C.T @ solver.project(x, v_t, hold).ravel(), targets, atol=1e-10)
    # A rigid translation leaves the constraints unchanged (translation invariant).
    np.testing.assert_allclose(C.T @ (x + np.array([0.1, -0.2, 0.05])).ravel(), targets, atol=1e-10)
    eq, cont = find_equilibrium(solver, x, v_t, Continuation(hold=hold), rng)
    assert eq.converged and eq.stable
    assert eq.n_negative == 3 and cont.hold is hold and cont.predictor_for(eq.x) is not None
    np.testing.assert_allclose(C.T @ eq.x.ravel(), targets, atol=1e-8)
    assert m.volume(eq.x) == pytest.approx(v_t, rel=1e-9)
    p = -eq.lam / mat.landau_pressure
    assert 0.05 < p < 0.4
    assert eq.hold_force < 0.05 * p
    # The dimple stays centred on its axis: the most depressed material point is near it.
    depth = 1.0 - np.linalg.norm(eq.x - eq.x.mean(0), axis=1)
    deepest = m.geometry.x0[np.argmax(depth)]
    assert deepest @ axis > 0.97
    # Releasing the hold forgets what referred to the held constraint set (the predictor's k = 3).
    free = cont.with_hold(None)
    assert free.hold is None and free.predictor is None and free.mu_pd is None
