"""Local mesh refinement (solver/refine.py, docs/refinement.md): conformity and shape after
repeated local refinement, the rest state on a refined sphere, finite-difference derivatives of
every energy there, a Newton relaxation at imposed volume, states mapped onto a finer mesh, the
marking rules and the resolution check; and the refinement during a deflation (deflate.refine_mesh):
the run refined after buckling, resumed across the mesh change, and simulate's record and export
of the final mesh."""

import dataclasses
import hashlib

import numpy as np
import pytest
from scipy.spatial import cKDTree

from shellinfer.solver import refine as R
from shellinfer.solver import simulate
from shellinfer.solver.checkpoint import load_checkpoint, save_checkpoint
from shellinfer.solver.deflate import DeflationSettings, deflate, lobed_start, observe
from shellinfer.solver.material import Material
from shellinfer.solver.mesh import build_reference, icosphere, reference_from_mesh
from shellinfer.solver.model import BENDING_FORMS, build_model, model_on
from shellinfer.solver.newton import NewtonSolver
from shellinfer.solver.state import DeflationState

AXIS = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])


def _band_refined(vertices=642, levels=2, lo=0.3, hi=0.9):
    """An icosphere refined ``levels`` times in a band about AXIS (a dimple rim's kind of region)."""
    m = R.adaptive_mesh(build_reference(vertices))
    for _ in range(levels):
        m = R.refine(m, R.mark_band(m.geometry, AXIS, lo, hi)).fine
    return m


@pytest.fixture(scope="module")
def refined():
    return _band_refined()


def test_icosphere_arrays_unchanged():
    """build_reference(642) gives, bit for bit, the arrays it gave before reference_from_mesh and
    the lazily computed Hessian pattern (digest taken from the previous implementation; it also
    changes if trimesh's icosphere does)."""
    g = build_reference(642)
    h = hashlib.sha256()
    for k in ("x0", "faces", "opposite", "stencil", "edges", "hess_indptr", "hess_indices", "hess_scatter"):
        v = getattr(g, k)
        h.update(k.encode())
        h.update(str(v.dtype).encode())
        h.update(np.ascontiguousarray(v).tobytes())
    assert h.hexdigest() == "47a3930fb829eec4c00ad4a8e116b99b48c2be608936607aacb15b41efaa373c"


def test_uniform_refinement_is_the_next_icosphere_and_relabelling_keeps_the_energy():
    """Red refinement of every face with normalised midpoints is the icosphere subdivision: the
    162-vertex icosphere refined once has the 642-vertex one's vertices. The labelled (rotated)
    faces give the same energies as the original order."""
    fine = R.refine(R.adaptive_mesh(build_reference(162)), np.ones(320, bool)).fine.geometry
    x642, _ = icosphere(642)
    dist, _ = cKDTree(x642).query(fine.x0)
    assert dist.max() < 1e-12 and fine.n_vertices == 642
    mat = Material(2.0e4, 0.3)
    base = build_reference(642)
    labelled = R.adaptive_mesh(base).geometry
    x = base.x0 * (1 + 0.05 * np.random.default_rng(0).standard_normal((642, 1)))
    for form in BENDING_FORMS:
        e0, e1 = model_on(mat, base, form).energy(x), model_on(mat, labelled, form).energy(x)
        assert e1 == pytest.approx(e0, rel=1e-11)


def test_repeated_local_refinement_stays_conforming_manifold_and_well_shaped():
    """Four rounds of a band, a vertex set (an s-cone tip's kind) and a hinge-angle rule: every
    mesh a closed, outward, vertex-manifold sphere (Euler characteristic 2) with its rest
    vertices on the unit sphere, and the smallest angle bounded (newest-vertex classes: 29.7 deg
    measured from the icosphere's 54 deg)."""
    m = R.adaptive_mesh(build_reference(162))
    tip = int(np.argmax(m.geometry.x0 @ AXIS))
    for level in range(4):
        g = m.geometry
        dented = g.x0.copy()
        dented[tip] *= 0.8  # a sharp dent: its hinges exceed the bound
        marks = (R.mark_band(g, AXIS, 0.5, 0.8) | R.mark_vertices(g, [tip], rings=2)
                 | R.mark_hinge_angle(g, dented, np.radians(15.0)))
        step = R.refine(m, marks)
        m = step.fine
        q = R.mesh_quality(m.geometry.x0, m.geometry.faces)
        assert q.ok and q.euler == 2, q
        assert q.min_angle_deg > 27.0 and q.max_angle_deg < 125.0  # half the initial smallest angle
        assert q.n_vertices == step.coarse.n_vertices + len(step.parents)
        P = step.prolongation
        assert np.allclose(P.sum(axis=1), 1.0)
        assert np.array_equal(m.geometry.x0[:step.coarse.n_vertices], step.coarse.geometry.x0)
        assert m.generation.max() == 2 * (level + 1)
    assert m.n_vertices > 4 * 162


def test_quality_check_and_reference_reject_a_hanging_node_and_a_flipped_face():
    x0, f = icosphere(162)
    a, b, c = f[0]
    mid = (x0[b] + x0[c]) / np.linalg.norm(x0[b] + x0[c])
    x = np.vstack([x0, mid])
    n = len(x0)
    hanging = np.vstack([f[1:], [[a, b, n], [a, n, c]]])  # face 0 split, its neighbour not
    q = R.mesh_quality(x, hanging)
    assert not q.closed_oriented and not q.ok
    with pytest.raises(ValueError):
        reference_from_mesh(x, hanging)
    flipped = f.copy()
    flipped[5] = flipped[5, ::-1]
    assert not R.mesh_quality(x0, flipped).ok
    with pytest.raises(ValueError, match="unit sphere"):
        reference_from_mesh(x0 * 1.01, f)


def test_marking_rules():
    g = R.adaptive_mesh(build_reference(642)).geometry
    band = R.mark_band(g, AXIS, 0.3, 0.9)
    polar = np.arccos(g.x0[g.faces].mean(1) @ AXIS / np.linalg.norm(g.x0[g.faces].mean(1), axis=1))
    assert np.array_equal(band, (polar >= 0.3) & (polar <= 0.9)) and 0 < band.sum() < len(band)
    v = int(np.argmax(g.x0 @ AXIS))
    ring1 = R.mark_vertices(g, [v])
    assert ring1.sum() == np.count_nonzero((g.faces == v).any(1))
    assert R.mark_vertices(g, [v], rings=2).sum() > ring1.sum()
    x = g.x0.copy()
    x[v] *= 0.85
    hinge = R.mark_hinge_angle(g, x, np.radians(15.0))
    assert hinge.any() and not (hinge & ~R.mark_vertices(g, [v], rings=2)).any()
    assert not R.mark_hinge_angle(g, g.x0, np.radians(15.0)).any()
    curv = R.mark_curvature(g, x, 0.5)
    assert curv.any() and not R.mark_curvature(g, g.x0, 0.5).any()  # sphere: c h = 2 h ~ 0.3
    assert not R.above_edge_length(g, band, 1.0).any() and np.array_equal(R.above_edge_length(g, band, 0.0), band)


@pytest.mark.parametrize("form", list(BENDING_FORMS))
def test_rest_state_on_a_refined_sphere(refined, form):
    """The midedge forms are exactly force-free at rest on any rest mesh (the rest hinge scalars
    and metric are the mesh's own); the vertex (cotangent) forms are not: their cotangent mean
    curvature is consistent only on regular meshes, and at the irregular vertices of a refinement's
    transition (valence 5 and 7, 120 deg corners) it is off by up to 50 % (c from 1.15 to 3.08
    instead of 2 on this mesh, measured). The residual force there is of order DeltaP_Landau
    (7.8 x at fvk 9330, measured for both forms before the star_perp form's rework; 10.6 x for the
    reworked star_perp form in progress), against 2e-4 on an icosphere: a measured limit of those
    forms on refined meshes (docs/refinement.md), stated here with its bound."""
    mat = Material(9330, 0.5)
    m = model_on(mat, refined.geometry, form)
    g = m.geometry
    E, gE, V, gV, _, _ = m.derivatives(g.x0, hessian=False)
    lam = (gE @ gV) / (gV @ gV)
    f = np.abs(gE - lam * gV).reshape(-1, 3).max(1) / g.vertex_areas() / mat.landau_pressure
    if form.startswith("koiter"):
        assert abs(E) < 1e-20 and np.abs(gE).max() < 1e-12
    else:
        assert 1.0 < f.max() < 30.0  # of order DeltaP_Landau, not the icosphere's 2e-4
        assert np.median(f) < 5e-2  # the regular interior and the untouched mesh (6e-3, reworked perp 2.1e-2)


@pytest.mark.parametrize("form", list(BENDING_FORMS))
def test_every_energy_finite_differences_on_a_refined_mesh(refined, form):
    """Assembled gradient and Hessian of the energy (stretching + bending) and of the volume
    against central differences on the irregular refined mesh (valences 4-8, obtuse faces)."""
    m = model_on(Material(2.0e4, 0.3), refined.geometry, form)
    rng = np.random.default_rng(2)
    x0 = m.geometry.x0
    h = np.linalg.norm(x0[m.geometry.edges[:, 0]] - x0[m.geometry.edges[:, 1]], axis=1).min()
    x = x0 * (1 + 0.03 * np.cos(3 * x0[:, :1])) + 0.1 * h * rng.standard_normal(x0.shape)
    E, gE, V, gV, HE, HV = m.derivatives(x)
    assert E == pytest.approx(m.energy(x), rel=1e-12) and V == pytest.approx(m.volume(x), rel=1e-14)
    d = rng.standard_normal(x.size)
    eps = 1e-6
    xp, xm = x + eps * d.reshape(x.shape), x - eps * d.reshape(x.shape)
    assert (m.energy(xp) - m.energy(xm)) / (2 * eps) == pytest.approx(gE @ d, rel=1e-6)
    assert (m.volume(xp) - m.volume(xm)) / (2 * eps) == pytest.approx(gV @ d, rel=1e-6)
    dp, dm = m.derivatives(xp, hessian=False), m.derivatives(xm, hessian=False)
    fd = (dp[1] - dm[1]) / (2 * eps)
    assert np.abs(fd - HE @ d).max() < 1e-6 * np.abs(fd).max()
    fdv = (dp[3] - dm[3]) / (2 * eps)
    assert np.abs(fdv - HV @ d).max() < 1e-6 * np.abs(fdv).max()


def test_newton_relaxation_at_imposed_volume_on_a_refined_mesh():
    """The Newton solver (gauge, inertia, KKT pattern) on a locally refined mesh: the pre-buckling
    state at dV/V = 0.02 converges, is stable (one negative pivot: the volume constraint) and its
    pressure is on the linear law (Quilliet 2012, sec. 3.1)."""
    mat = Material(2000, 0.3)
    m = model_on(mat, _band_refined(642, levels=1).geometry)
    vt = m.volume0 * 0.98
    eq = NewtonSolver(m).solve(m.project_volume(m.geometry.x0, vt), vt, np.random.default_rng(0))
    assert eq.converged and eq.stable and eq.n_negative == 1
    assert mat.linear_dv_over_v(-eq.lam / mat.landau_pressure) == pytest.approx(0.02, rel=0.05)


def _dent_radius(u):
    """Radius of a smooth, non-spherical surface over the unit direction u: a dimple,
    rho = 1 - 0.3 exp(-(1 - u.AXIS) / 0.1) (volume reduced by ~ 5 %)."""
    return 1.0 - 0.3 * np.exp(-(1.0 - u @ AXIS) / 0.1)


def test_a_state_mapped_onto_the_fine_mesh_keeps_volume_and_energy():
    """A state x = rho(x0) x0 on a smooth dimpled surface, mapped by one uniform refinement.
    Midpoints keep the piecewise-flat surface, so the volume exactly, and sit on the chords:
    their distance to the smooth surface is second order in the edge (ratio 3.7 from 162 to
    642 coarse vertices, measured). The Hermite lift puts them on the surface to third order
    (ratio 6.5, and 7.0 one level up, measured; 8 in the limit). The lifted state's energy on the
    fine mesh is within a few percent of the coarse state's (36.13 against 35.65 kappa, 642 ->
    2,562 vertices, measured), the midpoint state's is not (47.92: the fine rest hinges are
    curved, the mapped ones flat, a bending energy of order kappa per refined area)."""
    mat = Material(2000, 0.3)
    dist = {False: [], True: []}
    for n in (162, 642):
        step = R.refine(R.adaptive_mesh(build_reference(n)), np.ones(2 * n - 4, bool))
        x0 = step.coarse.geometry.x0
        xc = _dent_radius(x0)[:, None] * x0
        for lift in (False, True):
            p = step.positions(xc, lift)[n:]
            r = np.linalg.norm(p, axis=1)
            dist[lift].append(np.abs(r - _dent_radius(p / r[:, None])).max())
        mid, lifted = step.positions(xc), step.positions(xc, lift=True)
        mc, mf = model_on(mat, step.coarse.geometry), model_on(mat, step.fine.geometry)
        assert mf.volume(mid) == pytest.approx(mc.volume(xc), rel=1e-13)
    assert dist[False][0] / dist[False][1] == pytest.approx(4.0, rel=0.15)
    assert dist[True][0] / dist[True][1] > 5.5
    e_c, e_mid, e_lift = mc.energy(xc), mf.energy(mid), mf.energy(lifted)
    print(f"energy coarse {e_c:.4g}, fine midpoints {e_mid:.4g}, fine lifted {e_lift:.4g}")
    assert e_lift == pytest.approx(e_c, rel=0.05)
    assert abs(e_mid - e_c) > 3 * abs(e_lift - e_c)


def test_refine_state_maps_positions_and_drops_the_continuation():
    """refine_state maps a DeflationState's last two equilibria and keeps every other field (the
    mesh-free ones are filled with markers, so the test follows state.py's fields)."""
    coarse = R.adaptive_mesh(build_reference(162))
    step = R.refine(coarse, R.mark_band(coarse.geometry, AXIS, 0.0, 0.6))
    x0 = step.coarse.geometry.x0
    given = {"x_last": 0.9 * x0, "x_prev": 0.95 * x0, "continuation": object()}
    kwargs = {f.name: given.get(f.name, (f.name,)) for f in dataclasses.fields(DeflationState)
              if f.default is dataclasses.MISSING or f.name in given}
    state = DeflationState(**kwargs)
    fine = R.refine_state(state, step, lift=True)
    assert fine.x_last.shape == (step.fine.n_vertices, 3) and fine.continuation is None
    assert np.allclose(fine.x_last, step.positions(state.x_last, True))
    assert np.array_equal(fine.x_prev[:len(x0)], state.x_prev)
    assert all(getattr(fine, k) == v for k, v in kwargs.items() if k not in given)


def test_resolution_check():
    """Resolved: no folded faces, hinges below RESOLVED_HINGE_DEG, energy change < 1 % and the
    same W one level up; each criterion can fail on its own."""
    g = build_reference(642)
    w = lambda geom, x: 0  # noqa: E731
    fine = (g, g.x0, 100.5)
    ok = R.resolution(g, g.x0, 100.0, fine=fine, winding=w)
    assert ok.ok and ok.folded_edges == 0 and ok.max_hinge_deg < 10.0 and ok.energy_change == pytest.approx(0.005)
    assert not R.resolution(g, g.x0, 100.0).ok  # no finer state: not known to be resolved
    assert not R.resolution(g, g.x0, 100.0, fine=(g, g.x0, 102.0), winding=w).ok
    counts = iter((5, 6))
    assert not R.resolution(g, g.x0, 100.0, fine=fine, winding=lambda geom, x: next(counts)).ok
    assert not R.resolution(g, g.x0, 100.0, fine=fine, winding=w, hinge_bound_deg=5.0).ok
    x = g.x0.copy()
    x[0] = -0.5 * x[0]  # a vertex pushed through the shell: its faces fold
    folded = R.resolution(g, x, 100.0, fine=fine, winding=w)
    assert folded.folded_edges > 0 and not folded.ok


@pytest.mark.parametrize("folds", (4, 8))
def test_a_lobed_start_has_its_folds_at_its_volume(folds):
    """The W starts of the resolved-W study (deflate.lobed_start: Pogorelov's cap, opening angle
    modulated into W lobes, amplitude 0.06) at dV/V 0.6 on 2,562 vertices: exactly at the volume,
    read polygonal with W folds before any relaxation, and a different W is a different shape.
    (Unrelaxed W 6 and 10 caps read 3 and 9 on this mesh: measured, so not asserted.)"""
    model = build_model(Material(60600, 0.5), 2562)
    v_t = 0.4 * model.volume0
    x = lobed_start(model, AXIS, folds, 0.06, v_t)
    assert abs(model.volume(x) - v_t) < 1e-12 * model.volume0
    ob = observe(model, x)
    assert (ob.state, ob.folds) == ("polygonal", folds)
    assert np.allclose(ob.axis, AXIS, atol=0.05)
    other = lobed_start(model, AXIS, folds + 1, 0.06, v_t)
    assert np.abs(other - x).max() > 0.01


@pytest.mark.slow
def test_a_dimpled_equilibrium_refined_at_its_rim_and_relaxed_again():
    """The hook a deflation needs (docs/refinement.md): a one-dimple equilibrium (fvk 2000,
    nu 0.3, dV/V 0.15, 642 vertices), refined in a band about its rim, mapped (midpoints or
    lifted), relaxed at the same dV/V of the fine mesh's own rest volume: both maps reach the same
    stable equilibrium, its energy within 10 % of the coarse one's (+4.9 % measured) and its
    pressure within 3 % (0.2202 and 0.2181 DeltaP_Landau); the lifted map starts closer (energy
    +12 % against +54 %). About a minute on the loaded 2-core machine (the coarse solve from an
    inverted cap: 77 iterations)."""
    mat = Material(2000, 0.3)
    mesh = R.adaptive_mesh(build_reference(642))
    mc = model_on(mat, mesh.geometry)
    x = mc.geometry.x0.copy()
    cap = x[:, 2] > np.cos(0.6)
    x[cap, 2] = 2 * np.cos(0.6) - x[cap, 2]  # the cap above polar angle 0.6 inverted
    dv = 0.15
    vt = mc.volume0 * (1 - dv)
    eq = NewtonSolver(mc).solve(mc.project_volume(x, vt), vt, np.random.default_rng(0))
    assert eq.converged and eq.stable
    step = R.refine(mesh, R.mark_band(mesh.geometry, [0.0, 0.0, 1.0], 0.3, 1.0))
    mf = model_on(mat, step.fine.geometry)
    vtf = mf.volume0 * (1 - dv)
    start, end = {}, {}
    for lift in (False, True):
        y = step.positions(eq.x, lift)
        start[lift] = mf.energy(y) / mc.energy(eq.x) - 1
        ef = NewtonSolver(mf).solve(mf.project_volume(y, vtf), vtf, np.random.default_rng(0))
        assert ef.converged and ef.stable and ef.n_negative == 1
        end[lift] = (mf.energy(ef.x), ef.lam)
    assert end[True][0] == pytest.approx(end[False][0], rel=1e-8)
    assert end[True][0] == pytest.approx(mc.energy(eq.x), rel=0.10)
    assert end[True][1] == pytest.approx(eq.lam, rel=0.03)
    assert 0 < start[True] < start[False] / 2


# -- refinement during a deflation (deflate.refine_mesh, docs/refinement.md) ----------------------

# As in test_checkpoint.py: a thick shell on 642 vertices buckles (an axisymmetric dimple, held) near
# dV/V 0.13 within seconds; the first equilibrium after it is refined (hinge and dimple rules), once
# (interval_dv), and the run goes on to dv_max on the fine mesh.
DEFL_FVK, DEFL_NU, DEFL_NV = 800.0, 0.3, 642
DEFL_REFINE = R.RefineSettings(interval_dv=0.1, max_vertices=3000)
DEFL_SETTINGS = DeflationSettings(dv_max=0.145, seed=3, refine=DEFL_REFINE)


@pytest.fixture(scope="module")
def refined_run():
    checkpoints, meshes = [], []
    records, stop, solver = deflate(build_model(Material(DEFL_FVK, DEFL_NU), DEFL_NV), DEFL_SETTINGS,
                                    on_checkpoint=checkpoints.append, on_mesh=lambda m, s: meshes.append((m, s.k)))
    assert stop == "reached dv_max"
    return records, checkpoints, meshes, solver


def test_a_deflation_refines_after_buckling_and_goes_on_on_the_fine_mesh(refined_run):
    records, checkpoints, meshes, solver = refined_run
    events = [i for i, r in enumerate(records) if r.event.startswith("refined")]
    assert len(events) == 1 and len(meshes) == 1
    i = events[0]
    coarse, fine = records[i - 1], records[i]
    fine_mesh, k = meshes[0]
    assert coarse.state != "spherical" and all(r.state == "spherical" for r in records[:i - 1])  # after buckling
    assert fine.step == coarse.step + 1 == k and fine.dv_over_v == coarse.dv_over_v  # re-solved at the same dV/V
    assert fine.event.startswith(f"refined {DEFL_NV} -> {fine_mesh.n_vertices} vertices")
    assert DEFL_NV < fine_mesh.n_vertices <= DEFL_REFINE.max_vertices and i < len(records) - 1
    assert all(r.converged and r.stable for r in records)
    # The same state on the finer mesh: pressure and energy close (measured +3 % and -1 %).
    assert fine.pressure_over_landau == pytest.approx(coarse.pressure_over_landau, rel=0.1)
    assert fine.energy_total == pytest.approx(coarse.energy_total, rel=0.1)
    assert fine.hinge_angle_max_deg < coarse.hinge_angle_max_deg  # the refinement resolves the rim better
    # The run ends on the fine mesh; its state carries the mesh and the refinement.
    assert solver.model.geometry is fine_mesh.geometry
    assert R.mesh_quality(fine_mesh.geometry.x0, fine_mesh.geometry.faces).ok
    last = checkpoints[-1].state
    assert last.mesh is fine_mesh and last.x_last.shape == (fine_mesh.n_vertices, 3)
    (info,) = last.refinements
    assert info["outcome"] == "refined" and info["vertices"] == fine_mesh.n_vertices and info["step"] == coarse.step
    assert info["marked"]["dimple"] > 0 and info["max_generation"] == fine_mesh.generation.max() >= 2
    # Before the refinement the checkpoints are on the initial mesh.
    assert all((c.state.mesh is None) == (len(c.state.records) <= i) for c in checkpoints)
    assert all(c.state.mesh is fine_mesh for c in checkpoints if c.state.mesh is not None)


@pytest.mark.parametrize("where", ["after", "before"])
def test_a_deflation_resumed_across_the_mesh_change_gives_the_same_run(refined_run, tmp_path, where):
    """Through the file, as after a kill: from the checkpoint just after the refinement (the
    refined mesh rebuilt from the file) and from the one just before it (the last spherical
    state: the buckling and the refinement made again): the same equilibria as the
    uninterrupted run, on the same final mesh."""
    records, checkpoints, meshes, solver = refined_run
    i = next(j for j, c in enumerate(checkpoints) if c.state.mesh is not None)
    c = checkpoints[i if where == "after" else i - 1]
    assert (c.state.mesh is not None) == (where == "after")
    save_checkpoint(tmp_path / "c.npz", c)
    loaded = load_checkpoint(tmp_path / "c.npz")
    if where == "after":
        np.testing.assert_array_equal(loaded.state.mesh.geometry.faces, meshes[0][0].geometry.faces)
        np.testing.assert_array_equal(loaded.state.mesh.generation, meshes[0][0].generation)
        assert loaded.state.refinements == c.state.refinements
    again, stop, solver2 = deflate(build_model(Material(DEFL_FVK, DEFL_NU), DEFL_NV), DEFL_SETTINGS, resume=loaded)
    assert stop == "reached dv_max" and len(again) == len(records)
    for a, b in zip(records, again):
        assert a.step == b.step and a.dv_over_v == pytest.approx(b.dv_over_v, abs=1e-12) and a.event == b.event
        assert a.state == b.state and a.pressure_over_landau == pytest.approx(b.pressure_over_landau, rel=1e-7)
        assert a.energy_total == pytest.approx(b.energy_total, rel=1e-9)
    np.testing.assert_array_equal(solver2.model.geometry.faces, solver.model.geometry.faces)


def test_a_state_on_a_mesh_that_does_not_refine_the_runs_is_refused(refined_run):
    from shellinfer.solver.checkpoint import CheckpointError
    from shellinfer.solver.deflate import model_of_state

    _, checkpoints, meshes, _ = refined_run
    state = checkpoints[-1].state
    model = build_model(Material(DEFL_FVK, DEFL_NU), DEFL_NV)
    assert model_of_state(model, state).geometry is state.mesh.geometry
    g = state.mesh.geometry
    turned = R.AdaptiveMesh(reference_from_mesh(g.x0[:, [1, 2, 0]], g.faces), state.mesh.generation)
    with pytest.raises(CheckpointError, match="does not refine"):
        model_of_state(model, dataclasses.replace(state, mesh=turned))
    with pytest.raises(ValueError, match="fold probes"):
        deflate(model, dataclasses.replace(DEFL_SETTINGS, fold_probe_dv=(0.1,)))
    with pytest.raises(ValueError, match="rules"):
        R.RefineSettings(rules=("rim",))


def test_simulate_with_refinement_records_and_exports_the_final_mesh(tmp_path):
    import json

    import trimesh

    res = simulate(DEFL_FVK, DEFL_NU, vertices=DEFL_NV, dv_max=0.14, seed=3, out_dir=tmp_path, mesh_dv=(0.14,),
                   refine=R.RefineSettings(rules=("dimple",), interval_dv=0.1))
    s = json.loads((tmp_path / "summary.json").read_text())
    mesh = s["mesh"]
    assert mesh["refined"] and mesh["vertices"] > DEFL_NV and mesh["max_generation"] >= 2
    assert [r["outcome"] for r in mesh["refinements"]] == ["refined"]
    assert mesh["refinements"][0]["marked"] == {"dimple": mesh["refinements"][0]["marked"]["dimple"]}
    assert s["settings"]["refine"]["rules"] == ["dimple"] and s["vertices"] == DEFL_NV
    assert [f["vertices"] for f in mesh["rest_files"]] == [DEFL_NV, mesh["vertices"]]
    assert res.faces.shape == (mesh["faces"], 3) and res.final_positions.shape == (mesh["vertices"], 3)
    for f in mesh["rest_files"]:
        assert len(trimesh.load(tmp_path / f["file"], process=False).vertices) == f["vertices"]
    (final,) = (tmp_path / "meshes").glob("final_step*.ply")
    (at,) = (tmp_path / "meshes").glob("step*_dv0.140.ply")
    for path in (final, at):
        ply = trimesh.load(path, process=False)
        assert len(ply.vertices) == mesh["vertices"] and len(ply.faces) == mesh["faces"]
    assert res.trajectory["event"].str.startswith("refined").sum() == 1


def test_cli_refine_options_are_checked_in_one_line(tmp_path, capsys):
    from shellinfer.cli import main

    base = ["simulate", "--fvk", "800", "--poisson", "0.3", "--vertices", "42", "--out", str(tmp_path)]
    for extra, message in ((["--refine-max-levels", "2"], "need --refine"),
                           (["--refine", "dimple", "--fold-probes", "0.3"], "cannot be combined"),
                           (["--refine", "hinge", "--refine-max-levels", "0"], "--refine: max_levels")):
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_a_relaxation_stopped_by_its_wall_budget_continues_to_the_same_equilibrium(refined_run):
    """The resolved-W study's resumable levels (solver/budget.py): the deflation's refined state
    refined once more (its own marks, a second level) and relaxed by relax_refined, once without a
    budget and once with one that passes at its fourth clock reading (a counting clock: the start
    of Newton's third iteration, deterministic; the uninterrupted solve takes 4). The stopped solve hands back an iterate
    between the mapped start and the equilibrium, under the constraints it was solved at; Newton
    continued from it (budget.continue_from) ends at the uninterrupted run's equilibrium."""
    from shellinfer.solver.budget import WallBudget, WallBudgetReached, continue_from
    from shellinfer.solver.deflate import model_of_state, relax_refined

    _, checkpoints, _, _ = refined_run
    state = checkpoints[-1].state
    model = model_of_state(build_model(Material(DEFL_FVK, DEFL_NU), DEFL_NV), state)
    rs = dataclasses.replace(DEFL_REFINE, max_levels=2, max_vertices=20000)
    masks = R.deflation_marks(state.mesh, state.x_last, rs, observe(model, state.x_last))
    step = R.refine(state.mesh, np.logical_or.reduce(list(masks.values())))
    settings = dataclasses.replace(DEFL_SETTINGS, refine=rs)

    def relax(budget=None):
        return relax_refined(model, NewtonSolver(model), state, step, settings, np.random.default_rng(0), budget)

    fine, _, mapped, full, _ = relax()
    assert full.converged and full.stable and full.iterations >= 3
    reads = iter(range(1000))
    with pytest.raises(WallBudgetReached) as stop:
        relax(WallBudget(deadline=2.5, clock=lambda: next(reads)))
    stopped = stop.value.stopped
    assert stopped.linearisations == 3  # the predictor's refactorisation, then Newton's first two iterations
    assert stopped.v_target == pytest.approx(fine.volume0 * (1 - state.dv), rel=1e-14)
    assert stopped.hold is not None and np.allclose(stopped.hold.axis, state.hold_axis)
    start_gap = np.abs(mapped.x_last - full.x).max()
    assert 0 < np.abs(stopped.x - full.x).max() < start_gap and np.abs(stopped.x - mapped.x_last).max() > 0
    again, _ = continue_from(NewtonSolver(fine), stopped, np.random.default_rng(0))
    assert again.converged and again.stable and again.n_negative == full.n_negative
    assert fine.energy(again.x) == pytest.approx(fine.energy(full.x), rel=1e-10)
    assert np.abs(again.x - full.x).max() < 1e-6
