import json

import pytest

from shellinfer.errors import TableError
from shellinfer.tables import RunSpec, RunStore
from tables_double import fake_run

SPEC = RunSpec(1e4, 0.3, 0, 642)


def test_round_trip_with_provenance(tmp_path):
    store = RunStore(tmp_path)
    out = fake_run(SPEC)
    store.write(SPEC, out, wall_seconds=1.5, host="h")
    assert store.status(SPEC) == "done"
    stored = store.read(SPEC)
    assert stored.trajectory["dv_over_v"].tolist() == out.trajectory["dv_over_v"].tolist()
    rec = stored.record
    assert rec["solver_version"] == "test-double-1" and rec["seed"] == 0 and rec["wall_seconds"] == 1.5
    assert rec["mesh"]["vertices"] == 642 and rec["mesh"]["edge_over_sqrt_dr"] > 0
    assert rec["settings"] == {"kind": "test double"} and len(rec["trajectory"]["sha256"]) == 64
    assert store.finished() == [SPEC]
    assert not list(store.runs_dir.glob(".*.tmp"))


def _stored(tmp_path):
    store = RunStore(tmp_path)
    store.write(SPEC, fake_run(SPEC), wall_seconds=0.1)
    return store, *store.paths(SPEC)


def test_flipped_byte_in_trajectory_is_corrupt(tmp_path):
    store, traj, _ = _stored(tmp_path)
    data = bytearray(traj.read_bytes())
    data[len(data) // 2] ^= 0xFF
    traj.write_bytes(bytes(data))
    assert store.status(SPEC) == "corrupt"
    with pytest.raises(TableError, match="checksum"):
        store.read(SPEC)
    assert store.finished() == []


def test_truncated_or_edited_record_is_corrupt(tmp_path):
    store, _, record = _stored(tmp_path)
    text = record.read_text()
    record.write_text(text[: len(text) // 2])
    assert store.status(SPEC) == "corrupt"
    rec = json.loads(text)
    rec["summary"]["buckle1_dv_over_v"] = 0.5  # an edit without recomputing the checksum
    record.write_text(json.dumps(rec))
    assert store.status(SPEC) == "corrupt"


def test_trajectory_without_record_is_an_interrupted_run(tmp_path):
    store, _, record = _stored(tmp_path)
    record.unlink()
    assert store.status(SPEC) == "corrupt"
    store.discard(SPEC, "test")
    assert store.status(SPEC) == "missing"


def test_bad_solver_output_is_rejected(tmp_path):
    store = RunStore(tmp_path)
    out = fake_run(SPEC)
    del out.summary["solver_version"]
    with pytest.raises(TableError, match="summary lacks"):
        store.write(SPEC, out, wall_seconds=0)
    out = fake_run(SPEC)
    with pytest.raises(TableError, match="lacks columns"):
        store.write(SPEC, type(out)(out.trajectory.drop(columns=["folds"]), out.summary), wall_seconds=0)
    with pytest.raises(TableError, match="summary is for"):
        store.write(RunSpec(2e4, 0.3, 0, 642), out, wall_seconds=0)
    assert store.status(SPEC) == "missing"
