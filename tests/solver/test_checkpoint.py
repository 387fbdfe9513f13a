"""Checkpoint and resume (solver/checkpoint.py): a resumed deflation continues the same run."""

import dataclasses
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


def _same_state(a, b):
    """Two checkpoints of the same step carry the same loop state (positions to the tolerance)."""
    assert a.k == b.k and a.dvs == pytest.approx(b.dvs, abs=1e-12) and a.step == pytest.approx(b.step, rel=1e-12)
    assert a.rng_state == b.rng_state and a.pending_probes == b.pending_probes
    np.testing.assert_allclose(a.x_last, b.x_last, atol=1e-7)
    assert (a.hold is None) == (b.hold is None)
    if a.hold is not None:
        np.testing.assert_array_equal(a.hold.axis, b.hold.axis)
        np.testing.assert_allclose(a.hold.targets, b.hold.targets, rtol=1e-9)
    assert (a.mu_pd is None) == (b.mu_pd is None) and (a.predictor_at is None) == (b.predictor_at is None)


def test_resumed_deflation_continues_the_same_run(uninterrupted, tmp_path):
    settings, records, checkpoints, solver = uninterrupted
    assert len(checkpoints) == len(records)  # one after the rest sphere, one per equilibrium
    held = [i for i, c in enumerate(checkpoints) if c.hold is not None]
    assert held, "the test case must buckle (the hold is then set)"
    i = held[0] + 1  # resume one equilibrium after the buckling start
    assert i < len(records) - 2 and checkpoints[i].predictor_at is not None
    save_checkpoint(tmp_path / "c.npz", checkpoints[i])  # through the file, as after a kill
    model = build_model(Material(FVK, NU), NV)
    resumed = []
    again, stop, solver2 = deflate(model, settings, resume=load_checkpoint(tmp_path / "c.npz"),
                                   on_checkpoint=resumed.append)
    assert stop == "reached dv_max" and len(again) == len(records)
    for a, b in zip(records, again):
        assert a.step == b.step and a.dv_over_v == pytest.approx(b.dv_over_v, abs=1e-12)
        assert a.state == b.state and a.folds == b.folds
        assert a.pressure_over_landau == pytest.approx(b.pressure_over_landau, rel=1e-7)
        assert a.energy_total == pytest.approx(b.energy_total, rel=1e-9)
    assert [r.newton_iterations for r in again[i + 1:]] == [r.newton_iterations for r in records[i + 1:]]
    assert len(resumed) == len(records) - i  # the resumed state itself, then one per equilibrium
    for a, b in zip(checkpoints[i:], resumed):
        _same_state(a, b)
    assert [r["step"] for r in resumed[-1].resumes] == [checkpoints[i].k]
    # The work counters continue (the resume adds one factorisation, for the predictor).
    assert solver2.counters.iterations == solver.counters.iterations
    assert solver2.counters.factorizations == solver.counters.factorizations + 1


def test_checkpoint_file_round_trip(uninterrupted, tmp_path):
    _, records, checkpoints, _ = uninterrupted
    c = checkpoints[-2]
    save_checkpoint(tmp_path / "c.npz", c)
    r = load_checkpoint(tmp_path / "c.npz")
    for name in ("x_last", "x_prev", "buckle_axis", "predictor_at"):
        np.testing.assert_array_equal(getattr(r, name), getattr(c, name))
    assert (r.eigvec is None) == (c.eigvec is None)
    assert r.rng_state == c.rng_state and r.dvs == c.dvs and r.step == c.step and r.k == c.k
    assert r.mu_pd == c.mu_pd and r.pending_probes == c.pending_probes and r.resumes == c.resumes
    assert r.elapsed_seconds == c.elapsed_seconds
    np.testing.assert_equal([dataclasses.astuple(a) for a in r.records], [dataclasses.astuple(a) for a in c.records])  # NaN == NaN
    np.testing.assert_array_equal(r.hold.axis, c.hold.axis)
    np.testing.assert_array_equal(r.hold.targets, c.hold.targets)
    assert r.fingerprint == c.fingerprint and r.counters == c.counters
    assert r.state.stop_reason is None and r.state.continuation is not None  # the loop's state, as one value
    np.testing.assert_array_equal(r.state.hold_axis, c.state.hold_axis)
    # Another run refuses it, naming the difference.
    other = build_model(Material(FVK * 1.1, NU), NV)
    with pytest.raises(CheckpointError, match="fvk"):
        deflate(other, DeflationSettings(dv_max=0.16, seed=3), resume=r)
    with pytest.raises(CheckpointError, match="settings.*seed"):
        deflate(build_model(Material(FVK, NU), NV), DeflationSettings(dv_max=0.16, seed=4), resume=r)
    with pytest.raises(CheckpointError, match="beyond dv_max"):
        deflate(build_model(Material(FVK, NU), NV), DeflationSettings(dv_max=0.05, seed=3), resume=r)
    # Damaged files are reported, never half-read.
    data = (tmp_path / "c.npz").read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 1):
        (tmp_path / "bad.npz").write_bytes(data[:cut])
        with pytest.raises(CheckpointError, match="not a readable"):
            load_checkpoint(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", meta=np.frombuffer(b"[1, 2]", dtype=np.uint8), x_last=c.x_last)
    with pytest.raises(CheckpointError, match="not a deflation checkpoint"):
        load_checkpoint(tmp_path / "other.npz")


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
    with pytest.raises(CheckpointError, match="beyond dv_max"):
        simulate(FVK, NU, vertices=NV, dv_max=0.09, seed=1, out_dir=tmp_path, mesh_dv=(), resume=True)
    # Starting over in the directory would overwrite the checkpoint: refused.
    with pytest.raises(CheckpointError, match="earlier run"):
        simulate(FVK, NU, vertices=NV, dv_max=0.1, seed=1, out_dir=tmp_path, mesh_dv=())


def _csv(frame, tmp_path):
    path = tmp_path / "first.csv"
    frame.to_csv(path, index=False)
    return path


def test_cli_resume_without_checkpoint_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "shellinfer.cli", "simulate", "--fvk", "800", "--poisson", "0.3",
                        "--vertices", "42", "--resume", "--out", str(tmp_path)], capture_output=True, text=True)
    assert p.returncode == 2
    assert "cannot resume" in p.stderr and "no checkpoint" in p.stderr and "Traceback" not in p.stderr


def test_sigterm_saves_the_checkpoint_and_exits_like_ctrl_c(tmp_path):
    import os
    import signal
    import time

    p = subprocess.Popen([sys.executable, "-m", "shellinfer.cli", "simulate", "--fvk", str(FVK), "--poisson", str(NU),
                          "--vertices", "2562", "--dv-max", "0.5", "--out", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 240
        while not (tmp_path / "checkpoint.npz").exists() and time.time() < deadline and p.poll() is None:
            time.sleep(0.5)
        assert (tmp_path / "checkpoint.npz").exists(), "no checkpoint written"
        time.sleep(3.0)  # a few more equilibria, so that the interrupt's save is not the first one
        os.kill(p.pid, signal.SIGTERM)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err
    c = load_checkpoint(tmp_path / "checkpoint.npz")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["stop_reason"] == "interrupted"
    # The saved state is the last equilibrium recorded (or the one before, if the signal came
    # between the trajectory's write and the checkpoint's).
    assert len(pd.read_csv(tmp_path / "trajectory.csv")) - len(c.records) in (0, 1)


def test_a_failed_attempt_is_checkpointed_with_the_halved_step(monkeypatch):
    """Solver 0.7.2: after an attempt fails, the checkpoint is saved with the halved step, so that
    a resume does not repeat the failed attempt (at high fvk one took 30 min). The failure is
    forced here: the first attempt beyond dV/V 0.145 (after the buckling, ~0.13) returns unconverged."""
    from shellinfer.solver import deflate as deflate_module, newton

    real = newton.find_equilibrium
    failed = []

    def solve(solver, x, v_target, continuation, rng, **kw):
        if not failed and 1 - v_target / solver.model.volume0 > 0.145:
            failed.append(v_target)
            return newton.Equilibrium(x, 0.0, False, None, None, 1, 0, 1.0), continuation
        return real(solver, x, v_target, continuation, rng, **kw)

    monkeypatch.setattr(deflate_module, "find_equilibrium", solve)
    model = build_model(Material(FVK, NU), NV)
    checkpoints = []
    records, stop, _ = deflate(model, DeflationSettings(dv_max=0.16, seed=3), on_checkpoint=checkpoints.append)
    assert stop == "reached dv_max" and failed
    same_k = [(a, b) for a, b in zip(checkpoints, checkpoints[1:]) if a.k == b.k]
    assert len(same_k) == 1
    before, after = same_k[0]
    assert after.step == pytest.approx(before.step / 2, rel=1e-12)
    assert after.dvs == before.dvs and len(after.records) == len(before.records)
    assert len(checkpoints) == len(records) + 1


def test_a_checkpoint_written_before_the_newton_thresholds_were_named_is_accepted():
    """Solver 0.7.2 checkpoints lack the NewtonSettings fields that were literals in the loop
    (local_residual, recheck_every, shift_*, ...): they are read at their defaults, which are those
    literals, so such a run resumes; a value that differs from the default is still refused."""
    from dataclasses import fields

    from shellinfer.solver.checkpoint import DeflationCheckpoint, check_fingerprint, run_fingerprint
    from shellinfer.solver.newton import NewtonSettings

    model = build_model(Material(FVK, NU), 42)
    expected = run_fingerprint(model, DeflationSettings())
    old = json.loads(json.dumps(expected))
    named = [f.name for f in fields(NewtonSettings)][NAMED_FROM:]
    assert named[0] == "local_residual"
    for name in named:
        del old["settings"]["newton"][name]
    check_fingerprint(DeflationCheckpoint(fingerprint=old, state=None), expected)
    old["settings"]["newton"]["gtol"] = 1e-3
    with pytest.raises(CheckpointError, match="newton"):
        check_fingerprint(DeflationCheckpoint(fingerprint=old, state=None), expected)


# Index of the first NewtonSettings field named with the solver's restructuring (2026-12-17).
NAMED_FROM = 13
