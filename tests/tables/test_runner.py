"""The production run function: a real (tiny) solver deflation, watched in its in-flight
directory while it runs and leaving nothing behind."""

import tempfile
from pathlib import Path

from shellinfer.tables.grid import RunSpec
from shellinfer.tables.runner import inflight_dir, solver_run


def test_solver_run_tiny_mesh_leaves_no_inflight_files():
    spec = RunSpec(fvk=1000.0, poisson=0.3, seed=0, vertices=42, dv_max=0.01)
    watch = inflight_dir(spec)
    assert watch.parent == Path(tempfile.gettempdir()) / "shellinfer-inflight"
    assert watch.name == spec.run_id
    out = solver_run(spec)
    assert len(out.trajectory) >= 2
    assert out.summary["vertices"] == 42 and out.summary["seed"] == 0
    assert out.trajectory["dv_over_v"].max() <= 0.01 + 1e-12
    assert not watch.exists()
