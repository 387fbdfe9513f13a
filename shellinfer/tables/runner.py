"""The production run function of a sweep: one deflation by the forward solver."""

from __future__ import annotations

import contextlib
import logging
import shutil
import tempfile
from pathlib import Path

from ..errors import TableError
from .grid import RunSpec
from .store import RunOutput

log = logging.getLogger(__name__)


def inflight_dir(spec: RunSpec, root=None) -> Path:
    """Where a running deflation writes as it goes: ``trajectory.csv`` (rewritten atomically after
    every equilibrium, for watching a long sweep; never read as data) and ``checkpoint.npz``
    (the loop's state, saved every 30 s of computing: a killed run resumes from it). ``root``:
    the sweep's in-flight directory (``<store>/inflight`` for local sweeps, so that a checkpoint
    survives a reboot and can be carried to another machine with the store); default
    ``<tmp>/shellinfer-inflight`` on the machine that runs it (Dask workers). Removed when the
    run has finished."""
    base = Path(root) if root is not None else Path(tempfile.gettempdir()) / "shellinfer-inflight"
    return base / spec.run_id


def solver_run(spec: RunSpec, checkpoint_root=None) -> RunOutput:
    """Deflate the shell of ``spec`` with :func:`shellinfer.solver.simulate` (one run of the table),
    continuing from the checkpoint of an interrupted attempt when there is a usable one (same
    solver version, model and settings; otherwise it starts over, and says why)."""
    try:
        from ..solver import simulate
        from ..solver.checkpoint import CheckpointError
    except ImportError as exc:
        raise TableError(f"the forward solver is not available ({exc}); cannot build tables") from exc
    watch = inflight_dir(spec, checkpoint_root)
    with _exclusive(watch, spec):
        return _solve(spec, watch, checkpoint_root, simulate, CheckpointError)


@contextlib.contextmanager
def _exclusive(watch: Path, spec: RunSpec):
    """Hold an advisory lock on the run's in-flight directory: a worker orphaned by a killed sweep
    may still be computing this run, and two processes must not write one checkpoint. (POSIX
    flock; released by the kernel when the holder dies. Elsewhere, no lock.)"""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    watch.mkdir(parents=True, exist_ok=True)
    with open(watch / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise TableError(f"run {spec.run_id} is being computed by another process (lock on {watch}); "
                             "wait for it or stop it, then restart the sweep") from None
        yield


def _solve(spec, watch, checkpoint_root, simulate, CheckpointError):
    # A table run ends at its first state with folded faces: assembly uses a run only up to there
    # (assemble._first_folded_dv), and the deeper, unresolved states cost about half of a
    # high-fvk run's hours (tables from session 13 on; earlier runs went on to dv_max).
    kwargs = dict(vertices=spec.vertices, dv_max=spec.dv_max, seed=spec.seed, out_dir=watch, progress=False,
                  mesh_dv=(), final_mesh=False, stop_when_folded=True)
    res = None
    if (watch / "checkpoint.npz").exists():
        try:
            res = simulate(spec.fvk, spec.poisson, resume=True, **kwargs)
            log.info("run %s resumed from its checkpoint", spec.run_id)
        except CheckpointError as exc:
            log.warning("run %s: checkpoint not usable (%s); starting over", spec.run_id, exc)
    if res is None:
        # A previous attempt without a usable checkpoint: start over (the lock file stays).
        for old in watch.iterdir():
            shutil.rmtree(old) if old.is_dir() else (old.unlink() if old.name != ".lock" else None)
        res = simulate(spec.fvk, spec.poisson, **kwargs)
    if checkpoint_root is None:
        # Worker-local (Dask): nobody else will remove it. A sweep's own in-flight directory is
        # removed by the sweep once the run is stored (a kill in between then loses nothing).
        shutil.rmtree(watch, ignore_errors=True)
    return RunOutput(trajectory=res.trajectory, summary=dict(res.summary))
