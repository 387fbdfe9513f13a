"""Quasi-static deflation at imposed volume (SPEC 3): equilibrium after equilibrium.

From DeltaV/V = 0 to dv_max in steps of at most 2 % of V_init, smaller near transitions:
around the predicted first buckling, after any abrupt change (state, pressure drop), and
wherever Newton needed many iterations; a failed equilibrium is retried from the last
one with half the step. A first-order predictor along the branch (its tangent, from the
last equilibrium's factorisation; a secant where unavailable) starts each solve. Symmetry is
broken by a seeded radial perturbation of the initial positions (uniform in
[-perturbation, perturbation] x edge length per vertex) and by the saddle escapes of
newton.py (eigenvector sign chosen by the lower energy).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .material import Material
from .model import ShellModel
from .newton import NewtonSettings, NewtonSolver
from .observe import observe_shape
from .energy import bending
from .mesh import perturb

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DeflationSettings:
    dv_max: float = 0.8
    step_max: float = 0.02        # of V_init (paper: at most 2 %)
    step_min: float = 2.5e-4
    step_initial: float = 0.005
    perturbation: float = 0.01    # radial noise amplitude, in mean edge lengths
    seed: int = 0
    sphere_max_iter: int = 30     # Newton iterations allowed on the spherical branch
    hold_dimple: bool = True      # after buckling, fix the dimple's position (newton.py)
    tangent_predictor: bool = True  # first-order continuation (else secant)
    newton: NewtonSettings = field(default_factory=NewtonSettings)


@dataclass
class EquilibriumRecord:
    """One row of the trajectory (reduced units: R = kappa = 1)."""

    step: int
    dv_over_v: float
    pressure_over_landau: float
    pressure: float
    energy_stretch: float
    energy_bend: float
    energy_surface: float
    energy_koiter: float
    energy_total: float
    state: str
    folds: int
    folds_candidate: int
    fold_snr: float
    rim_convexity: float
    n_dimples: int
    rim_radius_over_r: float
    rim_angle_rad: float
    depth_over_r: float
    stable: object
    newton_iterations: int
    escapes: int
    residual: float
    hold_force: float
    pin_reaction: float
    converged: bool
    wall_seconds: float


def observe(model: ShellModel, x: np.ndarray):
    g = model.geometry
    c = bending.mean_curvature(x, g.stencil, g.faces)
    return observe_shape(x, g.faces, g.edges, d_over_r=model.material.d_over_r, face_curvature=c, x_rest=g.x0)


def mirror_buckled(model: ShellModel, v_target: float, axis: np.ndarray) -> np.ndarray:
    """Rest sphere with the cap beyond the plane x.a = 1 - h mirrored through it (Pogorelov):
    the mirrored cap removes 2 pi h^2 (3 - h) / 3 of volume, h chosen to reach v_target."""
    from scipy.optimize import brentq

    x0 = model.geometry.x0
    deficit = model.volume0 - v_target
    h = brentq(lambda h: 2 * np.pi * h**2 * (3 - h) / 3 - deficit, 0.0, 1.0)
    z = x0 @ axis
    over = np.clip(z - (1.0 - h), 0.0, None)
    return x0 - 2.0 * over[:, None] * axis[None, :]


def deflate(model: ShellModel, settings: DeflationSettings = DeflationSettings(), *,
            on_equilibrium=None, t_start=None):
    """Run the deflation. ``on_equilibrium(record, x)`` is called after every equilibrium
    (for incremental writing and progress). Returns (records, stop_reason)."""
    t_start = time.perf_counter() if t_start is None else t_start
    mat: Material = model.material
    rng = np.random.default_rng(settings.seed)
    solver = NewtonSolver(model, settings.newton)
    h = model.geometry.mean_edge_length
    x = perturb(model.geometry.x0, settings.perturbation * h, rng)
    V0 = model.volume0
    eq = solver.solve(x, V0, rng)
    if not eq.converged:
        return [], "initial state did not converge"
    records = []
    xs = [eq.x]
    dvs = [0.0]

    def record(step, dv, eq):
        et = model.energy_terms(eq.x)
        ob = observe(model, eq.x)
        rec = EquilibriumRecord(
            step=step, dv_over_v=dv, pressure_over_landau=-eq.lam / mat.landau_pressure, pressure=-eq.lam,
            energy_stretch=et["stretch"], energy_bend=et["bend"], energy_surface=et["surface"],
            energy_koiter=et["koiter"], energy_total=et["total"], state=ob.state, folds=ob.folds,
            folds_candidate=ob.folds_candidate, fold_snr=ob.fold_snr, rim_convexity=ob.rim_convexity,
            n_dimples=ob.n_dimples, rim_radius_over_r=ob.rim_radius_over_r, rim_angle_rad=ob.rim_angle_rad,
            depth_over_r=ob.depth_over_r, stable=eq.stable, newton_iterations=eq.iterations,
            escapes=eq.escapes, residual=eq.residual, hold_force=eq.hold_force,
            pin_reaction=eq.pin_reaction, converged=eq.converged,
            wall_seconds=time.perf_counter() - t_start)
        records.append(rec)
        if on_equilibrium is not None:
            on_equilibrium(rec, eq.x)
        return rec

    record(0, 0.0, eq)
    buckle_axis = rng.standard_normal(3)
    buckle_axis /= np.linalg.norm(buckle_axis)
    b1 = mat.buckle1_dv_theory
    step = settings.step_initial
    k = 0
    stop = "reached dv_max"
    while dvs[-1] < settings.dv_max - 1e-12:
        dv_prev = dvs[-1]
        limit = settings.step_max
        if 0.4 * b1 < dv_prev < 1.6 * b1:
            limit = min(limit, 0.08 * b1)  # resolve the first buckling
        step = min(step, limit)
        dv_new = min(settings.dv_max, dv_prev + step)
        x_last = xs[-1]
        v_t = V0 * (1.0 - dv_new)
        spherical = on_spherical_branch(records)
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
            x_b = model.project_volume(mirror_buckled(model, v_t, buckle_axis), v_t)
            if settings.hold_dimple:
                solver.hold_dimple(x_b, buckle_axis)
            eq_b = solver.solve(x_b, v_t, rng)
            if eq_b.converged:
                eq = eq_b
        if not eq.converged:
            if step / 2 < settings.step_min:
                stop = f"no equilibrium found beyond dV/V = {dv_prev:.4f} (step {step:.2e})"
                log.warning(stop)
                break
            step /= 2
            log.info("no convergence at dV/V = %.4f (residual %.2e after %d iterations, %d escapes): "
                     "halving the step to %.2e", dv_new, eq.residual, eq.iterations, eq.escapes, step)
            continue
        k += 1
        prev = records[-1]
        rec = record(k, dv_new, eq)
        xs = [xs[-1], eq.x]
        dvs = [dvs[-1], dv_new]
        # Abrupt: leaving the sphere or a pressure drop (axisymmetric <-> polygonal is gradual).
        abrupt = (on_spherical_branch(records[:-1]) and not on_spherical_branch(records)) or \
            rec.pressure_over_landau < 0.8 * prev.pressure_over_landau
        if abrupt:
            step = max(settings.step_min, 0.25 * step)
        elif eq.iterations > 30:
            step = max(settings.step_min, 0.6 * step)
        elif eq.iterations <= 15:
            step = min(settings.step_max, 1.5 * step)
    return records, stop, solver


def on_spherical_branch(records) -> bool:
    """True until the first non-spherical equilibrium. Once buckled, a later state observed as
    ``spherical`` is a failed observation (deep depressions past dV/V ~0.7, whose rim nears the
    equator, defeat observe.py's outer-sphere fit), not a return to the sphere: it must not restart
    the spherical-branch logic (measured: at gamma = 4630 that restart from Pogorelov's shape at
    dV/V 0.736 failed five times and ended the run)."""
    return bool(records) and all(r.state == "spherical" for r in records)


def transitions(records, material: Material) -> dict:
    """First/second buckling, W_deflated and the post-buckling pressure minimum (SPEC 4)."""
    dv = np.array([r.dv_over_v for r in records])
    p = np.array([r.pressure_over_landau for r in records])
    st = [r.state for r in records]
    out = dict(buckle1_dv_over_v=None, buckle1_dv_upper=None, buckle1_pressure_over_landau=None,
               buckle2_dv_over_v=None, folds_deflated=None, folds_deflated_sd=None,
               pressure_min_over_landau=None, direct_to_polygonal=None, multi_dimple_steps=0)
    i1 = next((i for i in range(1, len(records)) if st[i] != "spherical" or p[i] < 0.7 * p[i - 1]), None)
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
    sel = [r.folds for r in records if 0.53 <= r.dv_over_v <= 0.76 and r.state == "polygonal"]
    if sel:
        out["folds_deflated"] = float(np.mean(sel))
        out["folds_deflated_sd"] = float(np.std(sel))
    return out
