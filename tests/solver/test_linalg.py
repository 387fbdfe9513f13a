"""KKTSolver: numerical refactorisations reusing PARDISO's analysis give the same solutions
and inertia as fresh ones, and a solve from an older factorisation stays correct."""

import numpy as np
import pytest

from shellinfer.solver.linalg import HAVE_PARDISO, PARDISO_IPARM, BorderedPattern, KKTSolver
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSolver

pytestmark = pytest.mark.skipif(not HAVE_PARDISO, reason="pypardiso not installed")


def _dense(pat, a_data, g, mu, m):
    K = pat.assemble_upper(a_data, g, mu).toarray()
    return np.triu(K) + np.triu(K, 1).T


def _perturbed_system(seed: int, shrink: float, lam: float):
    """A shrunk, seeded-noisy 642-vertex sphere (fvk 9330, nu 0.3): its Newton solver, generator,
    volume gradient and the Hessian data A = H_E - lam H_V over the fixed pattern."""
    m = build_model(Material(9330, 0.3), 642)
    solver = NewtonSolver(m)
    rng = np.random.default_rng(seed)
    x = m.geometry.x0 * shrink + 0.002 * rng.standard_normal(m.geometry.x0.shape)
    E, gE, V, gV, HE, HV = m.derivatives(x)
    return m, solver, rng, gV, HE.data - lam * HV.data


def test_reused_analysis_matches_dense_solves():
    m, solver, rng, gV, a = _perturbed_system(seed=1, shrink=0.97, lam=0.3)
    pat = BorderedPattern(m.geometry.hess_indptr, m.geometry.hess_indices, solver.pinned)
    kkt = KKTSolver(pat, analyse_every=10)
    b = rng.standard_normal(m.n_dof + 1)
    b[solver.pinned] = 0.0
    solves = []
    for mu in (0.0, 5.0, 50.0):
        solve, n_neg = kkt.factor(a, gV, mu)
        D = _dense(pat, a, gV, mu, m)
        ref = np.linalg.solve(D, b)
        np.testing.assert_allclose(solve(b), ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
        assert n_neg == int((np.linalg.eigvalsh(D) < 0).sum())
        solves.append((solve, ref))
    assert kkt.analyses == 1 and kkt.factorizations == 3
    # The first solve no longer matches PARDISO's factors: it refactorises its own matrix.
    solve0, ref0 = solves[0]
    np.testing.assert_allclose(solve0(b), ref0, rtol=1e-8, atol=1e-10 * np.abs(ref0).max())
    assert kkt.factorizations == 4
    kkt.reanalyse()
    kkt.factor(a, gV, 1.0)
    assert kkt.analyses == 2


def test_repeated_factorisations_agree_bitwise():
    """MKL_CBWR (set by linalg.py): the threaded factorisation is repeatable, so a seeded run is
    (measured with MKL_CBWR unset, 2,562 vertices, two threads: 8.5e-16 apart in 8 of 8 processes;
    with any value set, even OFF, bitwise equal in all 14 tried)."""
    m = build_model(Material(60600, 0.5), 2562)
    solver = NewtonSolver(m)
    rng = np.random.default_rng(0)
    x = m.geometry.x0 * 0.9 + 1e-3 * rng.standard_normal(m.geometry.x0.shape)
    E, gE, V, gV, HE, HV = m.derivatives(x)
    a = HE.data - 0.5 * HV.data
    b = np.concatenate([gE.ravel(), [0.0]])
    sols = [solver.kkt.factor(a, gV.reshape(-1, 1), 1.0)[0](b) for _ in range(6)]
    assert all(np.array_equal(s, sols[0]) for s in sols[1:])


def test_pardiso_runs_with_the_parameters_set():
    """PARDISO reads its iparm only when iparm(1) = 1; with iparm(1) = 0 (up to solver 0.9.0) it
    replaced the matching, scaling and 4 refinement steps set by KKTSolver with its defaults (2
    refinement steps per solve, read back after a factorisation). Now what runs is PARDISO_IPARM:
    a solve does no iterative refinement (iparm(7), the steps done, is 0) and is still exact."""
    m, solver, rng, gV, a = _perturbed_system(seed=2, shrink=0.98, lam=0.2)
    kkt = solver.kkt
    solve, n_neg = kkt.factor(a, gV, 0.0)
    b = rng.standard_normal(m.n_dof + 1)
    b[solver.pinned] = 0.0
    sol = solve(b)
    iparm = kkt._pardiso.iparm
    for i, value in PARDISO_IPARM.items():
        assert iparm[i - 1] == value, f"iparm({i})"
    assert iparm[6] == 0  # refinement steps performed
    D = _dense(kkt.pattern, a, gV, 0.0, m)
    ref = np.linalg.solve(D, b)
    np.testing.assert_allclose(sol, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
    assert n_neg == int((np.linalg.eigvalsh(D) < 0).sum())
