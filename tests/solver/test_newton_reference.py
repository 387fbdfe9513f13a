"""The deflation's trajectory against a stored one (tests/data/deflation_reference_fvk800_nu0.3_642.csv),
written by the solver before Newton became a function of (solver, positions, volume, continuation)
(commit 5de3a37, ``DeflationSettings(dv_max=0.16, seed=3)`` on 642 vertices, fvk 800, nu 0.3: 17
equilibria, the buckling start and the dimple hold included). The restructuring and any later
speed change must keep it: the same equilibria, states, W, stability and Newton iteration counts,
and pressures and energies to the Newton tolerance's effect (on the machine that wrote the file they
were bit-identical; another CPU's MKL may round otherwise)."""

from pathlib import Path

import numpy as np
import pandas as pd

from shellinfer.solver.deflate import DeflationSettings, deflate
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model

REFERENCE = Path(__file__).parents[1] / "data" / "deflation_reference_fvk800_nu0.3_642.csv"


def test_the_trajectory_is_the_stored_one():
    ref = pd.read_csv(REFERENCE)
    model = build_model(Material(800.0, 0.3), 642)
    records, stop, _ = deflate(model, DeflationSettings(dv_max=0.16, seed=3))
    assert stop == "reached dv_max" and len(records) == len(ref)
    got = pd.DataFrame([vars(r) for r in records])
    for col in ("step", "state", "folds", "stable", "newton_iterations", "escapes"):
        assert list(got[col]) == list(ref[col]), col
    np.testing.assert_array_equal(got.dv_over_v, ref.dv_over_v)
    np.testing.assert_allclose(got.pressure_over_landau, ref.pressure_over_landau, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(got.energy_total, ref.energy_total, rtol=1e-9, atol=1e-20)
    assert "axisymmetric" in set(ref.state)  # the case buckles (the hold is then on)
