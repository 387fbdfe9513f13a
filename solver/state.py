"""The state of a deflation between two equilibria, as one value (deflate.py's loop carries it).

A deflation is ``state = advance(model, solver, state, settings, rng)`` until ``state.stop_reason``
is set (deflate.py); a checkpoint is this value with the run's fingerprint beside it
(checkpoint.py). Everything the next iteration needs is here, so that a state restored into a
fresh NewtonSolver (``restore_solver``) continues the run as the live one would.

The solver's part is the Newton continuation (newton.Continuation: the dimple hold, the last
shift, the eigenvector guess and the tangent predictor, whose factorisation a live state holds and
a checkpoint stores as the point where it was made) and the work counters; the NewtonSolver itself
is a per-mesh workspace.

Mesh dependence (for a change of mesh, e.g. a local refinement): only ``x_last``, ``x_prev``,
the continuation (the hold's targets, the shift, the eigenvector guess and the predictor point)
and ``mesh`` (the refined rest mesh, None while the run is on its initial one) refer to the
mesh's vertices. The records, volumes, step, probes, generator, buckling axis, hold
axis, counters and resumes do not. ``with_positions`` maps a state onto another mesh: the
positions replaced, the continuation dropped (None); ``restore_solver`` then rebuilds it on the
new mesh (the hold re-anchored at the new positions about the same axis, the tangent predictor
refactorised at the new last equilibrium).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .newton import Continuation, refactor


@dataclass(frozen=True)
class DeflationState:
    records: tuple                 # EquilibriumRecord, in order (the trajectory so far)
    x_last: np.ndarray             # last equilibrium (n, 3)                              [mesh]
    x_prev: np.ndarray | None      # the one before (secant predictor), None after the first [mesh]
    dvs: tuple                     # dV/V of x_prev (when there is one) and x_last
    step: float                    # the next step (of V_init)
    k: int                         # index of the last recorded step
    pending_probes: tuple          # fold-probe volumes not reached yet, ascending
    rng_state: dict                # numpy Generator bit_generator.state after the last iteration
    buckle_axis: np.ndarray        # the seeded axis of Pogorelov's buckling start
    # The Newton continuation at x_last (its predictor only when it is x_last's). Mesh-dependent
    # (the hold targets are moments over the vertices); None when dropped by with_positions, rebuilt
    # by restore_solver. Read from a checkpoint its predictor has no factorisation yet
    # (restore_solver makes it).
    continuation: Continuation | None
    hold_axis: np.ndarray | None   # the dimple hold's axis (mesh-free), None: no hold
    counters: dict                 # NewtonSolver.counters.as_dict()
    elapsed_seconds: float         # compute time of the run up to this state
    resumes: tuple = field(default=())  # earlier resumes: ({"step", "dv_over_v", "elapsed_seconds"}, ...)
    stop_reason: str | None = None      # why the deflation ended; None: it goes on
    # The rest mesh x_last lives on when the run refines (refine.AdaptiveMesh: geometry and face
    # generations) [mesh]; None: the run's own initial mesh (no refinement so far, or none asked).
    mesh: object = None
    # The refinements made so far, mesh-free ({"step", "dv_over_v", "vertices", ...} each;
    # deflate.refine_mesh).
    refinements: tuple = field(default=())

    # The continuation's entries, by the names checkpoints had before the state was one value.
    @property
    def hold(self):
        """newton.DimpleHold or None."""
        return None if self.continuation is None else self.continuation.hold

    @property
    def mu_pd(self):
        return None if self.continuation is None else self.continuation.mu_pd

    @property
    def eigvec(self):
        return None if self.continuation is None else self.continuation.eigvec

    @property
    def predictor_at(self):
        """Where the tangent predictor's factorisation was made (None: no predictor)."""
        c = self.continuation
        return None if c is None or c.predictor is None else c.predictor.at

    @property
    def dv(self) -> float:
        """dV/V of the last equilibrium."""
        return self.dvs[-1]

    def with_positions(self, x_last: np.ndarray, x_prev: np.ndarray | None,
                       continuation: Continuation | None = None) -> "DeflationState":
        """The same state on other positions (another mesh: a refinement maps the last two
        equilibria onto it). The continuation is replaced by ``continuation`` (None: dropped, so
        that ``restore_solver`` rebuilds it there); everything mesh-free is kept."""
        if x_prev is None and self.x_prev is not None:
            raise ValueError("x_prev is needed: the state has two equilibria")
        return replace(self, x_last=np.asarray(x_last, float),
                       x_prev=None if x_prev is None else np.asarray(x_prev, float), continuation=continuation)


def snapshot(solver, continuation: Continuation, rng: np.random.Generator, x_last: np.ndarray) -> dict:
    """The solver's and generator's part of a state after an iteration ending at ``x_last`` with
    ``continuation``."""
    hold = continuation.hold
    return dict(continuation=continuation.at_equilibrium(x_last), hold_axis=None if hold is None else hold.axis,
                counters=solver.counters.as_dict(), rng_state=rng.bit_generator.state)


def restore_solver(solver, rng: np.random.Generator, state: DeflationState, v_last: float) -> DeflationState:
    """Put a fresh solver and generator where ``state`` left them (a resume or a change of mesh)
    and return the state with its continuation live: counters, generator, and the tangent
    predictor refactorised at the last equilibrium (volume ``v_last``) where the interrupted run
    had made it. A dropped continuation is rebuilt: the hold re-anchored at ``x_last`` about
    ``hold_axis`` (on an unchanged mesh the same constraint: the held equilibrium satisfies it),
    the predictor factorised at ``x_last``."""
    rng.bit_generator.state = state.rng_state
    solver.counters.load(state.counters)
    x = state.x_last
    cont = state.continuation
    if cont is None:
        hold = None if state.hold_axis is None else solver.hold_at(x, np.asarray(state.hold_axis, float))
        cont = refactor(solver, Continuation(hold=hold), x, v_last)
    elif cont.predictor is not None and cont.predictor.solve is None:
        cont = refactor(solver, cont, x, v_last, at=cont.predictor.at)
    return replace(state, continuation=cont)
