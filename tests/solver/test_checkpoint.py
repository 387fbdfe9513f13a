"""Checkpoint and resume (solver/checkpoint.py): a resumed deflation continues the same run."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from shellinfer.solver import simulate
from shellinfer.solver.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from shellinfer.solver.deflate import DeflationSettings, deflate
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model

# A thick shell on the 642-vertex icosphere buckles (into an axisymmetric dimple, held) near
# dV/V 0.13 within a few seconds: the resume then has to restore the hold, the generator and
# the predictor. A machinery check, not physics.
FVK, NU, NV = 800.0, 0.3, 642


@pytest.fixture(scope="module")
def uninterrupted():
    model = build_model(Material(FVK, NU), NV)
    settings = DeflationSettings(dv_max=0.16, seed=3)
    checkpoints = []
    records, stop, solver = deflate(model, settings, on_checkpoint=checkpoints.append)
    assert stop == "reached dv_max"
    return settings, records, checkpoints, solver


def test_resumed_deflation_continues_the_same_run(uninterrupted):
    settings, records, checkpoints, solver = uninterrupted
    assert len(checkpoints) == len(records)  # one after the rest sphere, one per equilibrium
    held = [i for i, c in enumerate(checkpoints) if c.hold is not None]
    assert held, "the test case must buckle (the hold is then set)"
    i = held[0] + 1  # resume one equilibrium after the buckling start
    assert i < len(records) - 2 and checkpoints[i].predictor
    model = build_model(Material(FVK, NU), NV)
    again, stop, solver2 = deflate(model, settings, resume=checkpoints[i])
    assert stop == "reached dv_max" and len(again) == len(records)
    for a, b in zip(records, again):
        assert a.step == b.step and a.dv_over_v == pytest.approx(b.dv_over_v, abs=1e-12)
        assert a.state == b.state and a.folds == b.folds
        assert a.pressure_over_landau == pytest.approx(b.pressure_over_landau, rel=1e-7)
        assert a.energy_total == pytest.approx(b.energy_total, rel=1e-9)
    assert [r.newton_iterations for r in again[i + 1:]] == [r.newton_iterations for r in records[i + 1:]]
    # The work counters continue (the resume adds one factorisation, for the predictor).
    assert solver2.iterations == solver.iterations
    assert solver2.factorizations == solver.factorizations + 1


def test_checkpoint_file_round_trip(uninterrupted, tmp_path):
    _, records, checkpoints, _ = uninterrupted
    c = checkpoints[-2]
    save_checkpoint(tmp_path / "c.npz", c)
    r = load_checkpoint(tmp_path / "c.npz")
    np.testing.assert_array_equal(r.x_last, c.x_last)
    np.testing.assert_array_equal(r.x_prev, c.x_prev)
    assert r.rng_state == c.rng_state and r.dvs == c.dvs and r.step == c.step and r.k == c.k
    assert r.records[-1].pressure_over_landau == c.records[-1].pressure_over_landau
    np.testing.assert_array_equal(r.hold[0], c.hold[0])
    np.testing.assert_array_equal(r.hold[1], c.hold[1])
    assert r.fingerprint == c.fingerprint and r.counters == c.counters
    # Another run refuses it, naming the difference.
    other = build_model(Material(FVK * 1.1, NU), NV)
    with pytest.raises(CheckpointError, match="fvk"):
        deflate(other, DeflationSettings(dv_max=0.16, seed=3), resume=r)
    with pytest.raises(CheckpointError, match="settings.*seed"):
        deflate(build_model(Material(FVK, NU), NV), DeflationSettings(dv_max=0.16, seed=4), resume=r)
    # A truncated file is reported, not half-read.
    data = (tmp_path / "c.npz").read_bytes()
    (tmp_path / "bad.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(tmp_path / "bad.npz")


def test_simulate_resume_continues_a_run_deeper(tmp_path):
    first = simulate(FVK, NU, vertices=NV, dv_max=0.08, seed=1, out_dir=tmp_path, mesh_dv=(), checkpoint_every_s=0)
    assert (tmp_path / "checkpoint.npz").exists() and first.summary["resumes"] == []
    n1 = len(first.trajectory)
    deeper = simulate(FVK, NU, vertices=NV, dv_max=0.1, seed=1, out_dir=tmp_path, mesh_dv=(), resume=True)
    df = pd.read_csv(tmp_path / "trajectory.csv")
    assert len(df) == len(deeper.trajectory) > n1
    pd.testing.assert_frame_equal(df.iloc[:n1].reset_index(drop=True),
                                  pd.read_csv(_csv(first.trajectory, tmp_path)), check_dtype=False)
    assert df["dv_over_v"].is_monotonic_increasing and df["dv_over_v"].iloc[-1] == pytest.approx(0.1)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert len(s["resumes"]) == 1 and s["resumes"][0]["dv_over_v"] == pytest.approx(0.08)
    assert s["wall_seconds"] >= s["resumes"][0]["elapsed_seconds"]
    assert s["counters"]["newton_iterations"] > first.summary["counters"]["newton_iterations"]
    with pytest.raises(CheckpointError, match="seed"):
        simulate(FVK, NU, vertices=NV, dv_max=0.1, seed=2, out_dir=tmp_path, mesh_dv=(), resume=True)


def _csv(frame, tmp_path):
    path = tmp_path / "first.csv"
    frame.to_csv(path, index=False)
    return path


def test_cli_resume_without_checkpoint_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "shellinfer.cli", "simulate", "--fvk", "800", "--poisson", "0.3",
                        "--vertices", "42", "--resume", "--out", str(tmp_path)], capture_output=True, text=True)
    assert p.returncode == 2
    assert "cannot resume" in p.stderr and "no checkpoint" in p.stderr and "Traceback" not in p.stderr
