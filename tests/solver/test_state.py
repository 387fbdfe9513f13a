"""The deflation's state as one value (solver/state.py): advance, checkpoint files of the format
written before it, and the change of positions a mesh refinement will make (with_positions)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from shellinfer.solver.checkpoint import DeflationCheckpoint, load_checkpoint, run_fingerprint, save_checkpoint
from shellinfer.solver.deflate import DeflationSettings, advance, deflate
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSolver
from shellinfer.solver.state import DeflationState, restore_solver

# Written by the solver before the state was one value (deflate.py with closure locals), by
# `shellinfer simulate --fvk 9330 --poisson 0.3 --vertices 642 --dv-max 0.06`: 17 equilibria,
# buckled near dV/V 0.034 (the dimple held), 62 KB.
OLD_FILE = Path(__file__).parents[1] / "data" / "checkpoint_v1_fvk9330_642.npz"

# As in test_checkpoint.py: a thick shell on 642 vertices buckles (held) near dV/V 0.13 in seconds.
FVK, NU, NV = 800.0, 0.3, 642


def test_a_checkpoint_of_the_earlier_solver_loads_and_resumes():
    c = load_checkpoint(OLD_FILE)
    st = c.state
    assert isinstance(st, DeflationState) and st.stop_reason is None and st.continuation is not None
    assert st.k == 16 and len(st.records) == 17 and st.dvs[-1] == pytest.approx(0.06)
    assert st.x_last.shape == (642, 3) and st.x_prev.shape == (642, 3)
    assert st.hold is not None and st.predictor_at is not None and st.mu_pd is not None
    np.testing.assert_array_equal(st.hold_axis, st.hold.axis)  # read from the hold
    assert st.continuation.predictor.solve is None  # rebuilt on resume (restore_solver)
    assert c.dvs == st.dvs and c.records == st.records  # a checkpoint reads as its state
    assert [r.state for r in st.records][:2] == ["spherical", "spherical"] and st.records[-1].state != "spherical"
    # It continues (with this version's fingerprint, so that a version bump does not break the test).
    model = build_model(Material(9330.0, 0.3), 642)
    settings = DeflationSettings(dv_max=0.065)
    resumed = DeflationCheckpoint(fingerprint=run_fingerprint(model, settings), state=st)
    records, stop, _ = deflate(model, settings, resume=resumed)
    assert stop == "reached dv_max" and len(records) > 17 and records[-1].dv_over_v == pytest.approx(0.065)
    assert records[:17] == list(st.records) and all(r.converged for r in records)


def test_state_round_trips_through_a_file_with_its_continuation_dropped(tmp_path):
    st = load_checkpoint(OLD_FILE).state.with_positions(np.zeros((642, 3)), np.ones((642, 3)))
    assert st.continuation is None and st.hold is None and st.hold_axis is not None
    save_checkpoint(tmp_path / "c.npz", DeflationCheckpoint(fingerprint={}, state=st))
    back = load_checkpoint(tmp_path / "c.npz").state
    assert back.continuation is None and back.stop_reason is None
    np.testing.assert_array_equal(back.hold_axis, st.hold_axis)
    np.testing.assert_array_equal(back.x_prev, st.x_prev)
    # NaN-aware: records of files older than a field hold its NaN default (records.py).
    np.testing.assert_equal([dataclasses.asdict(r) for r in back.records], [dataclasses.asdict(r) for r in st.records])
    assert back.rng_state == st.rng_state and back.step == st.step


@pytest.fixture(scope="module")
def run():
    model = build_model(Material(FVK, NU), NV)
    settings = DeflationSettings(dv_max=0.16, seed=3)
    states = []
    records, stop, _ = deflate(model, settings, on_checkpoint=lambda c: states.append(c.state))
    assert stop == "reached dv_max"
    return model, settings, records, states


def _continue(model, settings, state):
    """One advance from ``state`` restored into a fresh solver."""
    solver = NewtonSolver(model, settings.newton)
    rng = np.random.default_rng(settings.seed)
    state = restore_solver(solver, rng, state, model.volume0 * (1.0 - state.dvs[-1]))
    return advance(model, solver, state, settings, rng)


def test_advance_from_a_restored_state_gives_the_runs_next_equilibrium(run):
    model, settings, records, states = run
    i = next(i for i, s in enumerate(states) if s.hold is not None) + 1  # past the buckling start
    nxt = _continue(model, settings, states[i])
    assert nxt.stop_reason is None and nxt.k == states[i].k + 1 and len(nxt.records) == len(states[i].records) + 1
    assert nxt.records[-1].pressure_over_landau == pytest.approx(records[nxt.k].pressure_over_landau, rel=1e-7)
    assert nxt.step == pytest.approx(states[i + 1].step, rel=1e-12) and nxt.dvs == pytest.approx(states[i + 1].dvs)
    # At dv_max the next advance only stops.
    end = _continue(model, settings, states[-1])
    assert end.stop_reason == "reached dv_max" and end.records == states[-1].records


def test_a_state_with_its_positions_mapped_identically_continues_to_the_same_equilibrium(run):
    """What a mesh refinement will do, with the identity map: positions replaced, the
    mesh-dependent continuation (hold targets, shift, eigenvector, predictor point) dropped and
    rebuilt by restore_solver (hold re-anchored about the same axis, predictor refactorised)."""
    model, settings, records, states = run
    held = [i for i, s in enumerate(states) if s.hold is not None]
    for i in (held[0] - 2, held[0] + 1):  # on the spherical branch, and held after the buckling
        s = states[i]
        mapped = s.with_positions(s.x_last.copy(), s.x_prev.copy())
        assert mapped.continuation is None and (mapped.hold_axis is None) == (s.hold is None)
        a, b = _continue(model, settings, s), _continue(model, settings, mapped)
        assert b.k == a.k and b.dvs == a.dvs and b.records[-1].state == a.records[-1].state
        assert b.records[-1].pressure_over_landau == pytest.approx(a.records[-1].pressure_over_landau, rel=1e-8)
        np.testing.assert_allclose(b.x_last, a.x_last, atol=1e-6)
        assert (b.hold is None) == (a.hold is None)
