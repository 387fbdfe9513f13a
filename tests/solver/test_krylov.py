"""krylov.gmres: the Newton system at one state solved with another state's LDL^T factorisation as
preconditioner reaches the direct solution in a few iterations; it reports failure (not a wrong
answer) when the iteration bound is too small; and the preconditioner solve leaves the factorisation
it used current and its own solves exact."""

import numpy as np
import pytest

from shellinfer.solver import krylov
from shellinfer.solver.linalg import HAVE_PARDISO
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSolver

pytestmark = pytest.mark.skipif(not HAVE_PARDISO, reason="pypardiso not installed")


def _system(m, solver, x, lam):
    E, gE, V, gV, HE, HV = m.derivatives(x)
    return HE.data - lam * HV.data, gV.reshape(-1, 1), gE.ravel()


def test_gmres_on_an_earlier_factorisation_matches_the_direct_solve():
    m = build_model(Material(9330, 0.3), 642)
    solver = NewtonSolver(m)
    rng = np.random.default_rng(2)
    x0 = m.geometry.x0 * 0.97
    x1 = x0 + 2e-3 * m.geometry.mean_edge_length * rng.standard_normal(x0.shape)  # a creeping step
    a0, g0, _ = _system(m, solver, x0, 0.3)
    a1, g1, gE1 = _system(m, solver, x1, 0.31)
    kkt = solver.kkt
    b = np.concatenate([-gE1, [1e-3]])
    b[solver.pinned] = 0.0
    direct, _ = kkt.factor(a1, g1, 0.0)
    ref = direct(b)
    pre, n_neg = kkt.factor(a0, g0, 0.0)
    matvec = krylov.symmetric_matvec(kkt.pattern.assemble_upper(a1, g1, 0.0))
    out = krylov.gmres(matvec, pre.precondition, b, 1e-8, 30)
    assert out.converged and out.rel_residual <= 1e-8 and out.iterations < 30
    np.testing.assert_allclose(out.x, ref, rtol=0, atol=1e-6 * np.abs(ref).max())
    assert pre.is_current() and not direct.is_current()
    # Too few iterations for that tolerance: reported as not converged.
    short = krylov.gmres(matvec, pre.precondition, b, 1e-14, 1)
    assert not short.converged and short.iterations == 1 and short.rel_residual > 1e-14
    # The factorisation's own solve (with refinement) is unchanged by the preconditioner solves.
    np.testing.assert_allclose(matvec(direct(b)), b, rtol=0, atol=1e-8 * np.abs(b).max())


def test_symmetric_matvec_is_the_full_matrix():
    m = build_model(Material(9330, 0.3), 162)
    solver = NewtonSolver(m)
    a, g, _ = _system(m, solver, m.geometry.x0 * 0.98, 0.2)
    K = solver.kkt.pattern.assemble_upper(a, g, 0.5)
    D = K.toarray()
    D = np.triu(D) + np.triu(D, 1).T
    v = np.random.default_rng(0).standard_normal(D.shape[0])
    np.testing.assert_allclose(krylov.symmetric_matvec(K)(v), D @ v, rtol=1e-12, atol=1e-12 * np.abs(D @ v).max())
