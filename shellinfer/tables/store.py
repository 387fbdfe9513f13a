"""The run store: one directory, one verified record per finished solver run.

Layout: ``<store>/runs/<run_id>.parquet`` (the trajectory, every equilibrium) and
``<store>/runs/<run_id>.json`` (provenance: spec, solver version, mesh, settings, seed, wall time,
the solver's summary, the sha256 of the Parquet file and a sha256 of the record itself).

Loss-free by construction: both files are written under a temporary name, flushed to disk and
renamed with ``os.replace`` (atomic on POSIX); the JSON record is written last, so it is the commit
marker. A run counts as done only if its record parses, its own checksum matches and the Parquet
file's sha256 matches the record; anything else (a run killed in flight, a truncated or edited file)
is reported as not done and recomputed, never read as data.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import logging
import math
import platform
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..fileio import atomic_write_bytes  # noqa: F401  (re-exported for assemble, laws)
from ..errors import TableError
from .grid import RunSpec, edge_over_sqrt_dr, mesh_edge_over_r
from .schema import SUMMARY_KEYS, normalise_trajectory

log = logging.getLogger(__name__)

STORE_FORMAT = 1


@dataclass(frozen=True)
class RunOutput:
    """What a run function returns: the solver's trajectory frame and summary dict."""

    trajectory: pd.DataFrame
    summary: dict


@dataclass(frozen=True)
class StoredRun:
    """A verified run read back from the store."""

    spec: RunSpec
    trajectory: pd.DataFrame
    record: dict


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def jsonable(value):
    """Plain-JSON version of solver output (numpy scalars/arrays, NaN -> None, paths -> str)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (int, str)):
        return value
    return str(value)


def canonical_json(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def parquet_bytes(frame: pd.DataFrame) -> bytes:
    buf = io.BytesIO()
    frame.to_parquet(buf, engine="pyarrow", index=False)
    return buf.getvalue()


class RunStore:
    """Directory of finished runs, keyed by :attr:`RunSpec.run_id`."""

    def __init__(self, root):
        self.root = Path(root)
        self.runs_dir = self.root / "runs"
        self.inflight_dir = self.root / "inflight"  # checkpoints of running deflations (tables.runner)

    def __repr__(self):
        return f"RunStore({str(self.root)!r})"

    def paths(self, spec: RunSpec) -> tuple[Path, Path]:
        return self.runs_dir / f"{spec.run_id}.parquet", self.runs_dir / f"{spec.run_id}.json"

    # -- writing -----------------------------------------------------------------------------
    def write(self, spec: RunSpec, output: RunOutput, *, wall_seconds: float, host: str | None = None) -> Path:
        """Store one finished run (trajectory first, record last) and return the record's path."""
        trajectory = normalise_trajectory(output.trajectory)
        summary = jsonable(dict(output.summary))
        missing = [k for k in SUMMARY_KEYS if k not in summary]
        if missing:
            raise TableError(f"run {spec.run_id}: solver summary lacks {missing}")
        if not math.isclose(float(summary["fvk"]), spec.fvk, rel_tol=1e-9) or not math.isclose(
            float(summary["poisson"]), spec.poisson, abs_tol=1e-12
        ):
            raise TableError(f"run {spec.run_id}: summary is for fvk={summary['fvk']}, nu={summary['poisson']}")
        data = parquet_bytes(trajectory)
        traj_path, record_path = self.paths(spec)
        atomic_write_bytes(traj_path, data)
        record = {
            "format": "shellinfer-run",
            "format_version": STORE_FORMAT,
            "run_id": spec.run_id,
            "spec": spec.as_dict(),
            "seed": spec.seed,
            "solver_version": summary.get("solver_version"),
            "mesh": {
                "vertices": spec.vertices,
                "edge_over_r": mesh_edge_over_r(spec.vertices),
                "edge_over_sqrt_dr": edge_over_sqrt_dr(spec.vertices, spec.fvk, spec.poisson),
            },
            "settings": summary.get("settings"),
            "versions": {
                "solver": summary.get("versions"),
                "shellinfer": __version__,
                "python": platform.python_version(),
                "numpy": np.__version__,
                "pandas": pd.__version__,
            },
            # A resumed run's compute time is the summary's (all attempts up to the checkpoints kept),
            # not the last attempt's alone.
            "wall_seconds": float(summary["wall_seconds"] if summary.get("resumes") else wall_seconds),
            "host": host or platform.node(),
            "finished_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "summary": summary,
            "trajectory": {"file": traj_path.name, "sha256": sha256_bytes(data), "bytes": len(data),
                           "rows": int(len(trajectory))},
        }
        record["record_sha256"] = sha256_bytes(canonical_json(record))
        atomic_write_bytes(record_path, json.dumps(record, indent=1, sort_keys=True).encode())
        return record_path

    # -- reading -----------------------------------------------------------------------------
    def _verify(self, spec: RunSpec) -> tuple[str, str]:
        """(status, reason): status 'done', 'missing' or 'corrupt'."""
        traj_path, record_path = self.paths(spec)
        if not record_path.exists():
            if traj_path.exists():
                return "corrupt", "trajectory without record (run interrupted while being stored)"
            return "missing", ""
        try:
            record = json.loads(record_path.read_bytes())
            claimed = record.pop("record_sha256")
        except (ValueError, KeyError, UnicodeDecodeError, AttributeError) as exc:
            return "corrupt", f"unreadable record ({exc.__class__.__name__})"
        if sha256_bytes(canonical_json(record)) != claimed:
            return "corrupt", "record checksum mismatch"
        if record.get("run_id") != spec.run_id:
            return "corrupt", "record is for another run"
        if not traj_path.exists():
            return "corrupt", "record without trajectory"
        if sha256_file(traj_path) != record["trajectory"]["sha256"]:
            return "corrupt", "trajectory checksum mismatch"
        return "done", ""

    def status(self, spec: RunSpec) -> str:
        return self._verify(spec)[0]

    def is_done(self, spec: RunSpec) -> bool:
        return self.status(spec) == "done"

    def discard(self, spec: RunSpec, reason: str) -> None:
        """Remove a run's files so that it is recomputed (used for corrupt or partial runs)."""
        log.warning("run %s is corrupt (%s): discarding it, it will be recomputed", spec.run_id, reason)
        for path in self.paths(spec):
            path.unlink(missing_ok=True)

    def clear_inflight(self, spec: RunSpec) -> None:
        """Remove a stored run's in-flight directory (its checkpoint is no longer needed)."""
        import shutil

        shutil.rmtree(self.inflight_dir / spec.run_id, ignore_errors=True)

    def inflight(self) -> list[dict]:
        """Runs with a checkpoint under ``inflight/`` and not stored yet: run id, dV/V reached,
        equilibria and compute time so far (read from the checkpoint; unreadable ones reported)."""
        out = []
        if not self.inflight_dir.exists():
            return out
        for path in sorted(self.inflight_dir.glob("*/checkpoint.npz")):
            run_id = path.parent.name
            if (self.runs_dir / f"{run_id}.json").exists():
                continue
            try:
                from ..solver.checkpoint import load_checkpoint

                c = load_checkpoint(path)
                out.append(dict(run_id=run_id, dv_over_v=float(c.dvs[-1]), equilibria=len(c.records),
                                elapsed_seconds=c.elapsed_seconds, solver_version=c.fingerprint.get("solver_version"),
                                resumes=len(c.resumes)))
            except Exception as exc:  # noqa: BLE001 - an info listing must not fail on one file
                out.append(dict(run_id=run_id, error=str(exc)))
        return out

    def clean_temporaries(self) -> int:
        """Delete temporary files left by an interrupted sweep (run store and in-flight
        checkpoints); returns how many."""
        n = 0
        for tmp in [*self.runs_dir.glob(".*.tmp"), *self.inflight_dir.glob("*/.*.tmp"),
                    *self.inflight_dir.glob("*/meshes/.*.tmp")]:
            tmp.unlink(missing_ok=True)
            n += 1
        return n

    def read(self, spec: RunSpec) -> StoredRun:
        status, reason = self._verify(spec)
        if status != "done":
            raise TableError(f"run {spec.run_id} is {status}{': ' + reason if reason else ''}")
        traj_path, record_path = self.paths(spec)
        record = json.loads(record_path.read_bytes())
        trajectory = pd.read_parquet(traj_path, engine="pyarrow")
        return StoredRun(spec, normalise_trajectory(trajectory), record)

    def finished(self) -> list[RunSpec]:
        """Specs of every verified run in the store (corrupt ones are skipped with a warning)."""
        specs = []
        if not self.runs_dir.exists():
            return specs
        for record_path in sorted(self.runs_dir.glob("*.json")):
            try:
                spec = RunSpec(**json.loads(record_path.read_bytes())["spec"])
            except (ValueError, KeyError, TypeError) as exc:
                log.warning("skipping unreadable record %s (%s)", record_path.name, exc.__class__.__name__)
                continue
            status, reason = self._verify(spec)
            if status == "done":
                specs.append(spec)
            else:
                log.warning("skipping run %s: %s", spec.run_id, reason)
        return specs
