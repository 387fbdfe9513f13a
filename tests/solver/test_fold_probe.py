"""Fold-branch selection (deflate.probe_folds) on 2,562-vertex shells at dV/V = 0.6.

Mechanism tests (2,562 vertices under-resolve gamma = 6.06e4, edge 0.68 sqrt(dR); the physics
verdict needs 10,242 vertices, see probe_folds). Measured: at gamma = 6.06e4, nu = 0.5 a W = 6 cap
relaxes to a lower energy than a W = 4 one on this mesh, so the probe must switch W4 -> W6; at gamma = 9330, nu = 0.3 W = 4 is
not the lowest: the W + 1, W + 2 caps relax to a W = 3 state of lower energy (measured 1.5 kappa),
which the probe then continues; it never continues a state of higher energy.
"""

from dataclasses import replace

import numpy as np
import pytest
from shellinfer.solver.deflate import DeflationSettings, observe, pogorelov_cap, probe_folds, release_hold
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import Continuation, NewtonSolver, find_equilibrium

AXIS = np.array([0.7, 0.1, -0.7]) / np.linalg.norm([0.7, 0.1, -0.7])


def _w_state(fvk, nu, W, dv=0.6):
    model = build_model(Material(fvk, nu), 2562)
    v_t = model.volume0 * (1 - dv)
    x = model.project_volume(pogorelov_cap(model.geometry.x0, AXIS, dv * model.volume0, W, 0.06), v_t)
    solver = NewtonSolver(model)
    eq, cont = find_equilibrium(solver, x, v_t, Continuation(hold=solver.hold_at(x, AXIS)), np.random.default_rng(0),
                                max_iter=200)
    assert eq.converged and eq.stable
    ob = observe(model, eq.x)
    assert ob.state == "polygonal" and ob.folds == W
    return model, (solver, cont), eq, ob, v_t


def test_probe_switches_to_the_lower_energy_fold_branch():
    model, (solver, cont), eq, ob, v_t = _w_state(60600, 0.5, 4)
    e4 = model.energy(eq.x)
    # The W + 2 cap is built about the axis it is given; its relaxed minimum depends on that axis to
    # a few tenths of a degree (the observed axis, 0.35 deg from the seeded one, relaxes to a W = 6
    # state above this W = 4 one), so the probe is given the axis the state was seeded on.
    new, note, _ = probe_folds(model, solver, eq, replace(ob, axis=tuple(AXIS)), v_t,
                               DeflationSettings(fold_probe_offsets=(2,)), np.random.default_rng(1), cont)
    assert note.startswith("W4 -> W6")
    assert new.converged and new.stable
    assert model.energy(new.x) < e4 - 0.5  # measured 1.6 kappa lower
    assert observe(model, new.x).folds == 6
    assert abs(model.volume(new.x) - v_t) < 1e-9 * model.volume0


@pytest.mark.slow
def test_probe_never_raises_the_energy():
    """gamma = 9330, nu = 0.3: the W + 1, W + 2 caps relax (measured) to a W = 3 state 1.5 kappa
    below this W = 4 one; whatever is continued is converged, stable, at volume, and not higher."""
    model, (solver, cont), eq, ob, v_t = _w_state(9330, 0.3, 4)
    e4 = model.energy(eq.x)
    new, note, _ = probe_folds(model, solver, eq, ob, v_t, DeflationSettings(fold_probe_offsets=(1, 2)),
                               np.random.default_rng(1), cont)
    assert new.converged and new.stable
    assert model.energy(new.x) <= e4 * (1 + 1e-9)
    assert abs(model.volume(new.x) - v_t) < 1e-9 * model.volume0
    assert (note == "") == (model.energy(new.x) == pytest.approx(e4, rel=1e-6))


def test_hold_release_gives_a_free_equilibrium_of_lower_energy():
    """This procedural W = 4 state is held at the cap's own dimple position: the hold's reaction is
    measured at several % of DeltaP_Landau (tens of % of the pressure). Released, the free state
    is an equilibrium without the hold, of lower (or equal) energy at the same volume."""
    model, (solver, cont), eq, ob, v_t = _w_state(60600, 0.5, 4)
    assert eq.hold_force > 0.01
    new, note, cont = release_hold(model, solver, eq, v_t, DeflationSettings(), np.random.default_rng(2), cont)
    assert note.startswith("hold released"), note
    assert new.converged and new.stable and new.hold_force == 0.0
    assert model.energy(new.x) <= model.energy(eq.x) * (1 + 1e-9)
    assert abs(model.volume(new.x) - v_t) < 1e-9 * model.volume0
    assert cont.hold is not None  # re-anchored for the next steps
