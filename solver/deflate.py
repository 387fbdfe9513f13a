"""Quasi-static deflation at imposed volume, equilibrium after equilibrium (the protocol of
Quilliet 2012, sec. 2, last paragraph).

From DeltaV/V = 0 to dv_max in steps of at most 2 % of V_init, smaller near transitions:
around the predicted first buckling, after any abrupt change (state, pressure drop), and
wherever Newton needed many iterations (> 80; the step grows again after <= 30: long steps cost
fewer iterations per unit of volume, docs/solver.md "Step control at high fvk"); a failed
equilibrium is retried from the last one with half the step. A first-order predictor along the
branch (its tangent, from the last equilibrium's factorisation; a secant where unavailable) starts each solve. Symmetry is
broken by a seeded radial perturbation of the initial positions (uniform in
[-perturbation, perturbation] x edge length per vertex) and by the saddle escapes of
newton.py (eigenvector sign chosen by the lower energy).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..laws import FOLDS_WINDOW, folds_deflated_stats
from .material import Material
from .model import ShellModel
from .records import EquilibriumRecord
from .checkpoint import CheckpointError, DeflationCheckpoint, check_fingerprint, run_fingerprint
from .interrupt import StopRequest
from .newton import NewtonSettings, NewtonSolver
from .observe import observe_shape
from .energy import bending
from .mesh import axis_frame, folded_edge_count, hinge_angles, perturb

#: A step after which the pressure fell below this fraction of the previous one was abrupt (a snap
#: between branches): the next step is cut to a quarter. Deliberately looser than
#: BUCKLE_PRESSURE_DROP: the step control reacts to smaller snaps (e.g. a W change) too.
STEP_PRESSURE_DROP = 0.8

#: The first buckling is the first equilibrium that is not spherical or whose pressure fell below
#: this fraction of the previous one (the pressure drop of the sphere -> bowl snap, Quilliet 2012,
#: sec. 3.2); the last spherical equilibrium before it is the buckling point.
BUCKLE_PRESSURE_DROP = 0.7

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


def observe(model: ShellModel, x: np.ndarray):
    g = model.geometry
    c = bending.mean_curvature(x, g.stencil, g.faces)
    return observe_shape(x, g.faces, g.edges, d_over_r=model.material.d_over_r, face_curvature=c, x_rest=g.x0)


def pogorelov_cap(x0: np.ndarray, axis: np.ndarray, deficit: float, lobes: int = 0,
                  amplitude: float = 0.0, spin: float = 0.0, rim_width: float = 0.0) -> np.ndarray:
    """Unit rest sphere with the cap beyond the plane x.a = 1 - h mirrored through it (Pogorelov):
    the mirrored cap removes 2 pi h^2 (3 - h) / 3 of volume, h chosen to remove ``deficit``. With
    ``lobes`` = m > 0 the cap's opening angle is modulated, theta0 (1 + amplitude cos(m (phi - spin))),
    cos(theta0) = 1 - h: a depression with m folds (the volume is then only approximate).

    ``rim_width`` w > 0 rounds the mirror's crease: the inward displacement 2 max(z - p, 0) becomes
    2 w log(1 + exp((z - p) / w)) (a softplus, the same far from the rim), so that the start's rim
    has a curvature radius ~w instead of one mesh edge (volume then approximate too)."""
    from scipy.optimize import brentq

    h = brentq(lambda h: 2 * np.pi * h**2 * (3 - h) / 3 - deficit, 0.0, 1.0)
    z = x0 @ axis
    if lobes:
        _, e1, e2 = axis_frame(axis)
        theta0 = float(np.arccos(1.0 - h))
        plane = np.cos(theta0 * (1.0 + amplitude * np.cos(lobes * (np.arctan2(x0 @ e2, x0 @ e1) - spin))))
    else:
        plane = 1.0 - h
    if rim_width > 0:
        over = rim_width * np.logaddexp(0.0, (z - plane) / rim_width)
    else:
        over = np.clip(z - plane, 0.0, None)
    return x0 - 2.0 * over[:, None] * axis[None, :]


def mirror_buckled(model: ShellModel, v_target: float, axis: np.ndarray) -> np.ndarray:
    """Pogorelov's mirror-buckled rest sphere of volume ``v_target`` (``pogorelov_cap``), its rim
    rounded over half the elastic length, w = 0.5 R gamma^(-1/4).

    Why rounded: the sharp crease is one edge wide, so its bending forces grow with refinement.
    Measured (10,242 vertices, buckling start relaxed at fixed volume, dimple held): gamma 800,
    nu 0 at dV/V 0.19, sharp: no equilibrium in 80 iterations (residual 66, the mesh tangles; the
    sweep's run stalled > 15 min there), rounded: 11 iterations; gamma 9330, nu 0.5 at 0.03: 11
    (sharp) vs 15 (rounded) iterations, the same equilibrium (E 10.4442, P 0.2404 P_L); gamma 1436,
    nu 0: 15 vs 13; gamma 4666, nu -0.8 at 0.15: 16 vs 23. Both fail at gamma 800, nu -0.5 and -0.8
    at dV/V 0.30 and 0.36 (``buckled_start`` then continues; the nu -0.8 run itself buckled
    earlier, at 0.34, directly in 25 iterations; docs/solver.md)."""
    ell = model.material.fvk ** -0.25
    return pogorelov_cap(model.geometry.x0, axis, model.volume0 - v_target, rim_width=0.5 * ell)


def deflate(model: ShellModel, settings: DeflationSettings = DeflationSettings(), *,
            on_equilibrium=None, t_start=None, on_checkpoint=None, resume: DeflationCheckpoint | None = None,
            stop: StopRequest | None = None):
    """Run the deflation. ``on_equilibrium(record, x)`` is called after every equilibrium
    (for incremental writing and progress); ``on_checkpoint(checkpoint)`` after it with the
    loop's whole state (checkpoint.py; the caller decides what to save). ``resume``: continue
    from such a checkpoint instead of starting at the rest sphere (CheckpointError if it was
    written for another run). ``stop``: a StopRequest (interrupt.py) checked at the start of every
    Newton iteration and between a shift search's factorisations, which then raise KeyboardInterrupt. Returns (records, stop_reason, solver)."""
    if t_start is None:
        t_start = time.perf_counter() - (resume.elapsed_seconds if resume is not None else 0.0)
    mat: Material = model.material
    rng = np.random.default_rng(settings.seed)
    solver = NewtonSolver(model, settings.newton, stop_check=stop.check if stop is not None else None)
    V0 = model.volume0
    fingerprint = run_fingerprint(model, settings) if (on_checkpoint is not None or resume is not None) else None
    resumes = ()

    def record(step, dv, eq, event=""):
        et = model.energy_terms(eq.x)
        ob = observe(model, eq.x)
        theta = hinge_angles(eq.x, model.geometry.faces, model.geometry.opposite)
        rec = EquilibriumRecord(
            step=step, dv_over_v=dv, pressure_over_landau=-eq.lam / mat.landau_pressure, pressure=-eq.lam,
            energy_stretch=et["stretch"], energy_bend=et["bend"], energy_surface=et["surface"],
            energy_koiter=et["koiter"], energy_total=et["total"], state=ob.state, folds=ob.folds,
            folds_candidate=ob.folds_candidate, fold_snr=ob.fold_snr, rim_convexity=ob.rim_convexity,
            n_dimples=ob.n_dimples, rim_radius_over_r=ob.rim_radius_over_r, rim_angle_rad=ob.rim_angle_rad,
            depth_over_r=ob.depth_over_r, stable=eq.stable, newton_iterations=eq.iterations,
            escapes=eq.escapes, residual=eq.residual, hold_force=eq.hold_force,
            pin_reaction=eq.pin_reaction, converged=eq.converged,
            wall_seconds=time.perf_counter() - t_start, hinge_angle_max_deg=float(np.degrees(theta.max())),
            folded_edges=folded_edge_count(theta), event=event)
        records.append(rec)
        if on_equilibrium is not None:
            on_equilibrium(rec, eq.x)
        return rec

    def checkpoint():
        if on_checkpoint is None:
            return
        on_checkpoint(DeflationCheckpoint(
            fingerprint=fingerprint, records=tuple(records), x_last=xs[-1], x_prev=xs[-2] if len(xs) > 1 else None,
            dvs=tuple(dvs), step=step, k=k, pending_probes=tuple(pending_probes),
            rng_state=rng.bit_generator.state, buckle_axis=buckle_axis, counters=solver.counters(),
            elapsed_seconds=time.perf_counter() - t_start, resumes=resumes, **solver.continuation_state(xs[-1])))

    if resume is None:
        h = model.geometry.mean_edge_length
        x = perturb(model.geometry.x0, settings.perturbation * h, rng)
        eq = solver.solve(x, V0, rng)
        if not eq.converged:
            return [], "initial state did not converge", solver
        records = []
        xs = [eq.x]
        dvs = [0.0]
        record(0, 0.0, eq)
        buckle_axis = rng.standard_normal(3)
        buckle_axis /= np.linalg.norm(buckle_axis)
        step = settings.step_initial
        k = 0
        pending_probes = sorted(settings.fold_probe_dv)
    else:
        check_fingerprint(resume, fingerprint)
        if resume.dvs[-1] > settings.dv_max + 1e-12:
            raise CheckpointError(f"checkpoint is at dV/V {resume.dvs[-1]:.4f}, beyond dv_max {settings.dv_max}")
        records = list(resume.records)
        xs = [resume.x_last] if resume.x_prev is None else [resume.x_prev, resume.x_last]
        dvs = list(resume.dvs)
        step, k = resume.step, resume.k
        pending_probes = list(resume.pending_probes)
        buckle_axis = np.asarray(resume.buckle_axis, float)
        rng.bit_generator.state = resume.rng_state
        solver.restore_counters(resume.counters)
        solver.restore_continuation_state(xs[-1], V0 * (1.0 - dvs[-1]), hold=resume.hold, mu_pd=resume.mu_pd,
                                          eigvec=resume.eigvec, predictor_at=resume.predictor_at)
        resumes = tuple(resume.resumes) + (dict(step=k, dv_over_v=dvs[-1], elapsed_seconds=resume.elapsed_seconds),)
        log.info("resuming at step %d, dV/V %.4f (%d equilibria recorded)", k, dvs[-1], len(records))
    checkpoint()
    b1 = mat.buckle1_dv_theory
    stop = "reached dv_max"
    while dvs[-1] < settings.dv_max - 1e-12:
        if settings.stop_when_folded and records[-1].folded_edges > 0:
            # Checked here, before the next step, so that a resumed run stops there too.
            stop = (f"faces folded at dV/V = {dvs[-1]:.4f} ({records[-1].folded_edges} edges past 90 deg): "
                    "the mesh no longer resolves the shape")
            log.info(stop)
            break
        dv_prev = dvs[-1]
        limit = settings.step_max
        if 0.4 * b1 < dv_prev < 1.6 * b1:
            limit = min(limit, 0.08 * b1)  # resolve the first buckling
        step = min(step, limit)
        dv_new = min(settings.dv_max, dv_prev + step)
        x_last = xs[-1]
        v_t = V0 * (1.0 - dv_new)
        spherical = on_spherical_branch(records)
        event_b = ""
        if spherical:
            solver.release_dimple()
        # Predictor: the branch tangent from the last equilibrium's factorisation (newton.py);
        # else a secant through the last two equilibria of the same state; else the last one.
        x_pred = solver.tangent_predictor(x_last, v_t) if settings.tangent_predictor else None
        if x_pred is None:
            if len(xs) >= 2 and records[-1].state == records[-2].state:
                ratio = (dv_new - dv_prev) / (dvs[-1] - dvs[-2])
                x_pred = x_last + ratio * (x_last - xs[-2])
            else:
                x_pred = x_last
        x_pred = solver.project(x_pred, v_t)
        eq = solver.solve(x_pred, v_t, rng, max_iter=settings.sphere_max_iter if spherical else None,
                          stop_on_saddle=spherical)
        if spherical and not (eq.converged and eq.stable is not False):
            # The spherical branch is lost (unstable or gone): start from Pogorelov's
            # mirror-buckled shape of the same volume, an isometry of the rest sphere except
            # on its rim, with its axis drawn from the seeded generator.
            eq_b, event_b = buckled_start(model, solver, v_t, buckle_axis, settings, rng)
            if eq_b is not None:
                eq = eq_b
                if event_b:
                    log.info("buckling start at dV/V %.4f: %s", dv_new, event_b)
        if not eq.converged:
            if step / 2 < settings.step_min:
                stop = f"no equilibrium found beyond dV/V = {dv_prev:.4f} (step {step:.2e})"
                log.warning(stop)
                break
            step /= 2
            log.info("no convergence at dV/V = %.4f (residual %.2e after %d iterations, %d escapes): "
                     "halving the step to %.2e", dv_new, eq.residual, eq.iterations, eq.escapes, step)
            checkpoint()  # with the halved step: a resume does not repeat the failed attempt
            continue
        event = event_b
        if (settings.hold_release is not None and solver.hold is not None and not spherical
                and eq.hold_force > settings.hold_release * abs(eq.lam) / mat.landau_pressure):
            eq, event = release_hold(model, solver, eq, v_t, settings, rng)
        if pending_probes and dv_new >= pending_probes[0] - 1e-12 and not spherical:
            ob = observe(model, eq.x)
            if ob.state == "polygonal":
                while pending_probes and dv_new >= pending_probes[0] - 1e-12:
                    pending_probes.pop(0)
                eq, event = probe_folds(model, solver, eq, ob, v_t, settings, rng)
        k += 1
        prev = records[-1]
        rec = record(k, dv_new, eq, event)
        xs = [xs[-1], eq.x]
        dvs = [dvs[-1], dv_new]
        # Abrupt: leaving the sphere or a pressure drop (axisymmetric <-> polygonal is gradual).
        abrupt = (on_spherical_branch(records[:-1]) and not on_spherical_branch(records)) or \
            rec.pressure_over_landau < STEP_PRESSURE_DROP * prev.pressure_over_landau
        if abrupt:
            step = max(settings.step_min, 0.25 * step)
        elif eq.iterations > settings.step_shrink_iterations:
            step = max(settings.step_min, 0.6 * step)
        elif eq.iterations <= settings.step_grow_iterations:
            step = min(settings.step_max, 1.5 * step)
        checkpoint()
    return records, stop, solver


def buckled_start(model: ShellModel, solver: NewtonSolver, v_target: float, axis: np.ndarray,
                  settings: DeflationSettings, rng: np.random.Generator):
    """The buckled equilibrium at the volume where the sphere was lost: (equilibrium or None, note).

    First Newton from Pogorelov's mirror-buckled shape of that volume (``mirror_buckled``), the
    dimple held (when ``hold_dimple``). Thin shells converge there in 10-20 iterations. Thick
    shells with nu < 0 buckle late (sqrt(3(1-nu)/(1+nu)) d/R: dV/V 0.32 at gamma 800, nu -0.5) into
    a cap ~60 deg wide whose mirrored start is far from equilibrium: measured on 10,242 vertices
    (gamma 800, nu -0.5, dV/V 0.30) Newton folds the rim's triangles over (hinge turning angles
    2.8-3.05 rad by iteration 3, faces shrinking to 1e-3 of their rest area) and never converges.
    The same start at a smaller deficit does (dV/V 0.20: 11 iterations, P 0.32 P_L), so then:
    a volume homotopy along the buckled branch, from Pogorelov's shape at a fraction f of the
    deficit (``buckle_homotopy_fractions``; a start that relaxes back to the sphere, or fails,
    tries the next f) up to the target in steps of at most a quarter of the gap (halved on
    failure). The intermediate states are equilibria of the buckled branch, not of the
    deflation path, and are not recorded."""
    h_iter = settings.buckle_homotopy_max_iter
    dv_t = 1.0 - v_target / model.volume0

    def start(v, max_iter):
        x_b = model.project_volume(mirror_buckled(model, v, axis), v)
        if settings.hold_dimple:
            solver.hold_dimple(x_b, axis)
        else:
            solver.release_dimple()
        return solver.solve(x_b, v, rng, max_iter=max_iter)

    eq = start(v_target, settings.buckle_start_max_iter)
    if eq.converged and eq.stable is not False:
        return eq, ""
    for f in settings.buckle_homotopy_fractions:
        dv = f * dv_t
        eq = start(model.volume0 * (1.0 - dv), h_iter)
        if not (eq.converged and eq.stable is not False and observe(model, eq.x).state != "spherical"):
            log.info("buckling homotopy: no buckled equilibrium from Pogorelov's shape at dV/V %.4f", dv)
            continue
        step = (dv_t - dv) / 4.0
        while dv < dv_t - 1e-12 and step >= 1e-3 * dv_t:
            dv_next = min(dv_t, dv + step)
            v = model.volume0 * (1.0 - dv_next)
            x_p = solver.tangent_predictor(eq.x, v)
            nxt = solver.solve(solver.project(eq.x if x_p is None else x_p, v), v, rng, max_iter=h_iter)
            if nxt.converged and nxt.stable is not False:
                eq, dv = nxt, dv_next
            else:
                step /= 2.0
        if dv >= dv_t - 1e-12:
            return eq, f"volume homotopy from dV/V {f * dv_t:.4f} (Pogorelov start at the target failed)"
        log.info("buckling homotopy from dV/V %.4f stalled at %.4f", f * dv_t, dv)
    solver.release_dimple()
    return None, ""


def release_hold(model: ShellModel, solver: NewtonSolver, eq, v_target: float,
                 settings: DeflationSettings, rng: np.random.Generator):
    """Re-solve a held equilibrium without the dimple hold; re-anchor the hold at the free state.

    The hold (newton.py) fixes the dimple's position in the material frame at its value at the
    first buckling. Its reaction should be a lattice force, ~1e-3 DeltaP_Landau; measured on deep
    states it grows to 20-30 % of the pressure (docs/solver.md), i.e. the held state is not a free
    equilibrium. Returns (equilibrium, event note); the held one when the free solve fails."""
    held = solver.hold
    force = eq.hold_force * model.material.landau_pressure / max(abs(eq.lam), 1e-300)
    solver.release_dimple()
    free = solver.solve(eq.x, v_target, rng, max_iter=settings.hold_release_max_iter)
    if free.converged and free.stable is not False:
        solver.hold_dimple(free.x, np.asarray(observe(model, free.x).axis))
        moved = float(np.linalg.norm(free.x - eq.x, axis=1).max() / model.geometry.mean_edge_length)
        log.info("hold released at dV/V %.4f (reaction %.1f %% of |P|): free in %d iterations, max move %.2f edges",
                 1 - v_target / model.volume0, 100 * force, free.iterations, moved)
        return free, f"hold released ({100 * force:.0f} % of |P|; moved {moved:.2f} edges)"
    solver.restore_hold(held)
    return eq, f"hold kept ({100 * force:.0f} % of |P|; free solve failed)"


def probe_folds(model: ShellModel, solver: NewtonSolver, eq, ob, v_target: float,
                settings: DeflationSettings, rng: np.random.Generator):
    """Fold-branch selection at imposed volume: returns (equilibrium to continue from, note).

    A quasi-static continuation follows the fold branch on which the wrinkles nucleated: every
    W-branch is a local minimum and the s-cones never renumber unless their branch dies.
    Measured (2,562 vertices, dV/V 0.6, caps of W folds relaxed at fixed volume): at gamma = 9330,
    nu = 0.3 the minima found have W = 3-5 within ~2 kappa of each other (E ~ 111 kappa; W = 5, 6
    starts fall back to W = 4, one W = 4 state probed +1/+2 reached a W = 3 state 1.5 kappa lower);
    at gamma = 6.06e4, nu = 0.5 W = 6 is lowest (138.9 kappa; W = 4: 140.5, W = 8: 146.4). But that
    mesh under-resolves gamma = 6.06e4 (edge 0.68 sqrt(dR)): on 10,242 vertices (edge 0.34) the
    W = 4 state (E 156.92) beat both probes, whose W = 6 and W = 8 coarse caps relaxed to W = 4
    (159.68) and to an axisymmetric bowl (165.43). So on resolved meshes the low W of the
    continuation is (so far) also the lowest-energy W found; the probes are an option, off by
    default, to test that at other (fvk, nu, dV/V), not a fix (docs/solver.md). The paper's W grows
    with deflation ("first does W decrease ... then it increases again"), so its shells do
    renumber. Candidates: Pogorelov caps of the same volume (mirror plane h from
    2 pi h^2 (3 - h) / 3 = DeltaV), axis = the observed dimple axis, opening angle modulated as
    theta (1 + a cos(m phi)), m = W + offset (m >= 3), relaxed by Newton with the dimple held
    at its new position (first on a coarser icosphere, then on the shell's own mesh). A candidate replaces the current state when it converges to a stable
    single-dimple polygonal state of lower total energy (Koiter + stretching at the same
    volume); otherwise the current state is kept (and re-solved, one iteration, so that the
    tangent predictor and the hold refer to it again)."""
    from .model import build_model
    from .mesh import prolong

    g = model.geometry
    axis = np.asarray(ob.axis, float)
    # Candidates start far from equilibrium (a sharp mirrored crease): on 10,242 vertices such a
    # relaxation took > 7 min; relaxed on the coarser icosphere first (10-25 s at 2,562) and
    # carried over (mesh.prolong), the fine solve starts near its minimum.
    coarse = None
    if settings.fold_probe_coarse_vertices and settings.fold_probe_coarse_vertices < len(g.x0):
        coarse = build_model(model.material, settings.fold_probe_coarse_vertices, model.bending_form)
        coarse_solver = NewtonSolver(coarse, solver.settings, stop_check=solver.stop_check)
    x0_start = (coarse if coarse is not None else model).geometry.x0
    deficit = model.volume0 - v_target
    spin = float(rng.uniform(0.0, 2 * np.pi))
    e_cur = model.energy(eq.x)
    best, best_e, best_ob = None, e_cur, ob
    hold = solver.hold
    for off in settings.fold_probe_offsets:
        m = ob.folds + int(off)
        if m < 3:
            continue
        x_c = pogorelov_cap(x0_start, axis, deficit, m, settings.fold_probe_amplitude, spin)
        if coarse is not None:
            vc = coarse.volume0 * v_target / model.volume0
            x_c = coarse.project_volume(x_c, vc)
            coarse_solver.hold_dimple(x_c, axis)
            pre = coarse_solver.solve(x_c, vc, rng, max_iter=settings.fold_probe_max_iter)
            if not pre.converged:
                log.info("fold probe W%d -> W%d: no coarse equilibrium", ob.folds, m)
                continue
            x_c = prolong(pre.x, coarse.geometry, g)
        x_c = model.project_volume(x_c, v_target)
        if hold is not None:
            solver.hold_dimple(x_c, np.asarray(observe(model, x_c).axis))
        cand = solver.solve(x_c, v_target, rng, max_iter=settings.fold_probe_max_iter)
        if not (cand.converged and cand.stable):
            log.info("fold probe W%d -> W%d: not converged/stable", ob.folds, m)
            continue
        ob_c = observe(model, cand.x)
        e_c = model.energy(cand.x)
        log.info("fold probe at dV/V %.3f: W%d (E %.4f) vs candidate %s W%d (E %.4f), %d iterations",
                 1 - v_target / model.volume0, ob.folds, e_cur, ob_c.state, ob_c.folds, e_c, cand.iterations)
        if ob_c.state == "polygonal" and ob_c.n_dimples == 1 and e_c < best_e - 1e-6 * abs(best_e):
            best, best_e, best_ob = cand, e_c, ob_c
    if best is None:
        solver.restore_hold(hold)
        return solver.solve(eq.x, v_target, rng), ""
    if hold is not None:
        solver.hold_dimple(best.x, np.asarray(best_ob.axis))
    again = solver.solve(best.x, v_target, rng)
    return (again if again.converged else best), f"W{ob.folds} -> W{best_ob.folds} (dE {best_e - e_cur:.3g})"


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
