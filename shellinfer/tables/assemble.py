"""Assemble verified runs of a store into a shipped table: three Parquet files and a JSON manifest.

``<name>.trajectories.parquet``  every equilibrium of every run (the raw solver output)
``<name>.runs.parquet``          one row per run: provenance and the per-run observables of the laws
``<name>.grid.parquet``          the observables resampled on a rectangular (fvk, nu, DeltaV/V) grid,
                                 which :class:`shellinfer.tables.Table` interpolates
``<name>.manifest.json``         version, columns with units, grid, coverage, sha256 of each file

The manifest is written last (atomically), so a half-written table is never taken for a whole one.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..errors import TableError
from ..laws import FOLDS_WINDOW, folds_deflated_stats
from .grid import d_over_r_from_fvk, edge_over_sqrt_dr
from .schema import GRID_COLUMNS, RUNS_COLUMNS, STATES, TRAJECTORY_COLUMNS, columns_manifest
from .store import atomic_write_bytes, jsonable, parquet_bytes, sha256_bytes

log = logging.getLogger(__name__)

TABLE_FORMAT = 1
#: Half-width in DeltaV/V of the window over which W is pooled at each grid node: W scatters by
#: +-1 from one equilibrium to the next (paper), so a single equilibrium is not a usable estimate.
FOLDS_POOL_HALF_WIDTH = 0.05
DV_STEP = 0.01
TEST_DOUBLE_PREFIX = "test-double"


def _none_float(value):
    return np.nan if value is None else float(value)


def _first_folded_dv(traj: pd.DataFrame) -> float:
    """DeltaV/V of the run's first converged equilibrium with faces folded onto each other
    (``folded_edges`` > 0, recorded from solver 0.7.2: the mesh does not resolve that state, and
    the states deflated from it descend from it; docs/solver.md "Folded faces"). inf: none, or
    not recorded (older runs: -1 or no column)."""
    if "folded_edges" not in traj.columns:
        return np.inf
    folded = traj[traj["converged"] & (traj["folded_edges"].fillna(-1) > 0)]
    return float(folded["dv_over_v"].min()) if len(folded) else np.inf


def _resolved(traj: pd.DataFrame, cut: float | None = None) -> pd.DataFrame:
    """Converged equilibria before the first folded one (at ``cut``, :func:`_first_folded_dv`
    unless given), by DeltaV/V."""
    cut = _first_folded_dv(traj) if cut is None else cut
    return traj[traj["converged"] & (traj["dv_over_v"] < cut)].sort_values("dv_over_v", kind="stable")


def _resolved_pressure_min(traj: pd.DataFrame, p_min: float, cut: float | None = None,
                           dv_max: float | None = None) -> float:
    """The solver's pressure minimum after buckling, or NaN when the equilibrium it was read at
    lies at or beyond the first folded state (at ``cut``, unresolved by the mesh), or is the last
    equilibrium of a run that ended before ``dv_max`` (at its first folded state, or with no
    equilibrium beyond) with the pressure still falling: a minimum the rest of the deflation could
    have lowered. At dv_max it stands: the paper's DeltaP_min of thick shells is the plateau's
    lowest value over the deflation (section "pressure", d/R >= 0.014)."""
    cut = _first_folded_dv(traj) if cut is None else cut
    if not np.isfinite(p_min):
        return p_min
    conv = traj[traj["converged"]]
    at = conv[np.isclose(conv["pressure_over_landau"], p_min, rtol=1e-12, atol=0.0)]
    if not len(at):
        return np.nan
    at_dv, last = float(at["dv_over_v"].min()), float(conv["dv_over_v"].max())
    ended_early = dv_max is not None and last < dv_max - 1e-9
    return p_min if at_dv < cut and not (ended_early and at_dv >= last) else np.nan


def _converged_rows(traj: pd.DataFrame) -> pd.DataFrame:
    rows = _resolved(traj)
    if len(rows) == 0 or rows["dv_over_v"].iloc[0] > 1e-12:
        # The rest sphere (DeltaV = 0) is an exact equilibrium: zero pressure, spherical, stress-free.
        rest = {c: [np.nan] for c in rows.columns}
        rest.update(dv_over_v=[0.0], pressure_over_landau=[0.0], state=["spherical"], folds=[0], converged=[True])
        rows = pd.concat([pd.DataFrame(rest).astype({"folds": "int64"}), rows], ignore_index=True)
    return rows.reset_index(drop=True)


def run_row(stored) -> dict:
    """Per-run observables of :data:`RUNS_COLUMNS` from a verified :class:`StoredRun`."""
    spec, traj, record = stored.spec, stored.trajectory, stored.record
    summary = record["summary"]
    cut = _first_folded_dv(traj)
    conv = _resolved(traj, cut)
    lo, hi = FOLDS_WINDOW
    window = conv[(conv["state"] == "polygonal") & conv["dv_over_v"].between(lo, hi)]["folds"].to_numpy(float)
    folds_mean, folds_sd = folds_deflated_stats(window)
    states = conv["state"].to_numpy()
    poly = np.flatnonzero(states == "polygonal")
    axi_first = bool(len(poly) and np.any(states[: poly[0]] == "axisymmetric"))
    return {
        "run_id": spec.run_id,
        "fvk": spec.fvk,
        "poisson": spec.poisson,
        "d_over_r": spec.d_over_r,
        "seed": spec.seed,
        "vertices": spec.vertices,
        "edge_over_sqrt_dr": edge_over_sqrt_dr(spec.vertices, spec.fvk, spec.poisson),
        "dv_max": spec.dv_max,
        "solver_version": str(record.get("solver_version")),
        "wall_seconds": float(record["wall_seconds"]),
        "steps": int(len(traj)),
        "dv_over_v_reached": float(conv["dv_over_v"].max()) if len(conv) else 0.0,
        "n_unconverged": int((~traj["converged"]).sum()),
        "folded_from_dv_over_v": cut if "folded_edges" in traj.columns else np.nan,
        "n_multi": int((traj["state"] == "multi").sum()),
        "buckle1_dv_over_v": _none_float(summary.get("buckle1_dv_over_v")),
        "buckle1_pressure_over_landau": _none_float(summary.get("buckle1_pressure_over_landau")),
        "buckle2_dv_over_v": _none_float(summary.get("buckle2_dv_over_v")),
        "axisymmetric_before_polygonal": axi_first,
        "folds_deflated": folds_mean,
        "folds_deflated_sd": folds_sd,
        "folds_deflated_n": int(len(window)),
        "pressure_min_over_landau": _resolved_pressure_min(traj, _none_float(summary.get("pressure_min_over_landau")), cut,
                                                           spec.dv_max),
        "trajectory_sha256": record["trajectory"]["sha256"],
    }


def _resample_run(rows: pd.DataFrame, nodes: np.ndarray):
    """One run on the DeltaV/V nodes: (covered, pressure, state, rim angle)."""
    dv = rows["dv_over_v"].to_numpy(float)
    covered = nodes <= dv.max() + 1e-9
    pressure = np.where(covered, np.interp(nodes, dv, rows["pressure_over_landau"].to_numpy(float)), np.nan)
    # States are discrete: take the nearest equilibrium (the transition lies between two steps).
    # A shell that has buckled cannot be a sphere again at a smaller volume: a `spherical` row after
    # a dimpled one is the observer losing a deep depression (14 rows of 4 shipped runs at
    # dV/V >= 0.72, solver <= 0.6.1; docs/solver.md). Such rows give no state; a node takes the nearest correctly read equilibrium's.
    raw = rows["state"].to_numpy()
    seen = np.maximum.accumulate(raw != "spherical")
    readable = ~((raw == "spherical") & np.concatenate([[False], seen[:-1]]))
    dv_r, state_r = dv[readable], raw[readable]  # never empty: row 0 is the rest sphere
    right = np.clip(np.searchsorted(dv_r, nodes), 1, len(dv_r) - 1) if len(dv_r) > 1 else np.zeros(len(nodes), int)
    if len(dv_r) > 1:
        left = right - 1
        nearest = np.where(np.abs(nodes - dv_r[left]) <= np.abs(dv_r[right] - nodes), left, right)
    else:
        nearest = right
    state = np.where(covered, state_r[nearest], "")
    rim_all = rows["rim_angle_rad"].to_numpy(float)
    dimpled = (raw != "spherical") & np.isfinite(rim_all)
    rim = np.full(len(nodes), np.nan)
    if dimpled.any():
        rim_interp = np.interp(nodes, dv[dimpled], rim_all[dimpled])
        use = covered & np.isin(state, ("axisymmetric", "polygonal", "multi"))
        rim[use] = rim_interp[use]
    return covered, pressure, state, rim


def grid_frame(stored_runs, dv_nodes: np.ndarray, fvk_axis, poisson_axis, folds_window=FOLDS_POOL_HALF_WIDTH):
    """Observables on the full (fvk, poisson, DeltaV/V) rectangle; nodes without runs are uncovered."""
    groups: dict = {}
    for stored in stored_runs:
        groups.setdefault((stored.spec.fvk, stored.spec.poisson), []).append(stored)
    frames = []
    n = len(dv_nodes)
    for fvk in fvk_axis:
        for nu in poisson_axis:
            members = groups.get((fvk, nu), [])
            cov = np.zeros((len(members), n), bool)
            pres = np.full((len(members), n), np.nan)
            rim = np.full((len(members), n), np.nan)
            state = np.full((len(members), n), "", dtype=object)
            samples = [[] for _ in range(n)]
            for k, stored in enumerate(members):
                rows = _converged_rows(stored.trajectory)
                cov[k], pres[k], state[k], rim[k] = _resample_run(rows, dv_nodes)
                poly = rows[rows["state"] == "polygonal"]
                pdv, pw = poly["dv_over_v"].to_numpy(float), poly["folds"].to_numpy(float)
                # W given a polygonal dimple: only runs polygonal at the node contribute their window.
                for j in np.flatnonzero(cov[k] & (state[k] == "polygonal")):
                    samples[j].extend(pw[np.abs(pdv - dv_nodes[j]) <= folds_window + 1e-12])
            n_runs = cov.sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                frame = {
                    "fvk": np.full(n, fvk), "poisson": np.full(n, nu), "dv_over_v": dv_nodes,
                    "d_over_r": np.full(n, float(d_over_r_from_fvk(fvk, nu))),
                    "n_runs": n_runs.astype("int64"), "covered": n_runs > 0,
                }
                pres_m = np.ma.masked_invalid(pres)
                frame["pressure_over_landau"] = np.ma.filled(pres_m.mean(axis=0), np.nan) if len(members) else np.full(n, np.nan)
                frame["pressure_sd"] = (np.ma.filled(pres_m.std(axis=0, ddof=1), np.nan) if len(members) > 1
                                        else np.full(n, np.nan))
                frame["pressure_sd"] = np.where(n_runs > 1, frame["pressure_sd"], np.nan)
                for s in STATES:
                    col = "p_" + s
                    frame[col] = np.where(n_runs > 0, (state == s).sum(axis=0) / np.maximum(n_runs, 1), np.nan)
                frame["folds_mean"] = np.array([np.mean(x) if x else np.nan for x in samples])
                frame["folds_sd"] = np.array([np.std(x, ddof=1) if len(x) > 1 else np.nan for x in samples])
                frame["folds_n"] = np.array([len(x) for x in samples], dtype="int64")
                rim_m = np.ma.masked_invalid(rim)
                frame["rim_angle_rad"] = np.ma.filled(rim_m.mean(axis=0), np.nan) if len(members) else np.full(n, np.nan)
            frames.append(pd.DataFrame(frame))
    out = pd.concat(frames, ignore_index=True)
    for col in ("pressure_over_landau", "pressure_sd", "folds_mean", "folds_sd", "rim_angle_rad"):
        out[col] = out[col].astype("float64")
    return out


def assemble(store, specs, out_dir, *, name="sweep", dv_step=DV_STEP, folds_window=FOLDS_POOL_HALF_WIDTH,
             allow_test_double=False):
    """Write the table of the verified runs of ``specs`` in ``store`` into ``out_dir``; return the manifest path.

    Runs of ``specs`` not (yet) in the store are listed in the manifest as missing; the table is then
    partial (``complete: false``) but still honest: only computed runs are in it.
    """
    out_dir = Path(out_dir)
    specs = list(dict.fromkeys(specs))
    stored, missing = [], []
    for spec in specs:
        if store.is_done(spec):
            stored.append(store.read(spec))
        else:
            missing.append(spec.run_id)
    if not stored:
        raise TableError(f"no finished run in {store.root} for this grid: run `shellinfer tables build` first")
    versions = sorted({str(s.record.get("solver_version")) for s in stored})
    test_double = any(v.startswith(TEST_DOUBLE_PREFIX) for v in versions)
    if test_double and not allow_test_double:
        raise TableError("refusing to assemble a table from test-double runs (solver_version "
                         f"{versions}): a shipped table must be real solver output")
    if len(versions) > 1:
        log.warning("table mixes solver versions %s", versions)

    runs = pd.DataFrame([run_row(s) for s in stored]).sort_values(["fvk", "poisson", "seed"]).reset_index(drop=True)
    trajectories = []
    for s in stored:
        t = s.trajectory.copy()
        keys = {"run_id": s.spec.run_id, "fvk": s.spec.fvk, "poisson": s.spec.poisson, "seed": s.spec.seed,
                "vertices": s.spec.vertices}
        for i, (k, v) in enumerate(keys.items()):
            t.insert(i, k, v)
        trajectories.append(t)
    trajectories = pd.concat(trajectories, ignore_index=True)

    fvk_axis = sorted(runs["fvk"].unique().tolist())
    poisson_axis = sorted(runs["poisson"].unique().tolist())
    dv_top = float(max(s.dv_max for s in [r.spec for r in stored]))
    dv_nodes = np.round(np.arange(0.0, dv_top + 1e-9, dv_step), 10)
    grid = grid_frame(stored, dv_nodes, fvk_axis, poisson_axis, folds_window)

    files = {}
    traj_columns = dict(TRAJECTORY_COLUMNS)
    traj_columns.update({k: RUNS_COLUMNS[k] for k in ("run_id", "fvk", "poisson", "seed", "vertices")})
    for role, frame, cols in (("trajectories", trajectories, traj_columns), ("runs", runs, RUNS_COLUMNS),
                              ("grid", grid, GRID_COLUMNS)):
        data = parquet_bytes(frame)
        file_name = f"{name}.{role}.parquet"
        atomic_write_bytes(out_dir / file_name, data)
        files[role] = {"file": file_name, "sha256": sha256_bytes(data), "bytes": len(data), "rows": int(len(frame)),
                       "columns": columns_manifest(cols, frame)}

    content_hash = sha256_bytes("".join(files[r]["sha256"] for r in sorted(files)).encode())
    seeds = runs.groupby(["fvk", "poisson"])["seed"].nunique()
    manifest = {
        "format": "shellinfer-table",
        "format_version": TABLE_FORMAT,
        "name": name,
        "version": f"{TABLE_FORMAT}.{content_hash[:12]}",
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "shellinfer_version": __version__,
        "solver_versions": versions,
        "test_double": test_double,
        "source": ("TEST DOUBLE: not solver output" if test_double else
                   "shellinfer.solver.simulate output only (no law-generated values)"),
        "complete": not missing,
        "runs_missing": missing,
        "grid": {
            "fvk": fvk_axis,
            "poisson": poisson_axis,
            "dv_over_v": {"start": 0.0, "step": dv_step, "n": int(len(dv_nodes))},
            "seeds_per_point": {"min": int(seeds.min()), "max": int(seeds.max())},
            "folds_window": folds_window,
            "folds_deflated_range": list(FOLDS_WINDOW),
            "interpolation": "multilinear in (log fvk, poisson, dv_over_v)",
        },
        "coverage": {
            "fvk_min": fvk_axis[0], "fvk_max": fvk_axis[-1],
            "d_over_r_min": float(runs["d_over_r"].min()), "d_over_r_max": float(runs["d_over_r"].max()),
            "poisson": poisson_axis,
            "dv_over_v_max": float(grid.loc[grid["covered"], "dv_over_v"].max()),
            "runs": int(len(runs)),
        },
        "meshes": {str(v): int(c) for v, c in runs["vertices"].value_counts().sort_index().items()},
        "max_edge_over_sqrt_dr": float(runs["edge_over_sqrt_dr"].max()),
        "files": files,
    }
    manifest_path = out_dir / f"{name}.manifest.json"
    atomic_write_bytes(manifest_path, json.dumps(jsonable(manifest), indent=1, sort_keys=True).encode())
    log.info("table %s: %d runs, %d equilibria -> %s", name, len(runs), len(trajectories), manifest_path)
    return manifest_path
