"""Newton at imposed volume: pre-buckling pressure against the linear law (Quilliet 2012,
sec. 3.2), inertia, and the simulate API / CLI contract."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from shellinfer.solver import Material, simulate
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import Continuation, NewtonSolver, find_equilibrium, tangent_predictor


def test_prebuckling_pressure_follows_linear_law():
    """DeltaV/V = 3 (1 - nu)/2 (d/R) DeltaP / DeltaP_Landau before buckling, within 5 %.
    2562 vertices: edge 0.075 R against an elastic length 0.10 R at fvk = 9330."""
    mat = Material(9330, 0.5)
    model = build_model(mat, 2562)
    solver = NewtonSolver(model)
    rng = np.random.default_rng(0)
    x = model.geometry.x0
    for dv in (0.004, 0.008, 0.016):
        eq = solver.solve(x, model.volume0 * (1 - dv), rng)
        assert eq.converged and eq.stable
        x = eq.x
        p = -eq.lam / mat.landau_pressure
        assert dv == pytest.approx(mat.linear_dv_over_v(p), rel=0.05)
        assert eq.n_negative in (1, None)


def test_simulate_writes_the_documented_outputs(tmp_path):
    res = simulate(9330, 0.3, vertices=642, dv_max=0.03, out_dir=tmp_path, mesh_dv=(0.01,))
    df = pd.read_csv(tmp_path / "trajectory.csv")
    for col in ("dv_over_v", "pressure_over_landau", "energy_stretch", "energy_bend", "energy_surface",
                "state", "folds", "rim_angle_rad", "rim_radius_over_r", "depth_over_r", "converged"):
        assert col in df.columns
    assert df["converged"].all()
    assert df["dv_over_v"].is_monotonic_increasing and df["dv_over_v"].iloc[-1] == pytest.approx(0.03)
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("fvk", "poisson", "d_over_r", "vertices", "steps", "wall_seconds", "seed", "buckle1_dv_over_v",
                "buckle1_pressure_over_landau", "buckle2_dv_over_v", "folds_deflated", "pressure_min_over_landau",
                "versions", "settings", "solver_version"):
        assert key in s
    assert s["vertices"] == 642 and s["seed"] == 0
    assert list((tmp_path / "meshes").glob("*.ply"))
    import trimesh

    mesh = trimesh.load(next((tmp_path / "meshes").glob("step*.ply")), process=False)
    assert len(mesh.vertices) == 642
    # The rest shell beside them, vertex for vertex (`shellinfer observe --rest`).
    rest = trimesh.load(tmp_path / "meshes" / "rest.ply", process=False)
    assert (np.asarray(rest.faces) == np.asarray(mesh.faces)).all()
    assert np.allclose(np.linalg.norm(rest.vertices, axis=1), 1.0)
    assert res.summary["steps"] == len(df)


def test_vertices_are_rounded_to_an_icosphere():
    res = simulate(1000, 0.3, vertices=600, dv_max=0.004)
    assert res.summary["vertices"] == 642 and res.summary["vertices_requested"] == 600


@pytest.mark.parametrize("args,msg", [
    (["--fvk", "0", "--poisson", "0.3"], "--fvk must be a positive"),
    (["--fvk", "100", "--poisson", "-1"], "--poisson must lie in (-1, 1)"),
    (["--fvk", "100", "--poisson", "0.3", "--dv-max", "1.2"], "--dv-max must lie in (0, 1)"),
    (["--fvk", "100", "--poisson", "0.3", "--fold-probes", "0.4", "1.5"], "--fold-probes values must lie in (0, 1)"),
])
def test_cli_bad_arguments_one_line(tmp_path, args, msg):
    p = subprocess.run([sys.executable, "-m", "shellinfer.cli", "simulate", *args, "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert msg in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_cli_unwritable_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    p = subprocess.run([sys.executable, "-m", "shellinfer.cli", "simulate", "--fvk", "100", "--poisson", "0.3",
                        "--out", str(blocker / "sub")], capture_output=True, text=True)
    assert p.returncode == 2 and "cannot write to output directory" in p.stderr


def test_scipy_fallback_agrees_with_pardiso():
    """The SuperLU fallback (no inertia: stability by LOBPCG) finds the same equilibrium."""
    from shellinfer.solver.linalg import HAVE_PARDISO
    from shellinfer.solver.newton import NewtonSettings

    mat = Material(9330, 0.3)
    model = build_model(mat, 642)
    rng = np.random.default_rng(0)
    v_t = model.volume0 * (1 - 0.01)
    eq_s = NewtonSolver(model, NewtonSettings(backend="scipy")).solve(model.geometry.x0, v_t, rng)
    assert eq_s.converged and eq_s.stable
    if HAVE_PARDISO:
        eq_p = NewtonSolver(model).solve(model.geometry.x0, v_t, rng)
        assert eq_p.lam == pytest.approx(eq_s.lam, rel=1e-8)


@pytest.mark.skipif(not __import__("shellinfer.solver.linalg", fromlist=["HAVE_PARDISO"]).HAVE_PARDISO,
                    reason="the check keeps PARDISO's inertia; without it stability is probed by LOBPCG")
def test_gradient_first_check_finds_the_same_equilibrium():
    """Ending an equilibrium on a gradient-only check (the inertia of the factorisation behind
    the last full Newton step) gives the same state, multiplier and stability as refactorising
    there, with one factorisation fewer per equilibrium."""
    from shellinfer.solver.newton import NewtonSettings

    mat = Material(9330, 0.5)
    model = build_model(mat, 642)
    out = {}
    for check in (True, False):
        solver = NewtonSolver(model, NewtonSettings(check_gradient_first=check))
        rng = np.random.default_rng(0)
        x, eqs, cont = model.geometry.x0, [], Continuation()
        for dv in (0.004, 0.008, 0.012):
            v_t = model.volume0 * (1 - dv)
            x0 = tangent_predictor(solver, cont, x, v_t) if eqs else x
            assert x0 is not None  # the factorisation behind the last step serves the predictor
            eq, cont = find_equilibrium(solver, solver.project(x if x0 is None else x0, v_t), v_t, cont, rng)
            assert eq.converged and eq.stable
            x = eq.x
            eqs.append(eq)
        out[check] = (eqs, solver.counters.factorizations, solver.counters.gradient_checks)
    (new, f_new, checks), (old, f_old, none) = out[True], out[False]
    assert checks >= 3 and none == 0 and f_new <= f_old - 3
    for a, b in zip(new, old):
        assert a.lam == pytest.approx(b.lam, rel=1e-7)
        assert np.abs(a.x - b.x).max() < 1e-7
        assert a.n_negative == b.n_negative and a.residual < 1e-6


def _shrunk_sphere(model, dv):
    """A slightly perturbed sphere shrunk to dV/V = dv, far beyond the first buckling: a saddle
    whose tangent-space Hessian needs the regularising shift."""
    rng = np.random.default_rng(1)
    x = model.geometry.x0 * (1 - dv) ** (1 / 3)
    return x + 1e-3 * model.geometry.mean_edge_length * rng.standard_normal(x.shape)


def test_a_carried_over_shift_neither_stalls_the_solve_nor_outlives_a_failed_attempt():
    """The regularising shift of the saddle regime is carried from solve to solve as the next
    search's start. A huge one (a divergent attempt's: up to 6^30 x per inertia search) made the
    step vanish below the energy's round-off; until solver 0.7.1 the attempt then stopped at its
    first saddle iteration and left the shift to the next attempt, which stopped the same way
    (measured here: 1e20 -> unconverged after 1 iteration, shift left at 2.5e19; a stiff table
    run was truncated so). Now the shift is searched afresh when it gives no descent, and a
    failed attempt leaves none behind: the next attempt is the fresh solver's."""
    model = build_model(Material(2000, 0.3), 642)
    v_t = model.volume0 * (1 - 0.15)
    fresh = NewtonSolver(model)
    x = fresh.project(_shrunk_sphere(model, 0.15), v_t)
    ref = fresh.solve(x, v_t, np.random.default_rng(0))
    assert ref.converged and ref.stable

    solver = NewtonSolver(model)
    huge = Continuation(mu_pd=1e20)
    eq, _ = find_equilibrium(solver, x, v_t, huge, np.random.default_rng(0))
    assert eq.converged and eq.stable and eq.residual < 1e-6

    failed, cont = find_equilibrium(solver, x, v_t, huge, np.random.default_rng(0), max_iter=2)
    assert not failed.converged and cont.mu_pd is None
    again, _ = find_equilibrium(solver, x, v_t, cont, np.random.default_rng(0))
    assert again.converged and again.iterations == ref.iterations
    assert model.energy(again.x) == pytest.approx(model.energy(ref.x), rel=1e-12)


def test_a_long_step_without_descent_is_shortened_by_a_shift():
    """A stable iterate whose long Newton step found no descent takes the step of A + mu I instead,
    mu raised until no vertex moves more than unchecked_step_edges; it must lower the energy at
    imposed volume (the attempt ended there up to solver 0.9.0). Here from a sphere shrunk 1 %
    with 0.5 edge of seeded noise (642 vertices): its Newton step moves ~0.5-1 edge."""
    from dataclasses import replace

    from shellinfer.solver import newton

    model = build_model(Material(9330, 0.3), 642)
    solver = NewtonSolver(model, replace(newton.NewtonSettings(), unchecked_step_edges=0.05))
    h = model.geometry.mean_edge_length
    v_t = model.volume0 * 0.97
    x = model.geometry.x0 * 0.99 + 0.5 * h * np.random.default_rng(4).uniform(-1, 1, model.geometry.x0.shape)
    x = solver.project(x, v_t)
    cons = solver.constraints(v_t, None)
    lin = solver.linearise(x, cons)
    p = newton._Progress(x=x, trust=2.0, mu_pd=None, eigvec=None, lin=lin)
    d_max = np.linalg.norm(newton._newton_direction(solver, solver.inertia(lin)[0], lin, x.shape), axis=1).max()
    assert d_max > 0.05 * h  # the full step would not be taken unchecked
    out = newton._shortened_step(solver, p, lin, cons, d_max)
    assert isinstance(out, newton._Progress)
    assert np.linalg.norm(out.x - x, axis=1).max() <= 0.05 * h * 1.01
    assert model.energy(out.x) < model.energy(x)
