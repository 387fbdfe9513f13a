"""State resampling of one run onto the DeltaV/V nodes (tables/assemble.py)."""

import numpy as np
import pandas as pd

from shellinfer.tables.assemble import _resample_run


def _rows(states):
    dv = np.linspace(0.0, 0.8, len(states))
    return pd.DataFrame({"dv_over_v": dv, "pressure_over_landau": np.linspace(0, 1, len(states)),
                         "state": states, "rim_angle_rad": np.where(np.array(states) == "spherical", np.nan, 1.0)})


def test_states_are_the_nearest_equilibrium():
    rows = _rows(["spherical", "spherical", "axisymmetric", "polygonal", "polygonal"])
    cov, _, state, _ = _resample_run(rows, np.array([0.0, 0.21, 0.39, 0.61, 0.8]))
    assert cov.all() and list(state) == ["spherical", "spherical", "axisymmetric", "polygonal", "polygonal"]


def test_spherical_after_buckling_is_an_observer_failure():
    """A deep depression the observer lost (read `spherical` after dimpled rows) does not make the
    node spherical: it takes the nearest correctly read state; the true pre-buckling sphere stays."""
    rows = _rows(["spherical", "axisymmetric", "polygonal", "spherical", "spherical"])
    _, _, state, rim = _resample_run(rows, np.array([0.0, 0.2, 0.4, 0.6, 0.8]))
    assert list(state) == ["spherical", "axisymmetric", "polygonal", "polygonal", "polygonal"]
    assert np.isfinite(rim[3:]).all()


def test_a_run_is_used_up_to_its_first_state_with_folded_faces():
    """From solver 0.7.2 a trajectory records ``folded_edges`` (faces folded onto each other: the
    mesh does not resolve the state). That equilibrium and the deeper ones are left out; older
    runs (-1, or no column) are used whole."""
    from shellinfer.tables.assemble import _converged_rows, _first_folded_dv

    rows = _rows(["spherical", "axisymmetric", "polygonal", "polygonal", "polygonal"])
    rows["converged"] = True
    rows["folds"] = [0, 0, 4, 4, 3]
    assert _first_folded_dv(rows) == np.inf and len(_converged_rows(rows)) == 5
    rows["folded_edges"] = [-1, -1, -1, -1, -1]
    assert _first_folded_dv(rows) == np.inf and len(_converged_rows(rows)) == 5
    rows["folded_edges"] = [0, 0, 0, 12, 0]  # the last one unfolded again: still downstream of a fold
    assert _first_folded_dv(rows) == rows["dv_over_v"].iloc[3]
    used = _converged_rows(rows)
    assert list(used["dv_over_v"]) == list(rows["dv_over_v"].iloc[:3])
    cov, _, _, _ = _resample_run(used, np.array([0.0, 0.4, 0.6, 0.8]))
    assert list(cov) == [True, True, False, False]


def test_a_pressure_minimum_in_a_folded_state_is_not_used():
    from shellinfer.tables.assemble import _resolved_pressure_min

    rows = _rows(["spherical", "axisymmetric", "polygonal", "polygonal", "polygonal"])
    rows["converged"] = True
    rows["pressure_over_landau"] = [0.0, 0.3, 0.2, 0.1, 0.15]
    assert _resolved_pressure_min(rows, 0.1) == 0.1  # no folded_edges column: used whole
    rows["folded_edges"] = [0, 0, 0, 2, 3]
    assert np.isnan(_resolved_pressure_min(rows, 0.1))
    rows["folded_edges"] = [0, 0, 0, 0, 3]
    assert _resolved_pressure_min(rows, 0.1) == 0.1  # bracketed by the (folded) state after it
    # A run that ended early with the pressure still falling has no minimum yet; at dv_max the
    # lowest value of the deflation is the minimum (the paper's plateau of thick shells).
    rows["pressure_over_landau"] = [0.0, 0.3, 0.2, 0.15, 0.1]
    rows["folded_edges"] = [0, 0, 0, 0, 0]
    last = float(rows["dv_over_v"].iloc[-1])
    assert np.isnan(_resolved_pressure_min(rows, 0.1, dv_max=last + 0.1))
    assert _resolved_pressure_min(rows, 0.1, dv_max=last) == 0.1
