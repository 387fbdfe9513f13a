"""The paper's vertex-form bending energy as a minimised energy (energy/cotangent.py,
model.CotangentShellModel): finite-difference gradient and Hessian (with obtuse faces, so every
mixed-area branch is exercised), the default form's value against the independent |K|
implementation in energy/cotan.py, the perp form's value against Surface Evolver's own
star_perp_sq_mean_curvature numbers (tests/data/se_perp_*), the rest sphere (nearly force-free
and stationary under uniform scaling for the default form; not for Surface Evolver's), and the
pre-buckling pressure on the linear law."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from shellinfer.solver.energy import cotan, cotangent
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSolver


@pytest.fixture(scope="module", params=["cotangent", "cotangent-perp"])
def model(request):
    return build_model(Material(fvk=2.0e4, poisson=0.3), 642, request.param)


def _deformed(model, seed=0, amp=0.04):
    rng = np.random.default_rng(seed)
    x0 = model.geometry.x0
    return x0 * (1 + amp * rng.standard_normal((len(x0), 1))) + 0.5 * amp * rng.standard_normal(x0.shape)


def _n_obtuse(x, faces):
    p = [x[faces[:, i]] for i in range(3)]
    dots = [np.einsum("ij,ij->i", p[(r + 1) % 3] - p[r], p[(r + 2) % 3] - p[r]) for r in range(3)]
    return int((np.stack(dots, 1) < 0).any(1).sum())


def test_bending_gradient_and_hessian_match_finite_differences(model):
    g, m = model.geometry, model.material
    c0, ge = m.spontaneous_curvature_eff, m.surface_tension_eff
    x = _deformed(model, amp=0.06)
    assert _n_obtuse(x, g.faces) > 20  # the A_f/2 and A_f/4 branches are exercised
    perp = model.perp
    E, gr, hd = cotangent.energy_grad_hess(x, g.faces, model.pattern, c0, ge, perp=perp)
    assert E == pytest.approx(cotangent.energy(x, g.faces, g.n_vertices, c0, ge, perp), rel=1e-12)
    H = model.derivatives(x)[4].copy()
    H.data[:] = hd
    rng = np.random.default_rng(1)
    eps = 1e-6
    for _ in range(3):
        d = rng.standard_normal(x.shape)
        ep = cotangent.energy(x + eps * d, g.faces, g.n_vertices, c0, ge, perp)
        em = cotangent.energy(x - eps * d, g.faces, g.n_vertices, c0, ge, perp)
        assert (ep - em) / (2 * eps) == pytest.approx(gr @ d.ravel(), rel=1e-6)
        gp = cotangent.energy_grad_hess(x + eps * d, g.faces, model.pattern, c0, ge, perp=perp, hessian=False)[1]
        gm = cotangent.energy_grad_hess(x - eps * d, g.faces, model.pattern, c0, ge, perp=perp, hessian=False)[1]
        fd = (gp - gm) / (2 * eps)
        assert np.abs(fd - H @ d.ravel()).max() < 1e-6 * np.abs(fd).max()
    assert abs(H - H.T).max() < 1e-10 * abs(H).max()


def test_assembled_model_derivatives(model):
    x = _deformed(model, seed=2)
    E, gE, V, gV, HE, HV = model.derivatives(x)
    assert E == pytest.approx(model.energy(x), rel=1e-12)
    d = np.random.default_rng(3).standard_normal(x.size)
    eps = 1e-6
    xp, xm = x + eps * d.reshape(x.shape), x - eps * d.reshape(x.shape)
    assert (model.energy(xp) - model.energy(xm)) / (2 * eps) == pytest.approx(gE @ d, rel=1e-6)
    fd = (model.derivatives(xp, hessian=False)[1] - model.derivatives(xm, hessian=False)[1]) / (2 * eps)
    assert np.abs(fd - HE @ d).max() < 1e-6 * np.abs(fd).max()
    fdv = (model.derivatives(xp, hessian=False)[3] - model.derivatives(xm, hessian=False)[3]) / (2 * eps)
    assert np.abs(fdv - HV @ d).max() < 1e-6 * np.abs(fdv).max()


@pytest.mark.parametrize("form", ["cotangent", "cotangent-perp"])
def test_energy_terms_sum_to_the_energy(form):
    model = build_model(Material(fvk=2.0e4, poisson=0.3), 642, form)
    x = _deformed(model, seed=2)
    t = model.energy_terms(x)
    assert t["total"] == pytest.approx(model.energy(x), rel=1e-12)
    f = model.geometry.faces
    area = 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1).sum()
    assert t["area"] == pytest.approx(area, rel=1e-12)


def test_value_matches_the_independent_cotangent_implementation():
    """cotan.py takes c_v = +-|K_v| (the whole mean-curvature vector) in both terms; the default
    form its normal component in the linear term. Identical on the sphere, within a percent on a
    rough shape."""
    model = build_model(Material(fvk=2.0e4, poisson=0.3), 642, "cotangent")
    g, m = model.geometry, model.material
    for x, rel in ((g.x0, 1e-4), (_deformed(model, amp=0.01), 1e-2)):
        e_new = cotangent.energy(x, g.faces, g.n_vertices, m.spontaneous_curvature_eff, m.surface_tension_eff)
        assert e_new == pytest.approx(cotan.paper_bending_energy(x, g.faces, m.poisson), rel=rel)


DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.mark.parametrize("case", ["642", "2562"])
def test_perp_form_is_surface_evolvers_star_perp_energy(case):
    """Surface Evolver 2.70a's star_perp_sq_mean_curvature (modulus 1, h_zero = (1 + nu)/2R) and
    total area on a seeded rough 642-vertex sphere and a deflated 2,562-vertex state (dV/V 0.70),
    stored by tests/data/se_perp_reference.py: the perp form is 2 x that value + gamma_eff x area
    (modulus 2 kappa, c = 2H, c0* = 2 h_zero). Measured agreement 1e-15."""
    ref = json.loads((DATA / "se_perp_reference.json").read_text())
    meshes = np.load(DATA / "se_perp_meshes.npz")
    x, faces = meshes[f"{case}_x"], meshes[f"{case}_faces"]
    mat = Material(fvk=6.06e4, poisson=ref["poisson"])
    c0, ge = mat.spontaneous_curvature_eff, mat.surface_tension_eff
    assert c0 == pytest.approx(2 * ref["h_zero"], rel=1e-15)
    se = ref["cases"][case]
    expected = 2 * se["bend_value"] + ge * se["total_area"]
    n = len(x)
    assert cotangent.energy(x, faces, n, c0, ge, perp=True) == pytest.approx(expected, rel=1e-12)
    pattern = cotangent.build_star_pattern(faces, n)
    assert cotangent.energy_grad_hess(x, faces, pattern, c0, ge, perp=True, hessian=False)[0] == pytest.approx(
        expected, rel=1e-12)
    # Not the mixed-area normal-only form the project called star_perp before (30-50 % off here).
    a, s, _, _ = cotangent.vertex_terms(x, faces, n)
    mixed = float(np.sum(s * s / (2 * a) - c0 * s + (0.5 * c0 * c0 + ge) * a))
    assert abs(mixed / expected - 1) > 0.1
    if case == "642":  # the stored datafile is the one these meshes give
        spec = importlib.util.spec_from_file_location("se_perp_reference", DATA / "se_perp_reference.py")
        script = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(script)
        assert script.datafile(x, faces) == (DATA / "se_perp_642.fe").read_text()


@pytest.mark.parametrize("vertices", [642, 2562])
@pytest.mark.parametrize("form", ["cotangent", "cotangent-perp"])
def test_rest_sphere_force_and_scale_stationarity(vertices, form):
    """The default form: the rest icosphere nearly force-free and stationary under scaling.
    Surface Evolver's form is neither on an icosphere: its barycentric areas and |N|/6 differ
    between the five- and six-fold vertices, leaving a residual force of 0.21 / 0.82 / 3.3
    DeltaP_L (max per vertex area) at 642 / 2,562 / 10,242 vertices (it grows 4x per level), and a
    scaling derivative of -2.3e-2 / -5.8e-3 / -1.4e-3 of the energy (it falls as 1/N)."""
    m = build_model(Material(fvk=9330, poisson=0.5), vertices, form)
    g = m.geometry
    E, gE, V, gV, _, _ = m.derivatives(g.x0, hessian=False)
    # Residual force density with the best pressure removed, against the buckling pressure.
    lam = (gE @ gV) / (gV @ gV)
    f = (np.abs(gE - lam * gV).reshape(-1, 3).max(1) / g.vertex_areas()).max() / m.material.landau_pressure
    # Derivative under x -> (1 + e) x: the c0* and gamma_eff terms cancel (Quilliet 2012, eq. (6)).
    e = 1e-5
    dE = (m.energy((1 + e) * g.x0) - m.energy((1 - e) * g.x0)) / (2 * e) / E
    if form == "cotangent":
        assert f < 1e-3  # 2e-4 measured at 642-10,242 vertices
        assert abs(dE) < 1e-4
    else:
        assert 0.8 * 0.206 * vertices / 642 < f < 1.2 * 0.206 * vertices / 642
        assert 0.8 * 15 / vertices < -dE < 1.2 * 15 / vertices


def test_prebuckling_pressure_on_the_linear_law():
    mat = Material(9330, 0.5)
    m = build_model(mat, 2562, "cotangent")
    s = NewtonSolver(m)
    rng = np.random.default_rng(0)
    x = m.geometry.x0
    for dv in (0.01, 0.02):
        vt = m.volume0 * (1 - dv)
        eq = s.solve(m.project_volume(x, vt), vt, rng)
        assert eq.converged and eq.stable
        x = eq.x
        p = -eq.lam / mat.landau_pressure
        assert mat.linear_dv_over_v(p) == pytest.approx(dv, rel=0.05)


def test_tangential_term_penalises_an_in_plane_zigzag():
    """Surface Evolver's star_perp form ignores the tangential part g_t of the area gradient; the
    default form adds |g_t|^2 / 2a. A vertex pushed tangentially out of the centre of its star
    (an in-plane zig-zag, normal curvature nearly unchanged) costs the default form more than
    the perp one, by about its |g_t|^2 / 2a."""
    mat = Material(9330, 0.5)
    full, perp = (build_model(mat, 2562, f) for f in ("cotangent", "cotangent-perp"))
    g = full.geometry
    x = g.x0.copy()
    rng = np.random.default_rng(4)
    t = rng.standard_normal(x.shape)
    t -= np.einsum("ij,ij->i", t, x)[:, None] * x  # tangential
    x = x + 0.3 * g.mean_edge_length * t
    d_full = full._bend(x) - full._bend(g.x0)
    d_perp = perp._bend(x) - perp._bend(g.x0)

    def tangential(y):
        a, s, _, g2 = cotangent.vertex_terms(y, g.faces, g.n_vertices)
        return 0.5 * np.sum((g2 - s * s) / a)

    d_tan = tangential(x) - tangential(g.x0)
    assert d_full > d_perp + 1.0
    assert d_full - d_perp == pytest.approx(d_tan, rel=0.25)


def test_simulate_cli_with_the_cotangent_form(tmp_path):
    """`shellinfer simulate --bending cotangent` runs, records the form, and its pre-buckling
    pressure is the Koiter run's (both on the linear law); a bad form is a one-line error."""
    import json
    import subprocess
    import sys

    from shellinfer.solver import simulate

    base = ["--fvk", "9330", "--poisson", "0.3", "--vertices", "642", "--dv-max", "0.01", "--no-progress"]
    p = subprocess.run([sys.executable, "-m", "shellinfer.cli", "simulate", *base, "--bending", "cotangent",
                        "--out", str(tmp_path)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["settings"]["bending"] == "cotangent" and "cotangent" in s["settings"]["energy"]
    koiter = simulate(9330, 0.3, vertices=642, dv_max=0.01)
    import pandas as pd

    t = pd.read_csv(tmp_path / "trajectory.csv")
    assert t["pressure_over_landau"].iloc[-1] == pytest.approx(koiter.trajectory["pressure_over_landau"].iloc[-1], rel=0.01)
    bad = subprocess.run([sys.executable, "-m", "shellinfer.cli", "simulate", *base, "--bending", "dihedral",
                          "--out", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "invalid choice" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
