"""The production run function of a sweep: one deflation by the forward solver."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from ..errors import TableError
from .grid import RunSpec
from .store import RunOutput


def inflight_dir(spec: RunSpec) -> Path:
    """Where a running deflation writes its trajectory as it goes (``trajectory.csv``, rewritten
    atomically after every equilibrium): ``<tmp>/shellinfer-inflight/<run_id>/`` on the machine
    that runs it, removed when the run has finished. For watching a long sweep; never read as data
    (the run store is)."""
    return Path(tempfile.gettempdir()) / "shellinfer-inflight" / spec.run_id


def solver_run(spec: RunSpec) -> RunOutput:
    """Deflate the shell of ``spec`` with :func:`shellinfer.solver.simulate` (one run of the table)."""
    try:
        from ..solver import simulate
    except ImportError as exc:
        raise TableError(f"the forward solver is not available ({exc}); cannot build tables") from exc
    watch = inflight_dir(spec)
    shutil.rmtree(watch, ignore_errors=True)  # a previous, interrupted attempt
    try:
        res = simulate(spec.fvk, spec.poisson, vertices=spec.vertices, dv_max=spec.dv_max, seed=spec.seed,
                       out_dir=watch, progress=False, mesh_dv=())
    finally:
        shutil.rmtree(watch, ignore_errors=True)
    return RunOutput(trajectory=res.trajectory, summary=dict(res.summary))
