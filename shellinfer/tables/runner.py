"""The production run function of a sweep: one deflation by the forward solver."""

from __future__ import annotations

from ..errors import TableError
from .grid import RunSpec
from .store import RunOutput


def solver_run(spec: RunSpec) -> RunOutput:
    """Deflate the shell of ``spec`` with :func:`shellinfer.solver.simulate` (one run of the table)."""
    try:
        from ..solver import simulate
    except ImportError as exc:
        raise TableError(f"the forward solver is not available ({exc}); cannot build tables") from exc
    res = simulate(spec.fvk, spec.poisson, vertices=spec.vertices, dv_max=spec.dv_max, seed=spec.seed,
                   out_dir=None, progress=False)
    return RunOutput(trajectory=res.trajectory, summary=dict(res.summary))
