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


def test_sweep_resumes_an_interrupted_run_from_its_checkpoint(tmp_path):
    from shellinfer.solver import simulate
    from shellinfer.sweep import run_sweep
    from shellinfer.tables import RunStore

    spec = RunSpec(fvk=1000.0, poisson=0.3, seed=0, vertices=162, dv_max=0.04)
    store = RunStore(tmp_path / "store")
    watch = inflight_dir(spec, store.inflight_dir)
    # An attempt killed at dV/V 0.02: its checkpoint is what a kill leaves behind (saved
    # every 30 s of computing and on an interrupt).
    simulate(spec.fvk, spec.poisson, vertices=spec.vertices, dv_max=0.02, seed=spec.seed, out_dir=watch,
             mesh_dv=(), checkpoint_every_s=0)
    (watch / ".checkpoint.npz.x.tmp").write_bytes(b"partial")  # a write cut short
    listed = store.inflight()
    assert [c["run_id"] for c in listed] == [spec.run_id] and listed[0]["dv_over_v"] == 0.02
    report = run_sweep([spec], store, workers=1)
    assert report.computed == (spec.run_id,), report.failed
    stored = store.read(spec)
    assert [r["dv_over_v"] for r in stored.record["summary"]["resumes"]] == [0.02]
    assert stored.trajectory["dv_over_v"].max() == 0.04
    assert not watch.exists() and store.inflight() == []


def test_unusable_checkpoint_starts_over_and_a_locked_run_is_refused(tmp_path):
    import fcntl

    import pytest

    from shellinfer.errors import TableError

    spec = RunSpec(fvk=1000.0, poisson=0.3, seed=0, vertices=42, dv_max=0.01)
    root = tmp_path / "inflight"
    watch = inflight_dir(spec, root)
    watch.mkdir(parents=True)
    (watch / "checkpoint.npz").write_bytes(b"not a checkpoint")
    out = solver_run(spec, checkpoint_root=root)
    assert out.summary["resumes"] == [] and out.trajectory["dv_over_v"].max() <= 0.01 + 1e-12
    assert (watch / "checkpoint.npz").exists()  # the new attempt's (the sweep removes it once stored)
    with open(watch / ".lock", "w") as fh:  # another process computing this run
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(TableError, match="another process"):
            solver_run(spec, checkpoint_root=root)
