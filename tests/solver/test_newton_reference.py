"""The deflation's trajectory against a stored one (tests/data/deflation_reference_fvk800_nu0.3_642.csv),
written by the solver before Newton became a function of (solver, positions, volume, continuation)
(commit 5de3a37, ``DeflationSettings(dv_max=0.16, seed=3)`` on 642 vertices, fvk 800, nu 0.3: 17
equilibria, the buckling start and the dimple hold included).

Solved with a fresh factorisation every iteration (``NewtonSettings(krylov=False)``, the path of that
commit) the restructuring keeps it exactly: the same equilibria, states, W, stability and Newton
iteration counts, pressures and energies to rounding (on the machine that wrote the file they were
bit-identical; another CPU's MKL may round otherwise); this is the default. With the Krylov steps on
(``krylov=True``, krylov.py) the steps, hence the iteration counts, differ, and the trajectory must be the same physics:
the same equilibria, states, W, stability and escapes, pressures within the Newton tolerance
(``gtol`` x DeltaP_Landau; measured 4.8e-9) and energies within ``gtol`` relative (measured 3.4e-10
where the energy is not zero). The same is required with the predictor started at the lower-energy of
the full and half tangent step (``predictor_fractions=(1.0, 0.5)``); on this short case the full
step is always the lower (measured: the same iteration counts, pressures within 4e-15), so that
run checks only that the choice leaves a well-predicted path alone (test_deflate_predictor checks
the choice itself)."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shellinfer.solver.deflate import DeflationSettings, deflate
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSettings

REFERENCE = Path(__file__).parents[1] / "data" / "deflation_reference_fvk800_nu0.3_642.csv"


def _trajectory(**newton):
    ref = pd.read_csv(REFERENCE)
    model = build_model(Material(800.0, 0.3), 642)
    records, stop, _ = deflate(model, DeflationSettings(dv_max=0.16, seed=3, newton=NewtonSettings(**newton)))
    assert stop == "reached dv_max" and len(records) == len(ref)
    got = pd.DataFrame([vars(r) for r in records])
    assert "axisymmetric" in set(ref.state)  # the case buckles (the hold is then on)
    return got, ref


def test_the_direct_trajectory_is_the_stored_one():
    got, ref = _trajectory(krylov=False)
    for col in ("step", "state", "folds", "stable", "newton_iterations", "escapes"):
        assert list(got[col]) == list(ref[col]), col
    np.testing.assert_array_equal(got.dv_over_v, ref.dv_over_v)
    np.testing.assert_allclose(got.pressure_over_landau, ref.pressure_over_landau, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(got.energy_total, ref.energy_total, rtol=1e-9, atol=1e-20)


@pytest.mark.parametrize("newton", [dict(krylov=True), dict(predictor_fractions=(1.0, 0.5))], ids=["krylov", "predictor"])
def test_another_path_is_the_same_physics(newton):
    got, ref = _trajectory(**newton)
    gtol = NewtonSettings().gtol
    for col in ("step", "state", "folds", "stable", "escapes"):
        assert list(got[col]) == list(ref[col]), col
    assert got.converged.all()
    np.testing.assert_array_equal(got.dv_over_v, ref.dv_over_v)
    np.testing.assert_allclose(got.pressure_over_landau, ref.pressure_over_landau, rtol=0, atol=gtol)
    np.testing.assert_allclose(got.energy_total, ref.energy_total, rtol=gtol, atol=gtol * ref.energy_total.abs().max())
