"""Cross-check of the two bending discretisations on a buckled equilibrium: the minimised
discrete Koiter energy against the paper's vertex form (cotangent mean curvature, mixed
Voronoi areas, c0* and gamma_eff), measured relative to the rest sphere. They are the same
continuum energy (Quilliet 2012, eq. (6)); on buckled states of 2,562 vertices they agree within ~4 %."""

import numpy as np
import pytest

from shellinfer.solver.deflate import mirror_buckled
from shellinfer.solver.energy import bending, cotan
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSolver


def test_koiter_and_cotangent_forms_agree_on_a_buckled_shell():
    mat = Material(9330, 0.5)
    m = build_model(mat, 2562)
    g = m.geometry
    solver = NewtonSolver(m)
    rng = np.random.default_rng(0)
    v_t = m.volume0 * (1 - 0.06)
    eq = solver.solve(m.project_volume(mirror_buckled(m, v_t, np.array([0.0, 0.6, 0.8])), v_t), v_t, rng)
    assert eq.converged and eq.stable
    # Buckled: pressure far below the buckling pressure, one dimple.
    assert -eq.lam / mat.landau_pressure < 0.4
    e_koiter = bending.energy(eq.x, g.stencil, m.s0, m.K_bend)
    e_paper = cotan.paper_bending_energy(eq.x, g.faces, 0.5) - cotan.paper_bending_energy(g.x0, g.faces, 0.5)
    assert e_koiter == pytest.approx(e_paper, rel=0.06)
