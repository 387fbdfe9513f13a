"""A wall-time budget for one Newton solve that keeps its last iterate (issue 23's resumable levels,
docs/resolved_w.md "Resumable levels").

A relaxation on a refined mesh (deflate.relax_refined) can take longer than one process may run
(a level of the resolved-W study: 71 Newton iterations of 10-15 s each on 82,430 vertices). Stopped
from outside, the solve keeps nothing. Here the solve stops itself once a deadline has passed, at
the start of a Newton iteration (before the linearisation at the current iterate), and hands
back that iterate with the constraints it was solved under (``StoppedIterate``), so that
``continue_from`` can go on from it later, in another process, under the same constraints.

A continued solve starts from a fresh continuation (no carried shift or eigenvector guess), as
any new attempt of find_equilibrium does; it is the same constrained problem (the volume target
and the dimple hold's targets are the stopped solve's, not re-anchored), so it ends at the same
equilibrium as the uninterrupted solve where the path does not pass a saddle differently
(tests/solver/test_refine.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .newton import Continuation, DimpleHold, NewtonSolver, find_equilibrium


@dataclass(frozen=True)
class WallBudget:
    """Stop once ``clock()`` passes ``deadline`` (seconds of that clock)."""

    deadline: float
    clock: Callable[[], float] = time.perf_counter

    def passed(self) -> bool:
        return self.clock() > self.deadline


@dataclass(frozen=True)
class StoppedIterate:
    """Where a budgeted solve stopped: the iterate, the volume it was solved at and the dimple
    hold (None: volume only), and the Hessian linearisations made in the solver until then
    (``linearisations``: one per Newton iteration, plus one per refactorisation of a predictor)."""

    x: np.ndarray
    v_target: float
    hold: DimpleHold | None
    linearisations: int


class WallBudgetReached(Exception):
    """A budgeted solve passed its deadline; ``stopped`` is where (StoppedIterate), ``solver`` the
    BudgetedSolver it ran in (its model and work counters)."""

    def __init__(self, stopped: StoppedIterate, solver: NewtonSolver):
        super().__init__(f"wall budget reached after {stopped.linearisations} linearisations")
        self.stopped = stopped
        self.solver = solver


class BudgetedSolver(NewtonSolver):
    """A NewtonSolver whose solves raise WallBudgetReached, with the current iterate, once
    ``budget`` has passed: checked before each linearisation, i.e. at the start of a Newton
    iteration, with the iterate about to be linearised. (Not at ``check_stop``: the one at the
    start of an iteration comes before the step's end point is linearised, so the iterate known
    there is one step old.) An iteration under way runs to its end, so the budget is overrun by
    up to one iteration. The solve itself is NewtonSolver's, unchanged."""

    def __init__(self, model, settings, stop_check=None, *, budget: WallBudget):
        super().__init__(model, settings, stop_check=stop_check)
        self.budget = budget
        self.linearisations = 0

    def linearise(self, x, cons, hessian=True):
        if self.budget.passed():
            stopped = StoppedIterate(np.array(x), float(cons.v_target), cons.hold, self.linearisations)
            raise WallBudgetReached(stopped, self)
        self.linearisations += int(hessian)
        return super().linearise(x, cons, hessian)


def continue_from(solver: NewtonSolver, stopped: StoppedIterate, rng: np.random.Generator):
    """Newton again from a stopped iterate under its own constraints (the hold's targets kept,
    not re-anchored at the iterate). Returns find_equilibrium's (Equilibrium, Continuation)."""
    return find_equilibrium(solver, stopped.x, stopped.v_target, Continuation(hold=stopped.hold), rng)
