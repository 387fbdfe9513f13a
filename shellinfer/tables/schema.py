"""Column schemas (names, dtypes, units) of a run's trajectory and of the shipped tables.

Every quantity is dimensionless: volumes over V_init, pressures over DeltaP_Landau = Y3D (d/R)^2,
lengths over R, energies over kappa (whatever the solver reports; its own unit is recorded).
"""

from __future__ import annotations

import pandas as pd

from ..errors import TableError

STATES = ("spherical", "axisymmetric", "polygonal", "multi")

#: The solver's trajectory columns this package relies on: name -> (kind, unit, description).
TRAJECTORY_COLUMNS = {
    "step": ("int", "1", "index of the equilibrium along the deflation"),
    "dv_over_v": ("float", "1", "DeltaV / V_init, positive when deflated"),
    "pressure_over_landau": ("float", "1", "DeltaP / DeltaP_Landau, DeltaP_Landau = Y3D (d/R)^2"),
    "energy_stretch": ("float", "solver energy unit", "in-plane (stretching) energy"),
    "energy_bend": ("float", "solver energy unit", "bending energy"),
    "energy_surface": ("float", "solver energy unit", "effective surface-tension term"),
    "state": ("str", "-", "spherical | axisymmetric | polygonal | multi"),
    "folds": ("int", "1", "number W of s-cones (0 unless polygonal)"),
    "rim_angle_rad": ("float", "rad", "opening half-angle theta_rim of the dimple: mean polar angle of the rim ridge from the outer sphere's centre (NaN when spherical)"),
    "rim_radius_over_r": ("float", "1", "rim radius / R"),
    "depth_over_r": ("float", "1", "dimple depth / R"),
    "converged": ("bool", "-", "the minimisation met its tolerance"),
}

#: Keys of the solver's summary dict a run record must have.
SUMMARY_KEYS = (
    "fvk", "poisson", "d_over_r", "vertices", "steps", "wall_seconds", "seed", "buckle1_dv_over_v",
    "buckle1_pressure_over_landau", "buckle2_dv_over_v", "folds_deflated", "pressure_min_over_landau",
    "solver_version",
)

#: Per-run table (one row per solver run): name -> (kind, unit, description).
RUNS_COLUMNS = {
    "run_id": ("str", "-", "store key of the run"),
    "fvk": ("float", "1", "Foppl-von Karman number gamma = Y2D R^2 / kappa"),
    "poisson": ("float", "1", "Poisson ratio nu"),
    "d_over_r": ("float", "1", "d/R = sqrt(12 (1 - nu^2) / gamma)"),
    "seed": ("int", "1", "solver seed"),
    "vertices": ("int", "1", "icosphere vertices of the mesh"),
    "edge_over_sqrt_dr": ("float", "1", "area-equivalent mesh edge / sqrt(d R)"),
    "dv_max": ("float", "1", "deflation end requested"),
    "solver_version": ("str", "-", "shellinfer.solver version of the run"),
    "wall_seconds": ("float", "s", "wall time of the run"),
    "steps": ("int", "1", "equilibria computed"),
    "dv_over_v_reached": ("float", "1", "largest DeltaV/V of a converged equilibrium used (before folded_from_dv_over_v)"),
    "n_unconverged": ("int", "1", "equilibria that missed the tolerance (left out of the grid)"),
    "folded_from_dv_over_v": ("float", "1", "DeltaV/V of the first equilibrium with faces folded onto each other (unresolved by the mesh: it and the deeper ones are left out of the grid and of W_deflated); inf: none; NaN: not recorded (solver < 0.7.2)"),
    "n_multi": ("int", "1", "equilibria with several dimples (metastable failure, reported)"),
    "buckle1_dv_over_v": ("float", "1", "DeltaV/V at first buckling (solver summary)"),
    "buckle1_pressure_over_landau": ("float", "1", "DeltaP/DeltaP_Landau at first buckling (solver summary)"),
    "buckle2_dv_over_v": ("float", "1", "DeltaV/V at second buckling (solver summary)"),
    "axisymmetric_before_polygonal": ("bool", "-", "wrinkles appeared on an existing axisymmetric bowl"),
    "folds_deflated": ("float", "1", "W_deflated: mean W over polygonal equilibria, 0.53 <= DeltaV/V <= 0.76"),
    "folds_deflated_sd": ("float", "1", "sd of W over that range"),
    "folds_deflated_n": ("int", "1", "equilibria averaged in W_deflated"),
    "pressure_min_over_landau": ("float", "1", "minimum DeltaP/DeltaP_Landau after first buckling (solver summary; NaN when read at or beyond folded_from_dv_over_v)"),
    "trajectory_sha256": ("str", "-", "sha256 of the run's trajectory file in the run store"),
}

#: Gridded observables, on a rectangular (fvk, poisson, dv_over_v) grid.
GRID_COLUMNS = {
    "fvk": ("float", "1", "grid axis: Foppl-von Karman number"),
    "poisson": ("float", "1", "grid axis: Poisson ratio"),
    "dv_over_v": ("float", "1", "grid axis: DeltaV / V_init"),
    "d_over_r": ("float", "1", "d/R of the (fvk, poisson) node"),
    "n_runs": ("int", "1", "runs (seeds) that reached this DeltaV/V"),
    "covered": ("bool", "-", "at least one converged run reached this node"),
    "pressure_over_landau": ("float", "1", "mean over runs of DeltaP/DeltaP_Landau (linear in DeltaV/V)"),
    "pressure_sd": ("float", "1", "sd over runs of DeltaP/DeltaP_Landau"),
    "p_spherical": ("float", "1", "fraction of runs spherical (nearest equilibrium)"),
    "p_axisymmetric": ("float", "1", "fraction of runs with an axisymmetric dimple"),
    "p_polygonal": ("float", "1", "fraction of runs with a polygonal dimple"),
    "p_multi": ("float", "1", "fraction of runs with several dimples"),
    "folds_mean": ("float", "1", "mean W over polygonal equilibria of all runs within the window"),
    "folds_sd": ("float", "1", "sd (ddof=1) of those W"),
    "folds_n": ("int", "1", "number of W values averaged"),
    "rim_angle_rad": ("float", "rad", "mean rim half-angle over dimpled runs"),
}

_KIND_CHECK = {
    "int": pd.api.types.is_integer_dtype,
    "float": pd.api.types.is_float_dtype,
    "bool": pd.api.types.is_bool_dtype,
    "str": lambda dtype: pd.api.types.is_string_dtype(dtype) or pd.api.types.is_object_dtype(dtype),
}


def check_columns(frame: pd.DataFrame, columns: dict, what: str) -> None:
    """Raise TableError unless ``frame`` has every column of ``columns`` with the right kind."""
    missing = [name for name in columns if name not in frame.columns]
    if missing:
        raise TableError(f"{what}: missing columns {missing}")
    for name, (kind, _unit, _desc) in columns.items():
        dtype = frame[name].dtype
        ok = _KIND_CHECK[kind](dtype)
        if kind == "float" and not ok:
            ok = pd.api.types.is_integer_dtype(dtype)  # an all-integer float column is still numeric
        if not ok:
            raise TableError(f"{what}: column {name!r} has dtype {dtype}, expected {kind}")


def normalise_trajectory(frame: pd.DataFrame) -> pd.DataFrame:
    """Validate a solver trajectory and coerce its dtypes (rows sorted by step)."""
    if not isinstance(frame, pd.DataFrame):
        raise TableError(f"solver trajectory is a {type(frame).__name__}, not a DataFrame")
    missing = [c for c in TRAJECTORY_COLUMNS if c not in frame.columns]
    if missing:
        raise TableError(f"solver trajectory lacks columns {missing}")
    out = frame.copy()
    for name, (kind, _u, _d) in TRAJECTORY_COLUMNS.items():
        if kind == "float":
            out[name] = pd.to_numeric(out[name], errors="coerce").astype("float64")
        elif kind == "int":
            out[name] = pd.to_numeric(out[name]).fillna(0).astype("int64")
        elif kind == "bool":
            out[name] = out[name].astype(bool)
        else:
            out[name] = out[name].astype(str)
    bad = sorted(set(out["state"]) - set(STATES))
    if bad:
        raise TableError(f"solver trajectory has unknown states {bad}")
    return out.sort_values("step", kind="stable").reset_index(drop=True)


def columns_manifest(columns: dict, frame: pd.DataFrame) -> dict:
    """The manifest's description of a file's columns: every column, with dtype and (when known) unit."""
    out = {}
    for name in frame.columns:
        kind, unit, desc = columns.get(name, (None, None, None))
        out[name] = {"dtype": str(frame[name].dtype), "unit": unit, "description": desc}
    return out
