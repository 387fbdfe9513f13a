"""The deflation's predictor: the tangent step taken at the fraction of lowest energy
(deflate._lowest_along, NewtonSettings.predictor_fractions)."""

import numpy as np
import pytest

from shellinfer.solver.deflate import _lowest_along
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import Continuation, NewtonSettings, NewtonSolver


def _case():
    """A 162-vertex shell at rest, a step of 3 % of the volume along a seeded smooth field that
    overshoots (its full length costs more energy than half of it)."""
    model = build_model(Material(800.0, 0.3), 162)
    solver = NewtonSolver(model)
    x = model.geometry.x0
    rng = np.random.default_rng(5)
    d = 0.05 * (x @ rng.standard_normal((3, 3))) - 0.03 * x
    return model, solver, x, d, model.volume0 * 0.97


def test_the_start_is_the_projected_candidate_of_lowest_energy():
    model, solver, x, d, v_t = _case()
    fractions = (1.0, 0.5, 0.25)
    got = _lowest_along(solver, x, d, v_t, Continuation(), fractions)
    starts = [solver.project(x + f * d, v_t) for f in fractions]
    energies = [model.energy(s) for s in starts]
    assert energies[0] > min(energies)  # the case overshoots: the choice matters
    np.testing.assert_array_equal(got, starts[int(np.argmin(energies))])
    assert abs(model.volume(got) - v_t) < 1e-10 * model.volume0


def test_the_fractions_are_a_tuple_of_positive_numbers():
    """A single number (as `--set newton.predictor_fractions=0.5` gives) is one fraction; none, or a
    fraction <= 0, is refused when the settings are made, not mid-deflation."""
    assert NewtonSettings().predictor_fractions == (1.0,)
    assert NewtonSettings(predictor_fractions=0.5).predictor_fractions == (0.5,)
    assert NewtonSettings(predictor_fractions=[1, 0.5]).predictor_fractions == (1.0, 0.5)
    for bad in ((), (1.0, 0.0), (-0.5,)):
        with pytest.raises(ValueError, match="predictor_fractions"):
            NewtonSettings(predictor_fractions=bad)
