"""Discrete energies: finite-difference gradients and Hessians, rest sphere stress-free,
exact scaling laws of the continuum energies."""

import numpy as np
import pytest

from shellinfer.solver.energy import bending, cotan, stretching, volume
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model


@pytest.fixture(scope="module", params=["koiter", "koiter-tan"])
def model(request):
    return build_model(Material(fvk=2.0e4, poisson=0.3), 642, request.param)


def _deformed(model, seed=0, amp=0.04):
    rng = np.random.default_rng(seed)
    x0 = model.geometry.x0
    return x0 * (1 + amp * rng.standard_normal((len(x0), 1))) + 0.5 * amp * rng.standard_normal(x0.shape)


@pytest.mark.parametrize("term", ["stretch", "bend", "volume"])
def test_local_gradient_and_hessian_match_finite_differences(model, term):
    g = model.geometry
    funcs = {
        "stretch": (lambda x, h=True: stretching.energy_grad_hess(x, g.faces, model.alpha0, model.C_stretch, hessian=h), g.faces),
        "bend": (lambda x, h=True: bending.energy_grad_hess(x, g.stencil, model.s0, model.K_bend, hessian=h,
                                                             hinge=model.hinge), g.stencil),
        "volume": (lambda x, h=True: volume.volume_grad_hess(x, g.faces, hessian=h), g.faces),
    }
    f, idx = funcs[term]
    x = _deformed(model)
    rng = np.random.default_rng(1)
    d = rng.standard_normal(x.shape)
    eps = 1e-6
    E, gl, Hl = f(x)
    dl = d[idx].reshape(len(idx), -1)
    fd_e = (f(x + eps * d, False)[0] - f(x - eps * d, False)[0]) / (2 * eps)
    assert fd_e == pytest.approx(float(np.sum(gl * dl)), rel=1e-6)
    fd_g = (f(x + eps * d, False)[1] - f(x - eps * d, False)[1]) / (2 * eps)
    an = np.einsum("fij,fj->fi", Hl, dl)
    assert np.abs(fd_g - an).max() < 1e-6 * np.abs(fd_g).max()


def test_assembled_gradient_and_hessian(model):
    x = _deformed(model, seed=2)
    E, gE, V, gV, HE, HV = model.derivatives(x)
    d = np.random.default_rng(3).standard_normal(x.size)
    eps = 1e-6
    xp, xm = x + eps * d.reshape(x.shape), x - eps * d.reshape(x.shape)
    assert (model.energy(xp) - model.energy(xm)) / (2 * eps) == pytest.approx(gE @ d, rel=1e-6)
    assert (model.volume(xp) - model.volume(xm)) / (2 * eps) == pytest.approx(gV @ d, rel=1e-6)
    fd = (model.derivatives(xp, hessian=False)[1] - model.derivatives(xm, hessian=False)[1]) / (2 * eps)
    assert np.abs(fd - HE @ d).max() < 1e-6 * np.abs(fd).max()
    fdv = (model.derivatives(xp, hessian=False)[3] - model.derivatives(xm, hessian=False)[3]) / (2 * eps)
    assert np.abs(fdv - HV @ d).max() < 1e-6 * np.abs(fdv).max()


def test_rest_sphere_is_stress_free(model):
    x0 = model.geometry.x0
    alpha, _ = stretching.metric(x0, model.geometry.faces)
    assert np.abs(alpha - model.alpha0).max() == 0.0  # zero in-plane strain
    E, gE, *_ = model.derivatives(x0, hessian=False)
    assert abs(E) < 1e-20
    assert np.abs(gE).max() < 1e-12
    # Stationary under uniform scaling: E(1 + t) = O(t^2).
    e1, e2 = model.energy(x0 * 1.001), model.energy(x0 * 1.002)
    assert e2 / e1 == pytest.approx(4.0, rel=1e-2)


@pytest.mark.parametrize("form", ["koiter", "koiter-tan"])
def test_uniform_scaling_matches_continuum_energies(form):
    """Sphere of radius lambda: stretching 4 pi Y2D eps^2 / (1 - nu) with eps = (lambda^2 - 1)/2
    (Green strain); Koiter bending 4 pi kappa (1 + nu) (lambda - 1)^2 (relative shape operator
    (lambda - 1) / R on the rest metric)."""
    nu, Y = 0.3, 1.0e4
    m = build_model(Material(Y, nu), 2562, form)
    lam = 1.01
    x = m.geometry.x0 * lam
    eps = (lam**2 - 1) / 2
    e_s = stretching.energy(x, m.geometry.faces, m.alpha0, m.C_stretch)
    assert e_s == pytest.approx(4 * np.pi * Y * eps**2 / (1 - nu), rel=3e-3)
    e_b = bending.energy(x, m.geometry.stencil, m.s0, m.K_bend, m.hinge)
    assert e_b == pytest.approx(4 * np.pi * (1 + nu) * (lam - 1) ** 2, rel=3e-3)


def test_cotangent_form_curvature_on_sphere():
    """Mixed Voronoi areas: c = 2/R at every vertex, five-fold ones included (barycentric areas
    give c/2 = 1.146/R there, measured by the project)."""
    m = build_model(Material(1e4, 0.3), 2562)
    A, c = cotan.mixed_areas_and_curvature(m.geometry.x0, m.geometry.faces)
    assert np.abs(c - 2.0).max() < 1e-3
    assert A.sum() == pytest.approx(4 * np.pi, rel=2e-3)


def test_tan_hinges_are_the_sin_hinges_over_cos_half_angle_and_diverge_at_a_fold():
    """koiter-tan (solver 0.7.2): s = h tan(theta/2) = (h sin(theta/2)) / cos(theta/2), exactly,
    with theta the dihedral turning angle (mesh.hinge_angles): the same to first order in theta
    (the continuum limit), but unbounded as a pair folds flat, where the sin form saturates."""
    from shellinfer.solver.mesh import hinge_angles

    m = build_model(Material(fvk=2.0e4, poisson=0.3), 642)
    m_tan = build_model(Material(fvk=2.0e4, poisson=0.3), 642, "koiter-tan")
    g = m.geometry
    x = _deformed(m, seed=6, amp=0.1)
    theta = hinge_angles(x, g.faces, g.opposite)
    s_sin = bending.hinge_scalars(x, g.stencil, "sin")
    s_tan = bending.hinge_scalars(x, g.stencil, "tan")
    assert s_tan == pytest.approx(s_sin / np.cos(theta / 2), rel=1e-9, abs=1e-14)
    # Turn the neighbour face of face 0's first hinge about that edge by theta (pi: folded onto face 0).
    a, b, c, y = g.faces[0, 1], g.faces[0, 2], g.faces[0, 0], g.opposite[0, 0]
    u = (g.x0[b] - g.x0[a]) / np.linalg.norm(g.x0[b] - g.x0[a])
    foot = lambda q: g.x0[a] + ((q - g.x0[a]) @ u) * u  # noqa: E731
    pc = g.x0[c] - foot(g.x0[c])
    pc /= np.linalg.norm(pc)
    n0 = np.cross(u, pc)
    n0 *= np.sign(n0 @ g.x0[c])  # outward
    h_y = np.linalg.norm(g.x0[y] - foot(g.x0[y]))
    h_c = np.linalg.norm(g.x0[c] - foot(g.x0[c]))  # height of face 0's vertex over the hinge
    energies = []
    for t in (0.5, 0.9, 0.99):
        xf = g.x0.copy()
        xf[y] = foot(g.x0[y]) + h_y * (-np.cos(t * np.pi) * pc + np.sin(t * np.pi) * n0)
        assert hinge_angles(xf, g.faces, g.opposite)[0, 0] == pytest.approx(t * np.pi, abs=1e-9)
        # The hinge scalar of face 0 at that edge: bounded by h for sin, unbounded for tan.
        assert bending.hinge_scalars(xf, g.stencil, "sin")[0, 0] == pytest.approx(h_c * np.sin(t * np.pi / 2), rel=1e-9)
        assert bending.hinge_scalars(xf, g.stencil, "tan")[0, 0] == pytest.approx(h_c * np.tan(t * np.pi / 2), rel=1e-9)
        energies.append(bending.energy(xf, g.stencil, m_tan.s0, m_tan.K_bend, "tan"))
    # tan^2(theta/2) grows ~100x from 0.9 pi to 0.99 pi.
    assert energies[2] > 20 * energies[1] > 20 * energies[0]
