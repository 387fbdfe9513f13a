"""Load a shipped lookup table (hash- and schema-checked) and interpolate its observables.

Interpolation is multilinear in (log fvk, nu, DeltaV/V) on the table's rectangular grid, vectorised
over any number of query points. A point outside the covered region (outside the grid box, or next
to a grid node no converged run reached) gets NaN for every observable and ``in_range = False``:
the table never extrapolates.

W (``folds_mean``, ``folds_sd``) and the rim angle are conditional observables (W given a polygonal
dimple, the rim angle given a dimple): they are interpolated over the surrounding nodes where they
are defined, weights renormalised, and are NaN only where no surrounding node has them. The state
probabilities and the pressure are interpolated over all eight surrounding nodes.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError, TableError
from .assemble import TABLE_FORMAT
from .grid import fvk_from_d_over_r
from .schema import GRID_COLUMNS, RUNS_COLUMNS, TRAJECTORY_COLUMNS, check_columns
from .store import sha256_file

log = logging.getLogger(__name__)

DEFAULT_TABLE = "sweep"
#: Keys of :meth:`Table.interpolate`'s result.
OUTPUT_KEYS = ("folds_mean", "folds_sd", "pressure_over_landau", "p_spherical", "p_axisymmetric", "p_polygonal",
               "p_multi", "rim_angle_rad", "in_range")
_STRICT = ("pressure_over_landau", "p_spherical", "p_axisymmetric", "p_polygonal", "p_multi")
_CONDITIONAL = ("folds_mean", "folds_sd", "rim_angle_rad")
_AXIS_TOL = 1e-9


def shipped_tables_dir() -> Path:
    """The installed ``shellinfer.lookup_tables`` package directory."""
    return Path(str(resources.files("shellinfer.lookup_tables")))


def _resolve_manifest(path) -> Path:
    if path is None:
        manifest = shipped_tables_dir() / f"{DEFAULT_TABLE}.manifest.json"
        if not manifest.exists():
            raise TableError("no lookup table shipped yet: run `shellinfer tables build`")
        return manifest
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*.manifest.json"))
        preferred = path / f"{DEFAULT_TABLE}.manifest.json"
        if preferred.exists():
            return preferred
        if len(found) == 1:
            return found[0]
        if not found:
            raise TableError(f"no table manifest (*.manifest.json) in {path}")
        raise TableError(f"several tables in {path}: name one of {[p.name for p in found]}")
    if not path.exists():
        raise TableError(f"no table manifest at {path}")
    return path


def _axis_weights(axis: np.ndarray, x: np.ndarray, log_axis: bool):
    """Lower index, upper weight and inside-mask of ``x`` on a sorted ``axis`` (size >= 1)."""
    a = np.log(axis) if log_axis else axis
    with np.errstate(divide="ignore", invalid="ignore"):
        xv = np.log(x) if log_axis else x
    if len(a) == 1:
        inside = np.abs(xv - a[0]) <= _AXIS_TOL * max(1.0, abs(a[0]))
        return np.zeros(x.shape, int), np.zeros(x.shape), inside
    tol = _AXIS_TOL * max(1.0, float(np.max(np.abs(a))))
    inside = (xv >= a[0] - tol) & (xv <= a[-1] + tol)
    xc = np.clip(np.where(np.isfinite(xv), xv, a[0]), a[0], a[-1])
    lo = np.clip(np.searchsorted(a, xc, side="right") - 1, 0, len(a) - 2)
    w = (xc - a[lo]) / (a[lo + 1] - a[lo])
    return lo, np.clip(w, 0.0, 1.0), inside


@dataclass(frozen=True, eq=False)
class Table:
    """A verified lookup table: manifest, per-run table, equilibria and the gridded observables.

    Build it with :func:`load_table`. ``coverage`` and ``version`` come from the manifest.
    """

    manifest: dict
    runs: pd.DataFrame
    trajectories: pd.DataFrame
    grid: pd.DataFrame
    path: Path
    fvk_axis: np.ndarray
    poisson_axis: np.ndarray
    dv_axis: np.ndarray
    _cube: dict

    @property
    def version(self) -> str:
        return str(self.manifest["version"])

    @property
    def coverage(self) -> dict:
        return dict(self.manifest["coverage"])

    @property
    def solver_versions(self) -> list:
        return list(self.manifest["solver_versions"])

    def interpolate(self, d_over_r, poisson, dv_over_v) -> dict:
        """Observables at (d/R, nu, DeltaV/V), broadcast together; gamma = 12 (1 - nu^2) / (d/R)^2.

        Returns a dict of numpy arrays of the broadcast shape: folds_mean, folds_sd,
        pressure_over_landau, p_spherical, p_axisymmetric, p_polygonal, p_multi, rim_angle_rad and
        in_range (bool). Out-of-range points are NaN with in_range False.
        """
        d_over_r, poisson, dv_over_v = np.broadcast_arrays(*(np.asarray(a, float) for a in (d_over_r, poisson, dv_over_v)))
        with np.errstate(divide="ignore", invalid="ignore"):
            fvk = np.where(d_over_r > 0, fvk_from_d_over_r(d_over_r, poisson), np.nan)
        return self.interpolate_fvk(fvk, poisson, dv_over_v)

    def interpolate_fvk(self, fvk, poisson, dv_over_v) -> dict:
        """As :meth:`interpolate`, with the Foppl-von Karman number instead of d/R."""
        fvk, poisson, dv_over_v = np.broadcast_arrays(*(np.asarray(a, float) for a in (fvk, poisson, dv_over_v)))
        shape = fvk.shape
        f, p, v = (a.ravel() for a in (fvk, poisson, dv_over_v))
        finite = np.isfinite(f) & np.isfinite(p) & np.isfinite(v) & (f > 0)
        (i0, wi, ini), (j0, wj, inj), (k0, wk, ink) = (
            _axis_weights(self.fvk_axis, np.where(finite, f, 1.0), True),
            _axis_weights(self.poisson_axis, np.where(finite, p, 0.0), False),
            _axis_weights(self.dv_axis, np.where(finite, v, 0.0), False),
        )
        inside = finite & ini & inj & ink
        ni, nj, nk = len(self.fvk_axis), len(self.poisson_axis), len(self.dv_axis)
        acc = {key: np.zeros(f.shape) for key in _STRICT + _CONDITIONAL}
        wsum = {key: np.zeros(f.shape) for key in _CONDITIONAL}
        covered = np.ones(f.shape, bool)
        cube = self._cube
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    w = (wi if di else 1 - wi) * (wj if dj else 1 - wj) * (wk if dk else 1 - wk)
                    ii, jj, kk = np.minimum(i0 + di, ni - 1), np.minimum(j0 + dj, nj - 1), np.minimum(k0 + dk, nk - 1)
                    used = w > 0
                    covered &= ~used | cube["covered"][ii, jj, kk]
                    for key in _STRICT:
                        val = cube[key][ii, jj, kk]
                        acc[key] += np.where(used, w * np.nan_to_num(val), 0.0)
                    for key in _CONDITIONAL:
                        val = cube[key][ii, jj, kk]
                        ok = used & np.isfinite(val)
                        acc[key] += np.where(ok, w * np.nan_to_num(val), 0.0)
                        wsum[key] += np.where(ok, w, 0.0)
        in_range = inside & covered
        out = {}
        for key in _STRICT:
            out[key] = np.where(in_range, acc[key], np.nan).reshape(shape)
        with np.errstate(invalid="ignore", divide="ignore"):
            for key in _CONDITIONAL:
                out[key] = np.where(in_range & (wsum[key] > 0), acc[key] / wsum[key], np.nan).reshape(shape)
        out["in_range"] = in_range.reshape(shape)
        return out

    def describe(self) -> str:
        """Human-readable coverage summary (``shellinfer tables info``)."""
        m, c = self.manifest, self.coverage
        meshes = ", ".join(f"{v} vertices x {n}" for v, n in m["meshes"].items())
        lines = [
            f"table {m['name']} version {self.version} ({self.path})",
            f"  solver version(s): {', '.join(m['solver_versions'])}; created {m['created_utc']}",
            f"  source: {m['source']}",
            f"  runs: {c['runs']}" + ("" if m["complete"] else f" (partial: {len(m['runs_missing'])} missing)"),
            f"  fvk {c['fvk_min']:.4g} .. {c['fvk_max']:.4g} ({len(self.fvk_axis)} values); "
            f"d/R {c['d_over_r_min']:.4g} .. {c['d_over_r_max']:.4g}",
            f"  poisson: {', '.join(f'{x:g}' for x in c['poisson'])}",
            f"  dV/V 0 .. {c['dv_over_v_max']:.3g} (step {m['grid']['dv_over_v']['step']})",
            f"  seeds per (fvk, nu): {m['grid']['seeds_per_point']['min']}..{m['grid']['seeds_per_point']['max']}",
            f"  meshes: {meshes}; max edge/sqrt(dR) = {m['max_edge_over_sqrt_dr']:.3f}",
            f"  equilibria: {len(self.trajectories)}; wall time of the runs: {self.runs['wall_seconds'].sum() / 3600:.2f} h",
        ]
        return "\n".join(lines)


def load_table(path=None, *, allow_test_double: bool = False) -> Table:
    """Load and verify a table: the shipped one (``path=None``), a manifest file or a directory.

    Raises TableError when there is no table, when a file's sha256 differs from the manifest, or when
    a file's columns do not match the schema this version of shellinfer reads.
    """
    manifest_path = _resolve_manifest(path)
    try:
        manifest = json.loads(manifest_path.read_bytes())
    except (OSError, ValueError) as exc:
        raise TableError(f"unreadable table manifest {manifest_path}: {exc}") from exc
    if manifest.get("format") != "shellinfer-table":
        raise TableError(f"{manifest_path} is not a shellinfer table manifest")
    if manifest.get("format_version") != TABLE_FORMAT:
        raise TableError(f"table format {manifest.get('format_version')} in {manifest_path}; this shellinfer "
                         f"reads format {TABLE_FORMAT}: rebuild with `shellinfer tables build`")
    if manifest.get("test_double") and not allow_test_double:
        raise TableError(f"{manifest_path} was built from test-double runs, not the solver")
    frames = {}
    for role, schema in (("trajectories", TRAJECTORY_COLUMNS), ("runs", RUNS_COLUMNS), ("grid", GRID_COLUMNS)):
        try:
            info = manifest["files"][role]
        except KeyError as exc:
            raise TableError(f"{manifest_path}: manifest lists no {role} file") from exc
        file_path = manifest_path.parent / info["file"]
        if not file_path.exists():
            raise TableError(f"table file {file_path} is missing")
        if sha256_file(file_path) != info["sha256"]:
            raise TableError(f"table file {file_path} does not match its manifest checksum (corrupt or edited)")
        frame = pd.read_parquet(file_path, engine="pyarrow")
        check_columns(frame, schema, f"{file_path.name}")
        listed = set(info.get("columns", {}))
        if listed != set(frame.columns):
            raise TableError(f"{file_path.name}: columns {sorted(frame.columns)} differ from the manifest's {sorted(listed)}")
        frames[role] = frame
    grid = frames["grid"]
    fvk_axis = np.array(sorted(grid["fvk"].unique()), float)
    poisson_axis = np.array(sorted(grid["poisson"].unique()), float)
    dv_axis = np.array(sorted(grid["dv_over_v"].unique()), float)
    shape = (len(fvk_axis), len(poisson_axis), len(dv_axis))
    if len(grid) != np.prod(shape):
        raise TableError(f"grid of {manifest_path.name} is not rectangular ({len(grid)} rows for axes {shape})")
    ordered = grid.sort_values(["fvk", "poisson", "dv_over_v"], kind="stable")
    cube = {key: ordered[key].to_numpy(float).reshape(shape) for key in _STRICT + _CONDITIONAL}
    cube["covered"] = ordered["covered"].to_numpy(bool).reshape(shape)
    return Table(manifest=manifest, runs=frames["runs"], trajectories=frames["trajectories"], grid=grid,
                 path=manifest_path, fvk_axis=fvk_axis, poisson_axis=poisson_axis, dv_axis=dv_axis, _cube=cube)


def check_query(table: Table, d_over_r, poisson, dv_over_v) -> dict:
    """:meth:`Table.interpolate`, raising InputError instead of returning NaN outside coverage."""
    out = table.interpolate(d_over_r, poisson, dv_over_v)
    if not np.all(out["in_range"]):
        bad = int(np.size(out["in_range"]) - np.count_nonzero(out["in_range"]))
        c = table.coverage
        raise InputError(f"{bad} point(s) outside the table's coverage (fvk {c['fvk_min']:.4g}..{c['fvk_max']:.4g}, "
                         f"nu {min(c['poisson'])}..{max(c['poisson'])}, dV/V 0..{c['dv_over_v_max']:.3g})")
    return out
