"""The hand-written compiled kernels: the unit normal and the midedge hinge scalars against
finite differences and against stored values of the sympy-generated kernels they replaced.

tests/data/kernel_reference.npz holds, for 120 hinges X = [x, p, q, y] (40 random, 40 from
the rest 642-vertex icosphere, 40 from a randomly deformed one), the value, gradient and upper
Hessian triangle (np.triu_indices(12) order) of both hinge forms, as computed by the generated
kernels of commit c2c578b (solver/energy/_midedge_numba.py, _midedge_tan_numba.py).
"""

from pathlib import Path

import numpy as np
import pytest

from shellinfer.solver.energy import _hinge_kernels as hk
from shellinfer.solver.energy import bending
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "kernel_reference.npz"
FORMS = {"sin": hk.SIN, "tan": hk.TAN}
IU12 = np.triu_indices(12)


@pytest.fixture(scope="module")
def ref():
    return dict(np.load(REFERENCE))


def _row_rel(a, b):
    """Largest difference of each row, relative to the row's largest reference entry."""
    a, b = a.reshape(len(a), -1), b.reshape(len(b), -1)
    return np.abs(a - b).max(axis=1) / np.abs(b).max(axis=1)


def _run(X, form):
    n = len(X)
    s, g, h = np.empty(n), np.empty((n, 12)), np.empty((n, 12, 12))
    hk.hinge_kernel(np.ascontiguousarray(X), form, s, g, h)
    return s, g, h


@pytest.mark.parametrize("name", FORMS)
def test_hinge_kernel_matches_the_generated_kernels(ref, name):
    """Equal to rounding; the loosest rows are random hinges folded almost flat (|n_f + n_g|^2
    down to 3.5e-4), whose derivatives are ill-conditioned in either formulation."""
    s, g, h = _run(ref["X"], FORMS[name])
    assert np.abs(s - ref[f"{name}_s"]).max() <= 1e-13 * np.abs(ref[f"{name}_s"]).max()
    assert _row_rel(g, ref[f"{name}_g"]).max() < 1e-11
    assert _row_rel(h[:, IU12[0], IU12[1]], ref[f"{name}_h"]).max() < 1e-9
    on_mesh = slice(40, None)  # the icosphere rows: well-conditioned, a few ulps
    assert _row_rel(g[on_mesh], ref[f"{name}_g"][on_mesh]).max() < 1e-14
    assert _row_rel(h[on_mesh, IU12[0], IU12[1]], ref[f"{name}_h"][on_mesh]).max() < 1e-13
    assert np.array_equal(h, h.transpose(0, 2, 1))


@pytest.mark.parametrize("name", FORMS)
def test_gradient_kernel_matches_the_full_kernel(ref, name):
    X = np.ascontiguousarray(ref["X"])
    s, g, _ = _run(X, FORMS[name])
    s2, g2 = np.empty(len(X)), np.empty((len(X), 12))
    hk.hinge_kernel_grad(X, FORMS[name], s2, g2)
    assert np.array_equal(s, s2)
    assert _row_rel(g2, g).max() < 1e-12


def test_unit_normal_derivatives_match_finite_differences():
    rng = np.random.default_rng(3)
    eps = 1e-6
    for _ in range(10):
        X = rng.standard_normal(9)
        nh, J, Jn, alpha = np.empty(3), np.empty((3, 9)), np.empty((3, 9)), np.empty(9)
        hk.unit_normal(X, 0, 1, 2, nh, J, Jn, alpha)
        H = np.empty((3, 9, 9))
        hk.unit_normal_hessian(X, 0, 1, 2, H)
        n = np.cross(X[3:6] - X[0:3], X[6:9] - X[0:3])
        assert np.allclose(nh, n / np.linalg.norm(n), rtol=0, atol=1e-15)
        Jfd, Hfd = np.empty((3, 9)), np.empty((3, 9, 9))
        for u in range(9):
            dX = np.zeros(9)
            dX[u] = eps
            Jp, Jm = np.empty((3, 9)), np.empty((3, 9))
            np_, nm = np.empty(3), np.empty(3)
            hk.unit_normal(X + dX, 0, 1, 2, np_, Jp, np.empty((3, 9)), np.empty(9))
            hk.unit_normal(X - dX, 0, 1, 2, nm, Jm, np.empty((3, 9)), np.empty(9))
            Jfd[:, u] = (np_ - nm) / (2 * eps)
            Hfd[:, :, u] = (Jp - Jm) / (2 * eps)
        assert np.abs(J - Jfd).max() < 1e-7 * np.abs(J).max()
        assert np.abs(H - Hfd).max() < 1e-6 * np.abs(H).max()
        assert np.array_equal(H, H.transpose(0, 2, 1))


@pytest.mark.parametrize("name", FORMS)
def test_hinge_kernel_matches_finite_differences(name):
    rng = np.random.default_rng(4)
    X = rng.standard_normal((20, 12))
    s, g, h = _run(X, FORMS[name])
    eps = 1e-6
    for u in range(12):
        dX = np.zeros(12)
        dX[u] = eps
        sp, gp, _ = _run(X + dX, FORMS[name])
        sm, gm, _ = _run(X - dX, FORMS[name])
        assert np.allclose((sp - sm) / (2 * eps), g[:, u], rtol=1e-6, atol=1e-7 * np.abs(g).max())
        assert np.allclose((gp - gm) / (2 * eps), h[:, :, u], rtol=1e-5, atol=1e-6 * np.abs(h).max())


def test_gradient_kernel_and_threaded_chunks_match_the_serial_kernel(monkeypatch):
    """The Hessian-free midedge kernel gives the full kernel's s and gradient, and cutting the
    hinges into per-thread chunks (here forced to 3) changes no bit of s, gradient or Hessian."""
    m = build_model(Material(fvk=2.0e4, poisson=0.3), 2562)
    rng = np.random.default_rng(4)
    x0 = m.geometry.x0
    x = x0 * (1 + 0.04 * rng.standard_normal((len(x0), 1))) + 0.02 * rng.standard_normal(x0.shape)
    X = np.ascontiguousarray(bending._stacked(x, m.geometry.stencil))
    s, g, h = _run(X, hk.SIN)
    monkeypatch.setattr(bending.numba, "get_num_threads", lambda: 3)
    s2, g2, h2 = bending.midedge_s_derivatives(X)
    s3, g3 = bending.midedge_s_gradient(X)
    assert np.array_equal(s, s2) and np.array_equal(g, g2) and np.array_equal(h, h2)
    assert np.allclose(s3, s, rtol=1e-14, atol=1e-15) and np.allclose(g3, g, rtol=1e-12, atol=1e-13)
    # The face assembly (gs, hs cut at 3 rows per face), chunked the same way, equals the
    # serial one; it needs >= 8192 faces to split. The gradient-only path gives its gradient.
    m = build_model(Material(fvk=2.0e4, poisson=0.3), 10242)
    x0 = m.geometry.x0
    x = x0 * (1 + 0.04 * rng.standard_normal((len(x0), 1))) + 0.02 * rng.standard_normal(x0.shape)
    E1, g1, H1 = bending.energy_grad_hess(x, m.geometry.stencil, m.s0, m.K_bend)
    monkeypatch.setattr(bending.numba, "get_num_threads", lambda: 1)
    E0, g0, H0 = bending.energy_grad_hess(x, m.geometry.stencil, m.s0, m.K_bend)
    assert E1 == E0 and np.array_equal(g1, g0) and np.array_equal(H1, H0)
    Eg, gg, Hg = bending.energy_grad_hess(x, m.geometry.stencil, m.s0, m.K_bend, hessian=False)
    assert Hg is None and Eg == pytest.approx(E0, rel=1e-14)
    assert np.abs(gg - g0).max() < 1e-12 * np.abs(g0).max()
