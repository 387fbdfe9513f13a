"""Test double of the forward solver for the table machinery (never shipped: see assemble's guard).

``fake_run(spec)`` returns, cheaply and deterministically, a RunOutput with the solver's schema whose
numbers follow the paper's laws plus seeded noise, so that the sweep, store, table and law-fit code can
be tested end to end without the solver. Its ``solver_version`` starts with "test-double", which makes
:func:`shellinfer.tables.assemble` refuse it unless explicitly allowed.
"""

import math
import os
import time

import numpy as np
import pandas as pd

from shellinfer.tables import RunOutput


def cap_angle(dv):
    """theta with dV/V = (1 - cos theta)^2 (2 + cos theta) / 2 (inverted spherical cap)."""
    c = np.linspace(1.0, -1.0, 20001)
    f = (1 - c) ** 2 * (2 + c) / 2
    return float(np.arccos(np.interp(dv, f, c)))


def fake_run(spec):
    if spec.seed == 666:
        raise RuntimeError("deliberate failure of the test double")
    delay = float(os.environ.get("SHELLINFER_FAKE_RUN_SLEEP", "0"))
    if delay:
        time.sleep(delay)
    rng = np.random.default_rng([int(spec.fvk), int(round(100 * spec.poisson)) + 100, spec.seed])
    d, nu, fvk = spec.d_over_r, spec.poisson, spec.fvk
    b1 = math.sqrt(3 * (1 - nu) / (1 + nu)) * d * (1 + 0.03 * rng.standard_normal())
    b2 = 8470 * fvk**-1.085 * math.exp(0.1 * rng.standard_normal()) if fvk >= 4170 else math.inf
    b2 = max(b2, b1 + 0.02)
    w0 = 0.94 * d**-0.5
    pmin = 0.75 * d**0.5 * (1 - nu**2) ** -0.773
    dv = np.round(np.arange(0.01, spec.dv_max + 1e-9, 0.01), 6)
    rows = []
    for k, x in enumerate(dv):
        if x < b1:
            state, p, folds, rim = "spherical", 2 * x / (3 * (1 - nu) * d), 0, math.nan
        else:
            state = "polygonal" if x >= b2 else "axisymmetric"
            p = pmin * (1 + 0.1 * (x - b1))
            folds = max(3, int(round(w0 + rng.normal(0, 0.7)))) if state == "polygonal" else 0
            rim = cap_angle(x)
        rows.append({"step": k, "dv_over_v": float(x), "pressure_over_landau": p, "energy_stretch": x**2,
                     "energy_bend": 0.1 * x, "energy_surface": 0.0, "state": state, "folds": folds,
                     "rim_angle_rad": rim, "rim_radius_over_r": math.sin(rim) if rim == rim else math.nan,
                     "depth_over_r": x, "converged": True})
    traj = pd.DataFrame(rows)
    after = traj[traj["dv_over_v"] >= b1]
    summary = {
        "fvk": fvk, "poisson": nu, "d_over_r": d, "vertices": spec.vertices, "steps": len(traj),
        "wall_seconds": 0.001, "seed": spec.seed,
        "buckle1_dv_over_v": float(after["dv_over_v"].iloc[0]) if len(after) else None,
        "buckle1_pressure_over_landau": 2 / math.sqrt(3 * (1 - nu**2)) * (1 + 0.03 * rng.standard_normal()),
        "buckle2_dv_over_v": float(b2) if b2 < spec.dv_max else None,
        "folds_deflated": None, "pressure_min_over_landau": float(after["pressure_over_landau"].min()) if len(after) else None,
        "solver_version": "test-double-1", "versions": {"numpy": np.__version__},
        "settings": {"kind": "test double"},
    }
    return RunOutput(trajectory=traj, summary=summary)
