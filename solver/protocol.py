"""The protocol's actions beyond plain continuation (Quilliet 2012, sec. 2): the buckling start
from Pogorelov's mirrored cap where the spherical branch is lost, the release of the dimple hold,
and the fold-branch probes. Each is a function of the model, the solver (the per-mesh Newton
workspace), the equilibrium at hand and the Newton continuation (newton.Continuation: the dimple
hold and what the next solve carries over), returning the new continuation with its result
(``settings``: the run's deflate.DeflationSettings, not imported here: deflate.py imports this
module); the deflation loop decides when to call them.
"""

from __future__ import annotations

import logging

import numpy as np

from .model import ShellModel
from .newton import Continuation, NewtonSolver, find_equilibrium, tangent_predictor
from .observe import observe_shape
from .energy import bending
from .mesh import axis_frame

log = logging.getLogger(__name__)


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


def buckled_start(model: ShellModel, solver: NewtonSolver, v_target: float, axis: np.ndarray,
                  settings, rng: np.random.Generator, continuation: Continuation):
    """The buckled equilibrium at the volume where the sphere was lost: (equilibrium or None, note,
    continuation; without the hold when None).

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

    def start(v, max_iter, cont):
        x_b = model.project_volume(mirror_buckled(model, v, axis), v)
        cont = Continuation(hold=solver.hold_at(x_b, axis)) if settings.hold_dimple else cont.with_hold(None)
        return find_equilibrium(solver, x_b, v, cont, rng, max_iter=max_iter)

    eq, cont = start(v_target, settings.buckle_start_max_iter, continuation)
    if eq.converged and eq.stable is not False:
        return eq, "", cont
    for f in settings.buckle_homotopy_fractions:
        dv = f * dv_t
        eq, cont = start(model.volume0 * (1.0 - dv), h_iter, cont)
        if not (eq.converged and eq.stable is not False and observe(model, eq.x).state != "spherical"):
            log.info("buckling homotopy: no buckled equilibrium from Pogorelov's shape at dV/V %.4f", dv)
            continue
        step = (dv_t - dv) / 4.0
        while dv < dv_t - 1e-12 and step >= 1e-3 * dv_t:
            dv_next = min(dv_t, dv + step)
            v = model.volume0 * (1.0 - dv_next)
            x_p = tangent_predictor(solver, cont, eq.x, v)
            x_s = solver.project(eq.x if x_p is None else x_p, v, cont.hold)
            nxt, cont = find_equilibrium(solver, x_s, v, cont, rng, max_iter=h_iter)
            if nxt.converged and nxt.stable is not False:
                eq, dv = nxt, dv_next
            else:
                step /= 2.0
        if dv >= dv_t - 1e-12:
            return eq, f"volume homotopy from dV/V {f * dv_t:.4f} (Pogorelov start at the target failed)", cont
        log.info("buckling homotopy from dV/V %.4f stalled at %.4f", f * dv_t, dv)
    return None, "", cont.with_hold(None)


def release_hold(model: ShellModel, solver: NewtonSolver, eq, v_target: float,
                 settings, rng: np.random.Generator, continuation: Continuation):
    """Re-solve a held equilibrium without the dimple hold; re-anchor the hold at the free state.

    The hold (newton.py) fixes the dimple's position in the material frame at its value at the
    first buckling. Its reaction should be a lattice force, ~1e-3 DeltaP_Landau; measured on deep
    states it grows to 20-30 % of the pressure (docs/solver.md), i.e. the held state is not a free
    equilibrium. Returns (equilibrium, event note, continuation); the held one when the free solve
    fails. Either way the continuation starts afresh with the hold (re-anchored, or the old one)."""
    held = continuation.hold
    force = eq.hold_force * model.material.landau_pressure / max(abs(eq.lam), 1e-300)
    free, _ = find_equilibrium(solver, eq.x, v_target, continuation.with_hold(None), rng,
                               max_iter=settings.hold_release_max_iter)
    if free.converged and free.stable is not False:
        cont = Continuation(hold=solver.hold_at(free.x, np.asarray(observe(model, free.x).axis)))
        moved = float(np.linalg.norm(free.x - eq.x, axis=1).max() / model.geometry.mean_edge_length)
        log.info("hold released at dV/V %.4f (reaction %.1f %% of |P|): free in %d iterations, max move %.2f edges",
                 1 - v_target / model.volume0, 100 * force, free.iterations, moved)
        return free, f"hold released ({100 * force:.0f} % of |P|; moved {moved:.2f} edges)", cont
    return eq, f"hold kept ({100 * force:.0f} % of |P|; free solve failed)", Continuation(hold=held)


def probe_folds(model: ShellModel, solver: NewtonSolver, eq, ob, v_target: float,
                settings, rng: np.random.Generator, continuation: Continuation):
    """Fold-branch selection at imposed volume: returns (equilibrium to continue from, note,
    continuation).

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
    hold = continuation.hold
    cont = continuation
    for off in settings.fold_probe_offsets:
        m = ob.folds + int(off)
        if m < 3:
            continue
        x_c = pogorelov_cap(x0_start, axis, deficit, m, settings.fold_probe_amplitude, spin)
        if coarse is not None:
            vc = coarse.volume0 * v_target / model.volume0
            x_c = coarse.project_volume(x_c, vc)
            pre, _ = find_equilibrium(coarse_solver, x_c, vc, Continuation(hold=coarse_solver.hold_at(x_c, axis)), rng,
                                      max_iter=settings.fold_probe_max_iter)
            if not pre.converged:
                log.info("fold probe W%d -> W%d: no coarse equilibrium", ob.folds, m)
                continue
            x_c = prolong(pre.x, coarse.geometry, g)
        x_c = model.project_volume(x_c, v_target)
        if hold is not None:
            cont = Continuation(hold=solver.hold_at(x_c, np.asarray(observe(model, x_c).axis)))
        cand, cont = find_equilibrium(solver, x_c, v_target, cont, rng, max_iter=settings.fold_probe_max_iter)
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
        again, cont = find_equilibrium(solver, eq.x, v_target, Continuation(hold=hold), rng)
        return again, "", cont
    if hold is not None:
        cont = Continuation(hold=solver.hold_at(best.x, np.asarray(best_ob.axis)))
    again, cont = find_equilibrium(solver, best.x, v_target, cont, rng)
    note = f"W{ob.folds} -> W{best_ob.folds} (dE {best_e - e_cur:.3g})"
    return (again if again.converged else best), note, cont
