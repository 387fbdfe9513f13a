import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shellinfer.sweep import run_sweep
from shellinfer.tables import GridSpec, RunSpec, RunStore
from tables_double import fake_run

GRID = GridSpec(fvk_values=(1e3, 1e4), poisson=(0.0, 0.5), seeds=2, vertices=642)  # 6 runs


def _records(store):
    return {p.name: p.read_bytes() for p in store.runs_dir.glob("*.json")}


def test_sweep_then_restart_skips_finished(tmp_path):
    store = RunStore(tmp_path)
    specs = GRID.runs()
    first = run_sweep(specs, store, run_fn=fake_run, workers=1)
    assert len(first.computed) == len(specs) == 6 and first.complete
    before = _records(store)
    again = run_sweep(specs, store, run_fn=fake_run, workers=1)
    assert again.computed == () and len(again.already_done) == 6
    assert _records(store) == before  # finished runs untouched


def test_restart_redoes_only_corrupt_partial_and_in_flight(tmp_path):
    store = RunStore(tmp_path)
    specs = GRID.runs()
    run_sweep(specs, store, run_fn=fake_run, workers=1)
    a, b, c = specs[0], specs[1], specs[2]
    traj_a, _ = store.paths(a)
    traj_a.write_bytes(traj_a.read_bytes()[:100])               # truncated trajectory
    store.paths(b)[1].unlink()                                 # killed between the two renames
    store.paths(c)[0].unlink(); store.paths(c)[1].unlink()     # never finished
    (store.runs_dir / f".{c.run_id}.parquet.abc.tmp").write_bytes(b"half")  # in flight when killed
    report = run_sweep(specs, store, run_fn=fake_run, workers=1)
    assert set(report.computed) == {a.run_id, b.run_id, c.run_id}
    assert set(report.discarded) == {a.run_id, b.run_id}
    assert len(report.already_done) == 3
    assert all(store.is_done(s) for s in specs)
    assert not list(store.runs_dir.glob(".*.tmp"))


def test_max_runs_leaves_the_rest_pending(tmp_path):
    store = RunStore(tmp_path)
    report = run_sweep(GRID.runs(), store, run_fn=fake_run, workers=1, max_runs=2)
    assert len(report.computed) == 2 and len(report.pending) == 4 and not report.complete
    report = run_sweep(GRID.runs(), store, run_fn=fake_run, workers=1)
    assert len(report.computed) == 4


def test_a_failed_run_is_reported_and_the_others_stored(tmp_path):
    store = RunStore(tmp_path)
    specs = GRID.runs()[:2] + [RunSpec(1e4, 0.0, 666, 642)]
    report = run_sweep(specs, store, run_fn=fake_run, workers=1)
    assert len(report.computed) == 2
    assert [f[0] for f in report.failed] == [specs[2].run_id] and "deliberate" in report.failed[0][1]
    assert store.status(specs[2]) == "missing"  # retried by the next invocation


def test_local_process_pool(tmp_path):
    store = RunStore(tmp_path)
    report = run_sweep(GRID.runs(), store, run_fn=fake_run, workers=2)
    assert report.executor == "processes:2" and len(report.computed) == 6
    hosts = {json.loads(p.read_text())["host"] for p in store.runs_dir.glob("*.json")}
    assert len(hosts) == 1


def test_dask_local_cluster_by_address(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        store = RunStore(tmp_path)
        report = run_sweep(GRID.runs(), store, run_fn=fake_run, dask=cluster.scheduler_address)
        assert report.executor.startswith("dask:tcp://") and len(report.computed) == 6
        again = run_sweep(GRID.runs(), store, run_fn=fake_run, dask=cluster.scheduler_address)
        assert again.computed == ()
    assert all(store.is_done(s) for s in GRID.runs())


def test_killed_sweep_restarted_with_the_same_command(tmp_path):
    """SIGKILL a real `shellinfer tables build` mid-sweep; the same command then finishes the rest."""
    here = Path(__file__).parent
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(here), os.environ.get("PYTHONPATH", "")]),
               SHELLINFER_FAKE_RUN_SLEEP="0.3")
    cmd = [sys.executable, "-m", "shellinfer.cli", "tables", "build", "--store", str(tmp_path / "store"),
           "--fvk", "1e3 1e4", "--poisson", "0 0.5", "--seeds", "2", "--vertices", "642", "--workers", "1",
           "--run-fn", "tables_double:fake_run", "--no-assemble"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    store = RunStore(tmp_path / "store")
    deadline = time.time() + 60
    while time.time() < deadline and len(list(store.runs_dir.glob("*.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = [s for s in GRID.runs() if store.is_done(s)]
    assert 2 <= len(done) < 6
    before = {s.run_id: store.paths(s)[1].read_bytes() for s in done}
    env["SHELLINFER_FAKE_RUN_SLEEP"] = "0"
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"{6 - len(done)} computed, {len(done)} already done" in out.stdout
    assert all(store.is_done(s) for s in GRID.runs())
    assert {s.run_id: store.paths(s)[1].read_bytes() for s in done} == before
