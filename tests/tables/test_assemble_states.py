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
