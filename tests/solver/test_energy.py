"""Discrete energies: finite-difference gradients and Hessians, rest sphere stress-free,
exact scaling laws of the continuum energies."""

import numpy as np
import pytest
import scipy.sparse as sp

from shellinfer.solver.energy import bending, cotan, stretching, volume
from shellinfer.solver.material import Material
from shellinfer.solver.energy.fused import EQUAL_TO_ROUNDING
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


def _straightforward(model, x):
    """(E, gE, V, gV, H_E, H_V) from the per-term local arrays, summed by np.bincount and scipy's
    COO -> CSC conversion: independent of the one-pass kernel and of the fixed pattern."""
    g = model.geometry
    F, n = len(g.faces), g.n_dof
    es, gs, hs = stretching.energy_grad_hess(x, g.faces, model.alpha0, model.C_stretch)
    eb, gb, hb = bending.energy_grad_hess(x, g.stencil, model.s0, model.K_bend, hinge=model.hinge)
    V, gv, hv = volume.volume_grad_hess(x, g.faces)
    gb[:, :9] += gs
    hb[:, :9, :9] += hs
    dof = (3 * g.stencil[:, :, None] + np.arange(3)).reshape(F, 18)

    def coo(h, d):
        m = d.shape[1]
        rows, cols = np.repeat(d, m, axis=1).ravel(), np.tile(d, (1, m)).ravel()
        return sp.coo_matrix((h.ravel(), (rows, cols)), shape=(n, n)).tocsc()

    return (es + eb, np.bincount(dof.ravel(), gb.ravel(), n), V, np.bincount(dof[:, :9].ravel(), gv.ravel(), n),
            coo(hb, dof), coo(hv, dof[:, :9]))


def _max_rel(a, b):
    d = abs(a - b).max() if sp.issparse(a) else np.abs(np.asarray(a) - b).max()
    return d / (abs(b).max() if sp.issparse(b) else np.abs(b).max())


def test_one_pass_derivatives_equal_a_straightforward_assembly(model):
    """The model's one-pass kernel (energy/fused.py) against the per-term arrays assembled by
    bincount and COO -> CSC, to rounding: on the icosphere and on a locally refined mesh (a new
    model, hence a new block map), with and without the Hessian."""
    from shellinfer.solver.model import model_on
    from shellinfer.solver.refine import adaptive_mesh, mark_band, refine

    coarse = adaptive_mesh(model.geometry)
    fine = refine(coarse, mark_band(model.geometry, np.array([0.0, 0.0, 1.0]), 0.0, 0.8)).fine.geometry
    refined = model_on(model.material, fine, model.bending_form)
    assert len(fine.x0) > len(model.geometry.x0)
    for m in (model, refined):
        x = _deformed(m, seed=7)
        got, want = m.derivatives(x), _straightforward(m, x)
        for a, b in zip(got, want):
            assert _max_rel(a, b) <= EQUAL_TO_ROUNDING
        assert np.array_equal(got[4].indices, m.hess_indices) and np.array_equal(got[4].indptr, m.hess_indptr)
        for a, b in zip(m.derivatives(x, hessian=False)[:4], want[:4]):
            assert _max_rel(a, b) <= EQUAL_TO_ROUNDING


def test_slabs_on_threads_give_the_same_bits(model):
    """Cut into four slabs and a band (energy/fused.py BlockMap), the pass gives the same bits on
    one thread as on three, and equals the straightforward assembly to rounding."""
    from shellinfer.solver.energy import fused

    g = model.geometry
    blocks = fused.block_map(g.stencil, model.hess_indptr, model.hess_indices, g.x0, slabs=4)
    sizes = np.diff(blocks.cuts)
    assert len(sizes) == 5 and sizes[:4].min() > 0 and sizes[4] < 0.5 * len(g.faces)
    assert np.array_equal(np.sort(blocks.order), np.arange(len(g.faces)))
    x = _deformed(model, seed=8)
    args = (x, g.stencil, model.alpha0, model.C_stretch, model.s0, model.K_bend, model.hinge, blocks,
            len(model.hess_indices))
    one, three = fused.shell_derivatives(*args, threads=1), fused.shell_derivatives(*args, threads=3)
    for a, b in zip(one, three):
        assert np.array_equal(a, b)
    want = _straightforward(model, x)
    for a, b in zip(one[:4], want[:4]):
        assert _max_rel(a, b) <= EQUAL_TO_ROUNDING
    assert _max_rel(one[4], want[4].data) <= EQUAL_TO_ROUNDING


def test_block_map_points_at_every_stencil_entry(model):
    """base[f, a, b] + c * stride[v_b] + r is the CSC position of (row 3 v_a + r, column 3 v_b + c)."""
    g = model.geometry
    bm = model.blocks
    v = g.stencil
    r, c = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    pos = bm.base[:, :, :, None, None] + c * bm.stride[v][:, None, :, None, None] + r
    rows = 3 * v[:, :, None, None, None] + r
    cols = np.broadcast_to(3 * v[:, None, :, None, None] + c, pos.shape)
    assert np.array_equal(g.hess_indices[pos], np.broadcast_to(rows, pos.shape))
    col_of = np.repeat(np.arange(g.n_dof), np.diff(g.hess_indptr))
    assert np.array_equal(col_of[pos], cols)


def test_block_pattern_is_the_geometry_pattern(model):
    """energy/fused.py's vertex-pair construction of the Hessian pattern gives mesh.hessian_pattern's
    (indptr, indices), on the icosphere and on a locally refined mesh."""
    from shellinfer.solver.energy.fused import block_pattern
    from shellinfer.solver.mesh import hessian_pattern
    from shellinfer.solver.refine import adaptive_mesh, mark_band, refine

    fine = refine(adaptive_mesh(model.geometry), mark_band(model.geometry, np.array([0.0, 0.0, 1.0]), 0.0, 0.8)).fine
    for g in (model.geometry, fine.geometry):
        indptr, indices, _ = hessian_pattern(g.stencil, g.n_vertices)
        got = block_pattern(g.stencil, g.n_vertices)
        assert np.array_equal(got[0], indptr) and np.array_equal(got[1], indices)


def test_compiled_energy_and_volume_gradient_equal_the_per_term_sums(model):
    """model.energy (the one-pass kernel without the Hessian) and model.volume_gradient (one compiled
    pass) against the numpy per-term functions, on a deformed shell: the line search and the volume
    projection use the former."""
    g = model.geometry
    x = _deformed(model)
    e_terms = (stretching.energy(x, g.faces, model.alpha0, model.C_stretch)
               + bending.energy(x, g.stencil, model.s0, model.K_bend, model.hinge))
    assert model.energy(x) == pytest.approx(e_terms, rel=EQUAL_TO_ROUNDING)
    V, gl, _ = volume.volume_grad_hess(x, g.faces, hessian=False)
    V2, gv = model.volume_gradient(x)
    assert V2 == pytest.approx(V, rel=EQUAL_TO_ROUNDING) and V2 == pytest.approx(model.volume(x), rel=EQUAL_TO_ROUNDING)
    np.testing.assert_array_equal(gv, volume.assemble_gradient(gl, g.faces, g.n_vertices))
