"""Quasi-static deflation at imposed volume, equilibrium after equilibrium (the protocol of
Quilliet 2012, sec. 2, last paragraph).

From DeltaV/V = 0 to dv_max in steps of at most 2 % of V_init, smaller near transitions:
around the predicted first buckling, after any abrupt change (state, pressure drop), and
wherever Newton needed many iterations (> 80; the step grows again after <= 30: long steps cost
fewer iterations per unit of volume, docs/solver.md "Step control at high fvk"); a failed
equilibrium is retried from the last one with half the step. A first-order predictor along the
branch (its tangent, from the last equilibrium's factorisation; a secant where unavailable) starts each solve
(optionally the tangent step at the fraction of lowest energy: NewtonSettings.predictor_fractions). Symmetry is
broken by a seeded radial perturbation of the initial positions (uniform in
[-perturbation, perturbation] x edge length per vertex) and by the saddle escapes of
newton.py (eigenvector sign chosen by the lower energy).

The loop is ``state = advance(model, solver, state, settings, rng)`` over one value
(state.DeflationState: records, last two equilibria, step, probes, generator, continuation); each
``advance`` is one iteration: one accepted equilibrium, one halved step, or the stop. The
protocol's actions beyond continuation (buckling start, hold release, fold probes) are in
protocol.py.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..laws import FOLDS_WINDOW, folds_deflated_stats
from .material import Material
from .model import ShellModel
from .records import EquilibriumRecord
from .checkpoint import CheckpointError, DeflationCheckpoint, check_fingerprint, run_fingerprint
from .interrupt import StopRequest
from .newton import Continuation, NewtonSettings, NewtonSolver, find_equilibrium, tangent_predictor
from .mesh import folded_edge_count, hinge_angles, perturb
from .model import model_on
from .refine import RefineSettings, adaptive_mesh, deflation_marks, min_rest_edge, refine, refine_state
from .protocol import buckled_start, mirror_buckled, observe, pogorelov_cap, probe_folds, release_hold
from .state import DeflationState, restore_solver, snapshot

# Re-exported: the protocol's actions lived here before protocol.py.
__all__ = ["DeflationSettings", "DeflationState", "advance", "deflate", "initial_state", "resumed_state",
           "refine_mesh", "relax_refined", "model_of_state", "lobed_start",
           "buckled_start", "mirror_buckled", "observe", "pogorelov_cap", "probe_folds", "release_hold",
           "on_spherical_branch", "transitions"]

#: A step after which the pressure fell below this fraction of the previous one was abrupt (a snap
#: between branches): the next step is cut to a quarter. Deliberately looser than
#: BUCKLE_PRESSURE_DROP: the step control reacts to smaller snaps (e.g. a W change) too.
STEP_PRESSURE_DROP = 0.8

#: The first buckling is the first equilibrium that is not spherical or whose pressure fell below
#: this fraction of the previous one (the pressure drop of the sphere -> bowl snap, Quilliet 2012,
#: sec. 3.2); the last spherical equilibrium before it is the buckling point.
BUCKLE_PRESSURE_DROP = 0.7

#: Step control after an accepted equilibrium: the next step is the last one times STEP_CUT_ABRUPT
#: after an abrupt change (leaving the sphere, a pressure drop), STEP_SHRINK after a costly solve
#: (more than step_shrink_iterations), STEP_GROW after a cheap one (at most step_grow_iterations).
STEP_CUT_ABRUPT = 0.25
STEP_SHRINK = 0.6
STEP_GROW = 1.5

#: The first buckling is resolved by steps of at most BUCKLE_WINDOW_STEP x its predicted volume
#: (Material.buckle1_dv_theory, Quilliet 2012, sec. 3.2) while dV/V lies within BUCKLE_WINDOW
#: times it: the prediction is only good to tens of percent on a mesh.
BUCKLE_WINDOW = (0.4, 1.6)
BUCKLE_WINDOW_STEP = 0.08

#: Volumes closer than this (in dV/V) count as equal (dv_max, the fold-probe volumes).
DV_EPS = 1e-12

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DeflationSettings:
    dv_max: float = 0.8
    step_max: float = 0.02        # of V_init (paper: at most 2 %)
    step_min: float = 2.5e-4
    step_initial: float = 0.005
    # Step control after a converged equilibrium (not abrupt): x 1.5 when Newton needed at most
    # step_grow_iterations, x 0.6 above step_shrink_iterations. Bounds of solver 0.7.0 (15 and
    # 30 before): a 2 % step costs fewer Newton iterations per unit of dV/V than 1 % or 0.5 %
    # steps (fvk 86390: 103 s against 176 s and 172 s per 2 % deep in the run, 203 s against
    # 326 s per 2 % early after buckling; docs/solver.md), so a step is shrunk only when it
    # nears the 200-iteration failure cap.
    step_grow_iterations: int = 30
    step_shrink_iterations: int = 80
    perturbation: float = 0.01    # radial noise amplitude, in mean edge lengths
    seed: int = 0
    sphere_max_iter: int = 30     # Newton iterations allowed on the spherical branch
    hold_dimple: bool = True      # after buckling, fix the dimple's position (newton.py)
    tangent_predictor: bool = True  # first-order continuation (else secant)
    # Fold-branch selection (see probe_folds): at these dV/V, once polygonal, W-fold candidates
    # W + fold_probe_offsets are relaxed at the same volume and the lowest-energy stable state
    # is continued. () turns it off (strict quasi-static continuation).
    fold_probe_dv: tuple = ()
    fold_probe_offsets: tuple = (1, 2, 3)
    fold_probe_amplitude: float = 0.06   # opening-angle modulation of the candidate caps
    fold_probe_max_iter: int = 150
    fold_probe_coarse_vertices: int = 2562  # candidates relaxed there first, then carried over
    # Hold release: when a held equilibrium's hold reaction exceeds this fraction of |DeltaP|, it is
    # re-solved without the hold (at most hold_release_max_iter iterations) and, if that converges
    # to a stable state, the hold is re-anchored there. None: never (the hold stays as set at the
    # first buckling).
    hold_release: float | None = None
    hold_release_max_iter: int = 150  # a deep release at fvk 14930 needed 119
    # Buckling start (buckled_start): iterations allowed from Pogorelov's shape at the buckling
    # volume before the volume homotopy, and the homotopy's starting fractions of that deficit.
    buckle_start_max_iter: int = 80
    buckle_homotopy_fractions: tuple = (0.67, 0.8, 0.5)
    buckle_homotopy_max_iter: int = 80   # per solve along the homotopy
    newton: NewtonSettings = field(default_factory=NewtonSettings)
    # End the deflation at its first equilibrium with folded faces (folded_edges > 0): from there
    # the mesh does not resolve the shape and every deeper state descends from an unresolved one
    # (docs/solver.md "Folded faces"); the tables use a run only up to that state, so the rest of
    # a high-fvk run (about half of its hours) would be computed for nothing. Like dv_max it only
    # decides where to stop, so it is not part of a checkpoint's fingerprint.
    stop_when_folded: bool = False
    # Local refinement between equilibria (refine.RefineSettings; refine_mesh); None: the initial
    # mesh throughout. Not with fold probes (their coarse icosphere candidates assume an icosphere).
    refine: RefineSettings | None = None


def _record(model: ShellModel, k: int, dv: float, eq, event: str, wall_seconds: float) -> EquilibriumRecord:
    """The trajectory's row for the equilibrium ``eq`` at dV/V = dv."""
    mat = model.material
    et = model.energy_terms(eq.x)
    ob = observe(model, eq.x)
    theta = hinge_angles(eq.x, model.geometry.faces, model.geometry.opposite)
    return EquilibriumRecord(
        step=k, dv_over_v=dv, pressure_over_landau=-eq.lam / mat.landau_pressure, pressure=-eq.lam,
        energy_stretch=et["stretch"], energy_bend=et["bend"], energy_surface=et["surface"],
        energy_koiter=et["koiter"], energy_total=et["total"], state=ob.state, folds=ob.folds,
        folds_candidate=ob.folds_candidate, fold_snr=ob.fold_snr, rim_convexity=ob.rim_convexity,
        n_dimples=ob.n_dimples, rim_radius_over_r=ob.rim_radius_over_r, rim_angle_rad=ob.rim_angle_rad,
        folds_sd=ob.folds_sd, p_polygonal=ob.p_polygonal, ridge_width_over_r=ob.ridge_width_over_r,
        depth_over_r=ob.depth_over_r, stable=eq.stable, newton_iterations=eq.iterations,
        escapes=eq.escapes, residual=eq.residual, hold_force=eq.hold_force,
        pin_reaction=eq.pin_reaction, converged=eq.converged, wall_seconds=wall_seconds,
        hinge_angle_max_deg=float(np.degrees(theta.max())), folded_edges=folded_edge_count(theta), event=event)


def initial_state(model: ShellModel, solver: NewtonSolver, settings: DeflationSettings,
                  rng: np.random.Generator, clock) -> DeflationState:
    """The rest sphere, perturbed (module doc) and relaxed at V0: step 0. ``clock()``: compute
    seconds so far. Stopped ("initial state did not converge", no records) if Newton fails."""
    h = model.geometry.mean_edge_length
    x = perturb(model.geometry.x0, settings.perturbation * h, rng)
    eq, cont = find_equilibrium(solver, x, model.volume0, Continuation(), rng)
    records = () if not eq.converged else (_record(model, 0, 0.0, eq, "", clock()),)
    axis = rng.standard_normal(3)
    return DeflationState(
        records=records, x_last=eq.x, x_prev=None, dvs=(0.0,), step=settings.step_initial, k=0,
        pending_probes=tuple(sorted(settings.fold_probe_dv)), buckle_axis=axis / np.linalg.norm(axis),
        elapsed_seconds=clock(), stop_reason=None if eq.converged else "initial state did not converge",
        **snapshot(solver, cont, rng, eq.x))


def resumed_state(model: ShellModel, solver: NewtonSolver, checkpoint: DeflationCheckpoint,
                  fingerprint: dict, settings: DeflationSettings, rng: np.random.Generator, clock) -> DeflationState:
    """A checkpoint's state, restored into ``solver`` and ``rng``, its resume recorded
    (CheckpointError if the checkpoint belongs to another run or lies beyond dv_max). Its
    continuation is made live (the predictor refactorised, which counts as work; a dropped
    continuation rebuilt)."""
    check_fingerprint(checkpoint, fingerprint)
    state = checkpoint.state
    if state.dv > settings.dv_max + DV_EPS:
        raise CheckpointError(f"checkpoint is at dV/V {state.dv:.4f}, beyond dv_max {settings.dv_max}")
    state = restore_solver(solver, rng, state, model.volume0 * (1.0 - state.dv))
    log.info("resuming at step %d, dV/V %.4f (%d equilibria recorded)", state.k, state.dv, len(state.records))
    resume = dict(step=state.k, dv_over_v=state.dv, elapsed_seconds=state.elapsed_seconds)
    return replace(state, resumes=tuple(state.resumes) + (resume,),
                   **snapshot(solver, state.continuation, rng, state.x_last), elapsed_seconds=clock())


def _stop_reason(state: DeflationState, settings: DeflationSettings) -> str | None:
    """Why the deflation ends before its next step (None: it goes on). Checked before each step,
    so that a resumed run stops where the uninterrupted one did."""
    if state.dv >= settings.dv_max - DV_EPS:
        return "reached dv_max"
    folded = state.records[-1].folded_edges
    if settings.stop_when_folded and folded > 0:
        return (f"faces folded at dV/V = {state.dv:.4f} ({folded} edges past 90 deg): "
                "the mesh no longer resolves the shape")
    return None


def _choose_step(state: DeflationState, settings: DeflationSettings, buckle_dv: float) -> float:
    """The step to try: the state's, capped by step_max and, near the predicted first buckling
    ``buckle_dv``, by the buckling window's step."""
    limit = settings.step_max
    lo, hi = BUCKLE_WINDOW
    if lo * buckle_dv < state.dv < hi * buckle_dv:
        limit = min(limit, BUCKLE_WINDOW_STEP * buckle_dv)  # resolve the first buckling
    return min(state.step, limit)


def _predict(solver: NewtonSolver, state: DeflationState, cont: Continuation, dv_new: float, v_t: float,
             settings: DeflationSettings) -> np.ndarray:
    """Start of the next solve, on the constraints of ``cont``: the branch tangent from the last
    equilibrium's factorisation (newton.py); else a secant through the last two equilibria of
    the same state; else the last one."""
    x_last = state.x_last
    x_pred = tangent_predictor(solver, cont, x_last, v_t) if settings.tangent_predictor else None
    fractions = settings.newton.predictor_fractions
    if x_pred is not None and tuple(fractions) != (1.0,):
        return _lowest_along(solver, x_last, x_pred - x_last, v_t, cont, fractions)
    if x_pred is None:
        if state.x_prev is not None and state.records[-1].state == state.records[-2].state:
            ratio = (dv_new - state.dvs[-1]) / (state.dvs[-1] - state.dvs[-2])
            x_pred = x_last + ratio * (x_last - state.x_prev)
        else:
            x_pred = x_last
    return solver.project(x_pred, v_t, cont.hold)


def _lowest_along(solver: NewtonSolver, x: np.ndarray, d: np.ndarray, v_t: float, cont: Continuation,
                  fractions: tuple) -> np.ndarray:
    """Of x + f d (f in ``fractions``), each projected onto the constraints at v_t, the one of
    lowest energy. Where the branch has soft modes the linear tangent d overshoots them
    (NewtonSettings.predictor_fractions)."""
    starts = [solver.project(x + f * d, v_t, cont.hold) for f in fractions]
    return min(starts, key=solver.model.energy)


def _solve(model: ShellModel, solver: NewtonSolver, state: DeflationState, dv_new: float,
           settings: DeflationSettings, rng: np.random.Generator):
    """The equilibrium at dV/V = dv_new (maybe unconverged), its event note and the continuation.
    On the spherical branch the dimple hold is off and Newton stops at a saddle; a lost branch is
    handed to ``_lost_sphere``."""
    v_t = model.volume0 * (1.0 - dv_new)
    spherical = on_spherical_branch(state.records)
    cont = state.continuation.with_hold(None) if spherical else state.continuation
    eq, cont = find_equilibrium(solver, _predict(solver, state, cont, dv_new, v_t, settings), v_t, cont, rng,
                                max_iter=settings.sphere_max_iter if spherical else None, stop_on_saddle=spherical)
    if spherical and not (eq.converged and eq.stable is not False):
        return _lost_sphere(model, solver, state, eq, cont, dv_new, settings, rng)
    return eq, "", cont


def _lost_sphere(model: ShellModel, solver: NewtonSolver, state: DeflationState, eq, cont: Continuation,
                 dv_new: float, settings: DeflationSettings, rng: np.random.Generator):
    """The spherical branch is lost (unstable or gone): start from Pogorelov's mirror-buckled
    shape of the same volume, an isometry of the rest sphere except on its rim (Quilliet 2012,
    sec. 3.2), about the seeded buckling axis (protocol.buckled_start). Keeps the failed
    spherical attempt ``eq`` (and its continuation ``cont``) when that finds nothing."""
    eq_b, event, cont_b = buckled_start(model, solver, model.volume0 * (1.0 - dv_new), state.buckle_axis,
                                        settings, rng, cont)
    if eq_b is None:
        return eq, "", cont_b
    if event:
        log.info("buckling start at dV/V %.4f: %s", dv_new, event)
    return eq_b, event, cont_b


def _protocol_actions(model: ShellModel, solver: NewtonSolver, state: DeflationState, eq, event: str,
                      cont: Continuation, dv_new: float, settings: DeflationSettings, rng: np.random.Generator):
    """After a converged off-sphere equilibrium: the hold release (when its reaction is large) and
    the fold probes due at this volume (protocol.py). Returns (equilibrium, event, continuation,
    pending probes)."""
    probes = state.pending_probes
    if on_spherical_branch(state.records):
        return eq, event, cont, probes
    v_t = model.volume0 * (1.0 - dv_new)
    if (settings.hold_release is not None and cont.hold is not None
            and eq.hold_force > settings.hold_release * abs(eq.lam) / model.material.landau_pressure):
        eq, event, cont = release_hold(model, solver, eq, v_t, settings, rng, cont)
    if probes and dv_new >= probes[0] - DV_EPS:
        ob = observe(model, eq.x)
        if ob.state == "polygonal":
            probes = tuple(p for p in probes if dv_new < p - DV_EPS)
            eq, event, cont = probe_folds(model, solver, eq, ob, v_t, settings, rng, cont)
    return eq, event, cont, probes


def _next_step(step: float, eq, records: tuple, settings: DeflationSettings) -> float:
    """Step control after the accepted equilibrium ``eq`` (the last of ``records``; module doc)."""
    # Abrupt: leaving the sphere or a pressure drop (axisymmetric <-> polygonal is gradual).
    abrupt = (on_spherical_branch(records[:-1]) and not on_spherical_branch(records)) or \
        records[-1].pressure_over_landau < STEP_PRESSURE_DROP * records[-2].pressure_over_landau
    if abrupt:
        return max(settings.step_min, STEP_CUT_ABRUPT * step)
    if eq.iterations > settings.step_shrink_iterations:
        return max(settings.step_min, STEP_SHRINK * step)
    if eq.iterations <= settings.step_grow_iterations:
        return min(settings.step_max, STEP_GROW * step)
    return step


def _failed(state: DeflationState, eq, step: float, dv_new: float, settings: DeflationSettings) -> dict:
    """A failed attempt: the step halved (retried from the same equilibrium), or the stop when
    that would go below step_min. Returns the state's changed fields."""
    if step / 2 < settings.step_min:
        stop = f"no equilibrium found beyond dV/V = {state.dv:.4f} (step {step:.2e})"
        log.warning(stop)
        return dict(step=step, stop_reason=stop)
    log.info("no convergence at dV/V = %.4f (residual %.2e after %d iterations, %d escapes): "
             "halving the step to %.2e", dv_new, eq.residual, eq.iterations, eq.escapes, step / 2)
    return dict(step=step / 2)


def _accepted(model: ShellModel, state: DeflationState, eq, event: str, step: float, dv_new: float,
              settings: DeflationSettings, clock) -> dict:
    """An accepted equilibrium: recorded as step k + 1, the last two positions shifted, the step
    controlled. Returns the state's changed fields."""
    k = state.k + 1
    records = state.records + (_record(model, k, dv_new, eq, event, clock()),)
    return dict(records=records, x_last=eq.x, x_prev=state.x_last, dvs=(state.dv, dv_new), k=k,
                step=_next_step(step, eq, records, settings))


def advance(model: ShellModel, solver: NewtonSolver, state: DeflationState, settings: DeflationSettings,
            rng: np.random.Generator, *, clock=None) -> DeflationState:
    """One iteration of the deflation: the next state after one accepted equilibrium, one halved
    step after a failed attempt, or the stop (``stop_reason`` set). ``state``'s continuation must
    be live and ``rng`` where ``state`` left it (the loop's, or state.restore_solver's); the
    returned state carries the new continuation, counters and generator state. ``clock()``:
    compute seconds of the run so far (default: the state's plus the time in this call)."""
    if clock is None:
        t0 = time.perf_counter()
        clock = lambda: state.elapsed_seconds + time.perf_counter() - t0  # noqa: E731
    reason = _stop_reason(state, settings)
    if reason is not None:
        log.info(reason)
        return replace(state, stop_reason=reason)
    if state.continuation is None:
        raise ValueError("the state's Newton continuation was dropped (with_positions): "
                         "state = restore_solver(solver, rng, state, v_last) first")
    step = _choose_step(state, settings, model.material.buckle1_dv_theory)
    dv_new = min(settings.dv_max, state.dv + step)
    eq, event, cont = _solve(model, solver, state, dv_new, settings, rng)
    if not eq.converged:
        changes = _failed(state, eq, step, dv_new, settings)
    else:
        eq, event, cont, probes = _protocol_actions(model, solver, state, eq, event, cont, dv_new, settings, rng)
        changes = dict(_accepted(model, state, eq, event, step, dv_new, settings, clock), pending_probes=probes)
    x_last = changes.get("x_last", state.x_last)
    return replace(state, **changes, **snapshot(solver, cont, rng, x_last), elapsed_seconds=clock())


def model_of_state(model: ShellModel, state: DeflationState) -> ShellModel:
    """The model a state's positions live on: ``model`` (the run's initial one) unless the state
    carries a refined mesh, which must then refine the initial mesh (its first vertices the
    initial rest vertices: refine.Refinement keeps them first); CheckpointError otherwise."""
    if state.mesh is None:
        return model
    g0, g = model.geometry, state.mesh.geometry
    n0 = g0.n_vertices
    if g.n_vertices < n0 or not np.array_equal(g.x0[:n0], g0.x0):
        raise CheckpointError(f"the state's {g.n_vertices}-vertex mesh does not refine this run's "
                              f"{n0}-vertex mesh")
    if len(state.x_last) != g.n_vertices:
        raise CheckpointError(f"the state has {len(state.x_last)} positions for a {g.n_vertices}-vertex mesh")
    return model_on(model.material, g, model.bending_form)


def lobed_start(model: ShellModel, axis: np.ndarray, folds: int, amplitude: float, v_target: float) -> np.ndarray:
    """A start with ``folds`` = W folds at volume ``v_target`` (issue 23's W = 3..10 states at one
    volume): the rest sphere with Pogorelov's mirrored cap of that volume deficit about ``axis``,
    its opening angle modulated as theta0 (1 + amplitude cos(W phi)) (protocol.pogorelov_cap,
    spin 0), projected onto ``v_target`` exactly (the lobes make the cap's volume approximate)."""
    x = pogorelov_cap(model.geometry.x0, np.asarray(axis, float), model.volume0 - v_target, folds, amplitude)
    return model.project_volume(x, v_target)


def relax_refined(model: ShellModel, solver: NewtonSolver, state: DeflationState, step, settings: DeflationSettings,
                  rng: np.random.Generator, budget=None):
    """The state's last equilibrium carried over one refinement ``step`` (refine.Refinement of
    ``state.mesh``, or of the initial mesh's labelled copy) and relaxed there at the same dV/V of
    the fine mesh's own rest volume: the fine model, a fresh NewtonSolver (``solver``'s stop check
    and work counters continued), the positions mapped (refine.refine_state; Hermite-lifted when
    settings.refine.lift) and projected onto that volume, the state restored
    (state.restore_solver: hold re-anchored about ``hold_axis``, generator), then Newton.
    ``budget`` (budget.WallBudget, None: none): Newton stops when it passes, raising
    budget.WallBudgetReached with the iterate and its constraints, from which budget.continue_from
    goes on (the resolved-W study's resumable levels).
    Returns (fine model, fine solver, mapped state, equilibrium, continuation)."""
    from .budget import BudgetedSolver

    lift = settings.refine.lift if settings.refine is not None else True
    fine = model_on(model.material, step.fine.geometry, model.bending_form)
    if budget is None:
        fine_solver = NewtonSolver(fine, settings.newton, stop_check=solver.stop_check)
    else:
        fine_solver = BudgetedSolver(fine, settings.newton, stop_check=solver.stop_check, budget=budget)
    v_t = fine.volume0 * (1.0 - state.dv)
    mapped = refine_state(state, step, lift=lift)
    mapped = mapped.with_positions(fine.project_volume(mapped.x_last, v_t), mapped.x_prev)
    mapped = restore_solver(fine_solver, rng, replace(mapped, counters=solver.counters.as_dict()), v_t)
    eq, cont = find_equilibrium(fine_solver, mapped.x_last, v_t, mapped.continuation, rng)
    return fine, fine_solver, mapped, eq, cont


def refine_mesh(model: ShellModel, solver: NewtonSolver, state: DeflationState, settings: DeflationSettings,
                rng: np.random.Generator, clock):
    """Local refinement after an accepted equilibrium (settings.refine; docs/refinement.md
    "Refinement during a deflation"): the faces marked at ``state.x_last`` (refine.deflation_marks)
    refined, the last two equilibria mapped onto the fine mesh (refine.refine_state), the fine
    model and a fresh NewtonSolver built, the state restored there (state.restore_solver: the
    hold re-anchored about the same axis) and its last equilibrium re-solved at the same dV/V of
    the fine mesh's own rest volume (V_0 of a refined sphere is larger). The re-solved
    equilibrium is recorded as step k + 1 at the same dV/V, event "refined ...". Returns
    (model, solver, state): the same ones when nothing is refined (no marks, on the spherical
    branch, within ``interval_dv`` of the last refinement, or after the vertex cap or a failed
    re-solve, both recorded in ``state.refinements``)."""
    rs = settings.refine
    if rs is None or on_spherical_branch(state.records) or state.stop_reason is not None:
        return model, solver, state
    done = state.refinements
    if any(r.get("outcome") != "refined" for r in done):
        return model, solver, state  # the cap was reached, or a re-solve failed: no more
    if done and state.dv < done[-1]["dv_over_v"] + rs.interval_dv - DV_EPS:
        return model, solver, state
    mesh = state.mesh if state.mesh is not None else adaptive_mesh(model.geometry)
    ob = observe(model, state.x_last)
    masks = deflation_marks(mesh, state.x_last, rs, ob)
    marked = np.logical_or.reduce(list(masks.values()))
    if not marked.any():
        return model, solver, state
    t0 = clock()
    step = refine(mesh, marked)
    info = dict(step=state.k, dv_over_v=state.dv, vertices_before=mesh.n_vertices, vertices=step.fine.n_vertices,
                faces=len(step.fine.geometry.faces), marked={k: int(v.sum()) for k, v in masks.items()},
                max_generation=int(step.fine.generation.max()))
    if step.fine.n_vertices > rs.max_vertices:
        log.info("refinement at dV/V %.4f not made: %d vertices > max_vertices %d", state.dv,
                 step.fine.n_vertices, rs.max_vertices)
        return model, solver, replace(state, refinements=done + (dict(info, outcome="vertex cap"),))
    fine, fine_solver, mapped, eq, cont = relax_refined(model, solver, state, step, settings, rng)
    info.update(newton_iterations=eq.iterations, seconds=clock() - t0, min_edge_over_r=min_rest_edge(fine.geometry))
    if not eq.converged:
        log.warning("refinement at dV/V %.4f: no equilibrium on the %d-vertex mesh (residual %.2e); "
                    "kept the %d-vertex mesh", state.dv, fine.geometry.n_vertices, eq.residual, mesh.n_vertices)
        rng.bit_generator.state = state.rng_state  # the coarse run goes on as if nothing was tried
        return model, solver, replace(state, refinements=done + (dict(info, outcome="re-solve failed"),))
    k = state.k + 1
    event = (f"refined {mesh.n_vertices} -> {fine.geometry.n_vertices} vertices "
             f"({', '.join(f'{r} {n}' for r, n in info['marked'].items())} faces marked)")
    log.info("%s at dV/V %.4f: re-solved in %d iterations", event, state.dv, eq.iterations)
    info = dict(info, outcome="refined")
    new = replace(mapped, records=state.records + (_record(fine, k, state.dv, eq, event, clock()),), x_last=eq.x,
                  k=k, refinements=done + (info,), **snapshot(fine_solver, cont, rng, eq.x), elapsed_seconds=clock())
    return fine, fine_solver, new


def deflate(model: ShellModel, settings: DeflationSettings = DeflationSettings(), *,
            on_equilibrium=None, t_start=None, on_checkpoint=None, resume: DeflationCheckpoint | None = None,
            stop: StopRequest | None = None, on_mesh=None):
    """Run the deflation: ``state = advance(...)`` from the rest sphere (or ``resume``) until the
    state says why it stopped. ``on_equilibrium(record, x)`` is called after every equilibrium
    (for incremental writing and progress); ``on_checkpoint(checkpoint)`` after it and after a
    halved step, with the state and the run's fingerprint (checkpoint.py; the caller decides what
    to save). ``resume``: continue from such a checkpoint instead of starting at the rest sphere
    (CheckpointError if it was written for another run). ``stop``: a StopRequest (interrupt.py)
    checked at the start of every Newton iteration and between a shift search's factorisations,
    which then raise KeyboardInterrupt.

    With ``settings.refine`` the run starts on the initial mesh's labelled copy
    (refine.adaptive_mesh: the same triangles, rotated; the fingerprint is that mesh's) and
    refines between equilibria (``refine_mesh``); ``on_mesh(mesh, state)`` is then called after
    each refinement (mesh: the refine.AdaptiveMesh the run goes on with) before ``on_equilibrium``
    reports the re-solved equilibrium, and once at the start of a run resumed on a refined mesh.
    Returns (records, stop_reason, solver); ``solver.model`` is the model the run ended on."""
    if settings.refine is not None and settings.fold_probe_dv:
        raise ValueError("fold probes and refinement cannot be combined (the probes' candidates are relaxed "
                         "on a coarser icosphere and carried over by mesh.prolong, which needs icospheres)")
    if t_start is None:
        t_start = time.perf_counter() - (resume.elapsed_seconds if resume is not None else 0.0)
    clock = lambda: time.perf_counter() - t_start  # noqa: E731
    rng = np.random.default_rng(settings.seed)
    if settings.refine is not None:
        model = model_on(model.material, adaptive_mesh(model.geometry).geometry, model.bending_form)
    fingerprint = run_fingerprint(model, settings) if (on_checkpoint is not None or resume is not None) else None
    stop_check = stop.check if stop is not None else None
    if resume is None:
        solver = NewtonSolver(model, settings.newton, stop_check=stop_check)
        state = initial_state(model, solver, settings, rng, clock)
        if state.stop_reason is not None:
            return [], state.stop_reason, solver
        if on_equilibrium is not None:
            on_equilibrium(state.records[-1], state.x_last)
    else:
        check_fingerprint(resume, fingerprint)
        model = model_of_state(model, resume.state)
        solver = NewtonSolver(model, settings.newton, stop_check=stop_check)
        state = resumed_state(model, solver, resume, fingerprint, settings, rng, clock)
        if on_mesh is not None and state.mesh is not None:
            on_mesh(state.mesh, state)
    while True:
        if on_checkpoint is not None:
            on_checkpoint(DeflationCheckpoint(fingerprint=fingerprint, state=state))
        new = advance(model, solver, state, settings, rng, clock=clock)
        if new.stop_reason is not None:
            return list(new.records), new.stop_reason, solver
        accepted = len(new.records) > len(state.records)
        if on_equilibrium is not None and accepted:
            on_equilibrium(new.records[-1], new.x_last)
        state = new
        if settings.refine is not None and accepted:
            n = len(state.records)
            model, solver, state = refine_mesh(model, solver, state, settings, rng, clock)
            if len(state.records) > n:
                if on_mesh is not None:
                    on_mesh(state.mesh, state)
                if on_equilibrium is not None:
                    on_equilibrium(state.records[-1], state.x_last)


def on_spherical_branch(records) -> bool:
    """True until the first non-spherical equilibrium. Once buckled, a later state observed as
    ``spherical`` is a failed observation (deep depressions past dV/V ~0.7, whose rim nears the
    equator, defeat observe.py's outer-sphere fit), not a return to the sphere: it must not restart
    the spherical-branch logic (measured: at gamma = 4630 that restart from Pogorelov's shape at
    dV/V 0.736 failed five times and ended the run)."""
    return bool(records) and all(r.state == "spherical" for r in records)


def transitions(records, material: Material) -> dict:
    """First/second buckling, W_deflated and the post-buckling pressure minimum (Quilliet 2012,
    secs. 3-5)."""
    dv = np.array([r.dv_over_v for r in records])
    p = np.array([r.pressure_over_landau for r in records])
    st = [r.state for r in records]
    out = dict(buckle1_dv_over_v=None, buckle1_dv_upper=None, buckle1_pressure_over_landau=None,
               buckle2_dv_over_v=None, folds_deflated=None, folds_deflated_sd=None,
               pressure_min_over_landau=None, direct_to_polygonal=None, multi_dimple_steps=0)
    i1 = next((i for i in range(1, len(records)) if st[i] != "spherical" or p[i] < BUCKLE_PRESSURE_DROP * p[i - 1]), None)
    if i1 is not None:
        out["buckle1_dv_over_v"] = float(dv[i1 - 1])  # last spherical equilibrium (pressure maximum)
        out["buckle1_dv_upper"] = float(dv[i1])
        out["buckle1_pressure_over_landau"] = float(p[i1 - 1])
        out["pressure_min_over_landau"] = float(p[i1:].min())
        after = st[i1:]
        out["direct_to_polygonal"] = after[0] == "polygonal"
        i2 = next((i for i in range(i1, len(records)) if st[i] == "polygonal"), None)
        if i2 is not None and not out["direct_to_polygonal"]:
            out["buckle2_dv_over_v"] = float(dv[i2])
        out["multi_dimple_steps"] = int(sum(s == "multi" for s in after))
    lo, hi = FOLDS_WINDOW
    sel = [r.folds for r in records if lo <= r.dv_over_v <= hi and r.state == "polygonal"]
    if sel:
        mean, sd = folds_deflated_stats(sel)
        out["folds_deflated"] = mean
        out["folds_deflated_sd"] = sd if np.isfinite(sd) else None
    return out
