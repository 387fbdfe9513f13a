"""The solver against the paper's published results (Quilliet 2012, eqs. (7)-(12), secs. 3-5), on
10,242 vertices, and its own converged fold count on locally refined meshes (issue 23), which is not
the paper's W = 0.94 (d/R)^-1/2.

Slow (minutes to tens of minutes each on 2 cores): run with
    cd tests && python -m pytest -q --rootdir=.. -c ../pyproject.toml -m slow solver
"""

import dataclasses

import numpy as np
import pytest

from shellinfer.laws import folds_deflated
from shellinfer.solver import Material, simulate

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("bending", ["koiter", "cotangent"])
def test_first_buckling_gamma_9330_nu_05(bending):
    """d/R = 0.031: buckles at dV/V ~ 0.031, DeltaP ~ 2/sqrt(3(1-nu^2)) DeltaP_L (within 25 %),
    with either bending discretisation."""
    res = simulate(9330, 0.5, vertices=10242, dv_max=0.05, bending=bending)
    s = res.summary
    assert s["buckle1_dv_over_v"] is not None
    assert s["buckle1_dv_over_v"] == pytest.approx(0.031, rel=0.25)
    assert s["buckle1_pressure_over_landau"] == pytest.approx(Material(9330, 0.5).buckle1_pressure_theory, rel=0.25)


def test_auxetic_shell_buckles_late_gamma_4666_nu_m08():
    """d/R = 0.0304, nu = -0.8: still spherical at dV/V = 0.150, buckled by 0.18 (paper fig. 3)."""
    res = simulate(4666, -0.8, vertices=10242, dv_max=0.18)
    df = res.trajectory
    before = df[df.dv_over_v <= 0.150 + 1e-9]
    assert (before.state == "spherical").all()
    assert df.state.iloc[-1] != "spherical"


def _refined_once(mat, mesh, x, state, settings, rng):
    """One level of issue 23's local refinement (benchmarks/resolved_w.py): the state at ``x`` on
    ``mesh`` marked at its hinges and dimple band, refined, carried over and relaxed at the same
    volume with the dimple held. Returns (fine mesh, fine model, equilibrium)."""
    from shellinfer.solver.deflate import observe, relax_refined
    from shellinfer.solver.model import model_on
    from shellinfer.solver.newton import NewtonSolver
    from shellinfer.solver.refine import deflation_marks, refine

    coarse = model_on(mat, mesh.geometry)
    here = dataclasses.replace(state, x_last=x, x_prev=None, continuation=None, mesh=mesh)
    marks = deflation_marks(mesh, x, settings.refine, observe(coarse, x))
    step = refine(mesh, np.logical_or.reduce(list(marks.values())))
    fine, _, _, eq, _ = relax_refined(coarse, NewtonSolver(coarse, settings.newton), here, step, settings, rng)
    return step.fine, fine, eq


def test_refined_fold_count_gamma_14900_nu_05(tmp_path):
    """The fold count of the refined model (issue 23, docs/resolved_w.md), not the paper's law: the
    2,562-vertex deflation of d/R = 0.0246 (gamma 1.49e4, nu 0.5) to dV/V 0.6 (W 5 on that mesh),
    refined twice at its hinges and dimple band (~6,400, then ~21,000 vertices) and relaxed at the same
    volume, is a stable W = 4 square on both levels, its energy changing by < 3 % under the second
    refinement (measured: 122.12 -> 130.90 -> 134.28 kappa, +2.6 %), where W = 0.94 (d/R)^-1/2 = 6.0.
    ~15-25 min on 2 cores."""
    from shellinfer.solver.checkpoint import load_checkpoint
    from shellinfer.solver.deflate import DeflationSettings, observe
    from shellinfer.solver.refine import RefineSettings, adaptive_mesh
    from shellinfer.solver.mesh import build_reference

    mat = Material(1.49e4, 0.5)
    res = simulate(1.49e4, 0.5, vertices=2562, dv_max=0.6, out_dir=tmp_path, mesh_dv=(), final_mesh=False)
    assert res.summary["stop_reason"] == "reached dv_max"
    state = load_checkpoint(tmp_path / "checkpoint.npz").state
    settings = DeflationSettings(dv_max=0.6, seed=0, refine=RefineSettings(max_levels=2, max_vertices=200000))
    rng = np.random.default_rng(0)
    mesh, x, energies = adaptive_mesh(build_reference(2562)), state.x_last, []
    for level in (1, 2):
        mesh, model, eq = _refined_once(mat, mesh, x, state, settings, rng)
        x = eq.x
        ob = observe(model, x)
        assert eq.converged and eq.stable, level
        assert ob.state == "polygonal" and ob.folds == 4, (level, ob.state, ob.folds)
        energies.append(model.energy(x))
    assert mesh.n_vertices > 15000
    assert abs(energies[1] / energies[0] - 1) < 0.03
    assert abs(float(folds_deflated(mat.d_over_r)) - 6.0) < 0.05  # what the paper's law says here
