"""Convergence of the discrete energies to the continuum ones under uniform refinement.

Two smooth non-spherical shapes, each a map phi of the rest unit sphere (every vertex at
phi(x0)): an ellipsoid phi(x) = diag(1.1, 1.0, 0.9) x, and a perturbed sphere
phi(x) = (1 + eps f(x)) x with f = x^2 - z^2 + 3 x y z, eps = 0.1. The continuum value of each
energy of Quilliet 2012, eq. (6), is computed by Gauss quadrature over the sphere
(Gauss-Legendre in cos(theta) x a uniform rule in the azimuth, exact derivatives of phi):
    stretching  int Y2D / (2 (1 + nu)) [tr eps^2 + nu / (1 - nu) (tr eps)^2] dA0,
                eps = 1/2 a0^-1 (a - a0)  (Green strain against the rest sphere),
    Koiter      int kappa / 2 [nu (tr M)^2 + (1 - nu) tr M^2] dA0,  M = a0^-1 (b - b0),
    vertex form int [1/2 kappa (c - c0*)^2 + gamma_eff] dA,  c = -tr(a^-1 b)  (current metric),
    volume      1/3 int X . n dA,
with a, b the first and second fundamental forms of phi in spherical coordinates (b = -a0 on the
unit sphere, so c = 2/R there, the solver's sign). The discrete energies are the solver's
(energy/stretching.py, energy/bending.py, energy/cotangent.py, energy/volume.py) on icospheres
of 162, 642 and 2,562 vertices (10,242 in the slow test), and on an irregular, locally refined
family (solver/refine.py); the error's log-log slope against the mean edge length is printed and
asserted.
"""

import numpy as np
import pytest

from shellinfer.solver import refine
from shellinfer.solver.energy import bending, cotangent, stretching, volume
from shellinfer.solver.material import Material
from shellinfer.solver.mesh import build_reference
from shellinfer.solver.model import model_on

MATERIAL = Material(fvk=1.0e3, poisson=0.3)
LEVELS = (162, 642, 2562)
SLOW_LEVELS = (162, 642, 2562, 10242)
ELLIPSOID = np.array([1.1, 1.0, 0.9])
EPS = 0.1


# -- the two maps: phi, its Jacobian applied to v, its second derivative applied to (u, v) --------

def _ellipsoid(x, u=None, v=None):
    if u is None:
        return x * ELLIPSOID
    if v is None:
        return u * ELLIPSOID
    return np.zeros_like(x)


def _f(x):
    X, Y, Z = x[..., 0], x[..., 1], x[..., 2]
    val = X**2 - Z**2 + 3 * X * Y * Z
    grad = np.stack([2 * X + 3 * Y * Z, 3 * X * Z, -2 * Z + 3 * X * Y], -1)
    H = np.zeros(x.shape + (3,))
    H[..., 0, 0], H[..., 2, 2] = 2.0, -2.0
    H[..., 0, 1] = H[..., 1, 0] = 3 * Z
    H[..., 0, 2] = H[..., 2, 0] = 3 * Y
    H[..., 1, 2] = H[..., 2, 1] = 3 * X
    return val, grad, H


def _perturbed(x, u=None, v=None):
    f, gf, Hf = _f(x)
    dot = lambda a, b: np.einsum("...i,...i->...", a, b)[..., None]  # noqa: E731
    if u is None:
        return (1 + EPS * f)[..., None] * x
    if v is None:
        return (1 + EPS * f)[..., None] * u + EPS * dot(gf, u) * x
    return EPS * (dot(gf, u) * v + dot(gf, v) * u + np.einsum("...i,...ij,...j->...", u, Hf, v)[..., None] * x)


SHAPES = {"ellipsoid": _ellipsoid, "perturbed sphere": _perturbed}

DIMPLE_AXIS = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])


def _dimple(x, u=None, v=None):
    """A smooth dimple: x -> (1 + g(x)) x, g = -0.3 exp(-(1 - x.a) / 0.1) (depth 0.3 R, width
    ~0.5 rad about the axis a; the shell is the rest sphere beyond ~0.9 rad)."""
    g = -0.3 * np.exp(-(1.0 - x @ DIMPLE_AXIS) / 0.1)
    dg = g[..., None] * DIMPLE_AXIS / 0.1
    dot = lambda a, b: np.einsum("...i,...i->...", a, b)[..., None]  # noqa: E731
    if u is None:
        return (1 + g)[..., None] * x
    if v is None:
        return (1 + g)[..., None] * u + dot(dg, u) * x
    return dot(dg, u) * v + dot(dg, v) * u + (g[..., None] * dot(u, DIMPLE_AXIS) * dot(v, DIMPLE_AXIS) / 0.01) * x


# -- continuum energies by quadrature -------------------------------------------------------------

def continuum(phi, material=MATERIAL, n_theta=160, n_phi=320) -> dict:
    """The continuum energies of the module docstring for the shape phi(unit sphere)."""
    t, w = np.polynomial.legendre.leggauss(n_theta)
    az = 2 * np.pi * np.arange(n_phi) / n_phi
    T, P = np.meshgrid(t, az, indexing="ij")
    W = np.outer(w, np.full(n_phi, 2 * np.pi / n_phi))  # dt dphi, t = cos(theta)
    st, ct = np.sqrt(1 - T**2), T
    cp, sp = np.cos(P), np.sin(P)
    S = np.stack([st * cp, st * sp, ct], -1)
    dS = [np.stack([ct * cp, ct * sp, -st], -1), np.stack([-st * sp, st * cp, 0 * st], -1)]
    ddS = {(0, 0): -S, (1, 1): np.stack([-st * cp, -st * sp, 0 * st], -1),
           (0, 1): np.stack([-ct * sp, ct * cp, 0 * st], -1)}
    ddS[(1, 0)] = ddS[(0, 1)]
    X = phi(S)
    Xi = [phi(S, d) for d in dS]
    Xij = {k: phi(S, dS[k[0]], dS[k[1]]) + phi(S, ddS[k]) for k in ddS}
    N = np.cross(Xi[0], Xi[1])
    area_el = np.linalg.norm(N, axis=-1)  # dA / (dtheta dphi)
    n = N / area_el[..., None]
    dot = lambda a, b: np.einsum("...i,...i->...", a, b)  # noqa: E731
    a = np.stack([np.stack([dot(Xi[i], Xi[j]) for j in range(2)], -1) for i in range(2)], -2)
    b = np.stack([np.stack([dot(n, Xij[(i, j)]) for j in range(2)], -1) for i in range(2)], -2)
    a0 = np.zeros_like(a)
    a0[..., 0, 0], a0[..., 1, 1] = 1.0, st**2
    a0inv = np.linalg.inv(a0)
    eps = 0.5 * a0inv @ (a - a0)
    M = a0inv @ (b + a0)  # b0 = -a0 on the unit sphere
    tr = lambda m: np.trace(m, axis1=-2, axis2=-1)  # noqa: E731
    nu, Y = material.poisson, material.stretch_modulus
    dA0 = W  # sin(theta) dtheta dphi = dt dphi
    dA = W * area_el / st
    c = -tr(np.linalg.inv(a) @ b)
    return {
        "stretch": float(np.sum(dA0 * Y / (2 * (1 + nu)) * (tr(eps @ eps) + nu / (1 - nu) * tr(eps) ** 2))),
        "koiter": float(np.sum(dA0 * 0.5 * (nu * tr(M) ** 2 + (1 - nu) * tr(M @ M)))),
        "vertex": float(np.sum(dA * (0.5 * (c - material.spontaneous_curvature_eff) ** 2
                                     + material.surface_tension_eff))),
        "volume": float(np.sum(W * dot(X, N) / st) / 3.0),
    }


def discrete(phi, geometry, material=MATERIAL) -> tuple[float, dict]:
    """(mean edge length, the solver's energies of phi(x0) on ``geometry``) with the continuum's
    keys, plus the star_perp vertex form."""
    g = geometry
    m = model_on(material, g)
    x = phi(g.x0)
    c0, ge = material.spontaneous_curvature_eff, material.surface_tension_eff
    return g.mean_edge_length, {
        "stretch": stretching.energy(x, g.faces, m.alpha0, m.C_stretch),
        "koiter": bending.energy(x, g.stencil, m.s0, m.K_bend),
        "vertex": cotangent.energy(x, g.faces, g.n_vertices, c0, ge, False),
        "vertex-perp": cotangent.energy(x, g.faces, g.n_vertices, c0, ge, True),
        "volume": volume.volume(x, g.faces),
    }


def icospheres(levels):
    return [build_reference(n) for n in levels]


def locally_refined(levels):
    """An irregular mesh family: the 162-vertex icosphere refined twice in a band about an
    oblique axis (solver/refine.py: every transition pattern, valences 4-8, 30-120 deg corners),
    then refined uniformly (red) ``levels - 1`` times, so that every level has the same
    irregular structure on a finer scale (691, 2,758, 11,026, 44,098 vertices)."""
    axis = np.array([0.3, 0.2, 1.0])
    m = refine.adaptive_mesh(build_reference(162))
    for lo, hi in ((0.4, 1.2), (0.6, 1.0)):
        m = refine.refine(m, refine.mark_band(m.geometry, axis, lo, hi)).fine
    out = [m.geometry]
    for _ in range(levels - 1):
        m = refine.refine(m, np.ones(len(m.geometry.faces), bool)).fine
        out.append(m.geometry)
    return out


def convergence(shape, meshes, label="icosphere"):
    """Signed relative errors per energy and mesh, and the fitted log-log slopes of their
    magnitudes (error ~ h^slope), printed."""
    ref = continuum(SHAPES[shape])
    ref["vertex-perp"] = ref["vertex"]
    rows = [discrete(SHAPES[shape], g) for g in meshes]
    h = np.array([r[0] for r in rows])
    err = {k: np.array([(r[1][k] - ref[k]) / abs(ref[k]) for r in rows]) for k in ref}
    slope = {k: float(np.polyfit(np.log(h), np.log(np.abs(e)), 1)[0]) for k, e in err.items()}
    print(f"\n{shape}, {label} meshes of " + ", ".join(str(g.n_vertices) for g in meshes) + " vertices")
    for k in ref:
        print(f"  {k:11s} continuum {ref[k]:.8g}  rel. errors "
              + " ".join(f"{e:+.3g}" for e in err[k]) + f"  slope {slope[k]:.2f}")
    return err, slope


def test_quadrature_is_exact_on_the_sphere_and_converged():
    """The continuum reference itself: zero strain and bending on the rest sphere, the vertex
    form 4 pi (1 - nu) and the volume 4 pi / 3 there; the ellipsoid's volume 4 pi abc / 3; and
    the perturbed sphere's and the dimple's values unchanged (1e-10) by a finer rule."""
    sphere = continuum(lambda x, u=None, v=None: x if u is None else (u if v is None else 0 * x))
    assert abs(sphere["stretch"]) < 1e-20 and abs(sphere["koiter"]) < 1e-20
    assert sphere["vertex"] == pytest.approx(4 * np.pi * (1 - MATERIAL.poisson), rel=1e-12)
    assert sphere["volume"] == pytest.approx(4 * np.pi / 3, rel=1e-12)
    assert continuum(_ellipsoid)["volume"] == pytest.approx(4 * np.pi * ELLIPSOID.prod() / 3, rel=1e-12)
    for shape in (_perturbed, _dimple):
        coarse, fine = continuum(shape), continuum(shape, n_theta=240, n_phi=480)
        for k in coarse:
            assert coarse[k] == pytest.approx(fine[k], rel=1e-10)


@pytest.mark.parametrize("shape", list(SHAPES))
def test_energies_converge_at_the_expected_order(shape):
    """Icospheres of 162, 642 and 2,562 vertices, measured and asserted (slopes 1.97-2.50):

    - stretching (constant-strain triangles) and volume: second order (the chord polyhedron's
      metric and enclosed volume differ from the surface's by O(h^2)).
    - Koiter midedge bending: second order or better on the icosphere (2.2-2.5; its rest hinge
      scalars are the mesh's own, so the rest error cancels).
    - vertex (cotangent) forms, full and star_perp: the paper's energy to second order on the
      icosphere (mixed areas; the 12 five-fold vertices' curvature error sits on an area O(h^2)).
    The slope bound 1.8 leaves room for the fit over three levels; every error falls."""
    err, slope = convergence(shape, icospheres(LEVELS))
    for k in ("stretch", "volume", "koiter", "vertex", "vertex-perp"):
        assert slope[k] > 1.8, (k, slope[k])
        assert np.all(np.diff(np.abs(err[k])) < 0), k


@pytest.mark.parametrize("shape", list(SHAPES))
def test_energies_on_locally_refined_meshes(shape):
    """The same on the irregular family of ``locally_refined`` (691, 2,758, 11,026 vertices).

    Stretching, volume and both vertex forms still converge at second order (slopes 1.97-2.01
    measured), even though the cotangent curvature is off by up to 50 % at single transition
    vertices (test_refine.py): those errors are O(1) on an area O(h^2) per vertex and cancel in
    the sum. The Koiter midedge energy does not converge at second order there: measured relative
    errors +3.4, +3.5, +2.2 % (ellipsoid) and -1.3, +2.4, +2.0 % (perturbed sphere) at 691,
    2,758 and 11,026 vertices, +1.2 % for both at 44,098 (slow test), i.e. first order at best
    over the last levels. Why: test_koiter_density_is_inconsistent_at_transition_faces (an O(1)
    error of the energy density on the faces whose neighbours are irregular, on an area that
    shrinks like h). So the energy-change criterion of a resolved state
    (refine.RESOLVED_ENERGY_REL, 1 %) is of the size of this error: docs/refinement.md.
    Asserted: the bound 5 % and a slope below 1.2."""
    err, slope = convergence(shape, locally_refined(3), "locally refined")
    for k in ("stretch", "volume", "vertex", "vertex-perp"):
        assert slope[k] > 1.8, (k, slope[k])
    assert np.abs(err["koiter"]).max() < 0.05 and slope["koiter"] < 1.2
    assert np.abs(err["koiter"][-1]) > 0.01  # not converged at second order: still > 1 %


def test_koiter_density_is_inconsistent_at_transition_faces():
    """Where the Koiter error on refined meshes comes from: a uniformly scaled sphere x = 1.01 x0,
    whose continuum Koiter energy is 4 pi kappa (1 + nu) (0.01)^2 with a uniform density. On the
    locally refined family the per-face density (1/2 ds K ds / A0) is that density on the faces
    of the regular patches (median 0.996-0.999 of it) but 0.12-4.6 times it on the faces at the
    transitions, at every level (measured): the midedge-average shape operator, built from the
    normalised means of the two face normals at each edge, is exact for a quadratic surface only
    when a face's neighbours are arranged symmetrically (a regular tiling, as the icosphere's
    away from its 12 five-fold vertices). Red refinement makes the interior of each patch regular
    again, so the inconsistent faces lie along the patch boundaries, an area O(h): the total
    error falls at first order (+5.6, +4.0, +2.3 % measured at 691, 2,758, 11,026 vertices)."""
    ratios, totals = [], []
    for g in locally_refined(3):
        m = model_on(MATERIAL, g)
        ds = 0.01 * m.s0  # s = 1.01 s0: hinge angles unchanged, heights scaled
        density = 0.5 * np.einsum("fa,fab,fb->f", ds, m.K_bend, ds) / m.area0
        exact = (1 + MATERIAL.poisson) * 0.01**2  # 4 pi kappa (1 + nu) (0.01)^2 over 4 pi
        ratios.append(density / exact)
        totals.append(bending.energy(1.01 * g.x0, g.stencil, m.s0, m.K_bend) / (4 * np.pi * exact) - 1)
    print("Koiter scaling error on the locally refined family:", " ".join(f"{t:+.3g}" for t in totals))
    for r in ratios:
        assert abs(np.median(r) - 1) < 5e-3 and r.min() < 0.3 and r.max() > 4.0  # O(1), not shrinking
    assert totals[0] > totals[1] > totals[2] > 0.01
    assert 1.3 < totals[1] / totals[2] < 2.5  # first order


def _band_family(lo, hi, levels):
    """The 642-vertex icosphere refined ``levels`` times in the band [lo, hi] about the dimple's
    axis (each level refines the band of the previous mesh again: nested transitions)."""
    m = refine.adaptive_mesh(build_reference(642))
    out = []
    for _ in range(levels):
        m = refine.refine(m, refine.mark_band(m.geometry, DIMPLE_AXIS, lo, hi)).fine
        out.append(m.geometry)
    return out


def test_koiter_error_depends_on_where_the_transitions_lie():
    """The Koiter error of a dimpled shape (``_dimple``) on locally refined meshes, by where the
    refinement's transitions lie (measured, relative errors at 1, 2, 3 levels):

    - band 0-1.0 rad (the whole dimple, transitions on the undeformed sphere outside it): -1.2 %,
      -0.05 %, +0.19 % at 1,135, 3,034, 10,371 vertices, as good as the uniform 10,242-vertex
      icosphere (-0.21 %);
    - band 0.2-0.6 rad (across the rim only, transitions inside the dimple): +8.9 %, +14.8 %,
      +23.9 % at 838, 1,546, 4,176 vertices: refining makes it worse, each level adding one more
      transition where the bending energy density is large.
    The vertex form stays within 1.5 % on all of them (it is consistent on irregular meshes,
    test_energies_on_locally_refined_meshes). So a refinement for the Koiter form must put its
    transitions where the shell has kept its rest curvature (docs/refinement.md)."""
    ref = continuum(_dimple)
    rows = {"whole dimple": _band_family(0.0, 1.0, 2), "rim only": _band_family(0.2, 0.6, 2)}
    err = {}
    for name, meshes in rows.items():
        err[name] = [(discrete(_dimple, g)[1]["koiter"] - ref["koiter"]) / ref["koiter"] for g in meshes]
        vertex = [(discrete(_dimple, g)[1]["vertex"] - ref["vertex"]) / ref["vertex"] for g in meshes]
        print(f"dimple, band {name}: Koiter " + " ".join(f"{e:+.3g}" for e in err[name])
              + ", vertex form " + " ".join(f"{e:+.3g}" for e in vertex))
        assert np.all(np.abs(vertex) < 0.015)
    assert abs(err["whole dimple"][1]) < abs(err["whole dimple"][0]) < 0.015
    assert 0.05 < err["rim only"][0] < err["rim only"][1]


@pytest.mark.slow
@pytest.mark.parametrize("shape", list(SHAPES))
def test_energies_converge_at_the_expected_order_to_10242_vertices(shape):
    """Icospheres up to 10,242 vertices: every slope > 1.8 (measured 1.98-2.97; the Koiter error
    of the ellipsoid falls 16x on the last level, 6.6e-5 at 10,242)."""
    err, slope = convergence(shape, icospheres(SLOW_LEVELS))
    for k in ("stretch", "volume", "koiter", "vertex", "vertex-perp"):
        assert slope[k] > 1.8, (k, slope[k])


@pytest.mark.slow
@pytest.mark.parametrize("shape", list(SHAPES))
def test_koiter_energy_on_locally_refined_meshes_to_44098_vertices(shape):
    """The locally refined family to 44,098 vertices: the Koiter error falls at most at first
    order over the last two levels (measured 2.19 -> 1.21 % and 1.98 -> 1.19 %), the others at
    second order."""
    err, slope = convergence(shape, locally_refined(4), "locally refined")
    for k in ("stretch", "volume", "vertex", "vertex-perp"):
        assert slope[k] > 1.8, (k, slope[k])
    last = np.abs(err["koiter"][-2]) / np.abs(err["koiter"][-1])
    assert 1.2 < last < 2.5 and np.abs(err["koiter"][-1]) < 0.02
