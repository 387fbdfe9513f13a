"""Equilibrium at imposed volume: sparse Newton on the bordered (KKT) system.

Minimise E(x) subject to V(x) = V_t. Stationarity: grad E = lambda grad V, with
lambda = dE/dV = -DeltaP (DeltaP = P_ext - P_int, Quilliet 2012, sec. 3.1). Each iteration solves the
bordered system of linalg.py with the exact Hessian A = H_E - lambda H_V (membrane stress
stiffness and pressure term included); its inertia tells whether A is positive on the
constraint's tangent space. Where it is not, the step is regularised (A + mu I, mu raised
until the inertia is right) so that it descends, with a backtracking line search on the
energy at imposed volume and a cap on vertex displacements. A converged saddle (inertia
> 1) is left along its lowest tangent-space eigenvector (escape). Convergence: projected
force density max_i |r_i| / A_i < gtol * DeltaP_Landau and |V - V_t| < vtol V_0. An
unconverged state is reported as such, never recorded as an equilibrium.

Gradient-first check (solver 0.6.0): after a full Newton step from a stable iterate (the
local regime, residual < 1e-2 DeltaP_Landau) that moved no vertex by more than
``gradient_first_max_step`` (0.05 edge), the new point is first tested with the gradient
alone; if it meets the tolerance it is returned with the inertia of the factorisation
behind that step (an eigenvalue would have to cross zero within that short step to make
it wrong), and that factorisation also serves the next tangent predictor (to first order
in that step). Not on the spherical branch (``stop_on_saddle``), whose loss of stability
is the first buckling. Until 0.5.2 every equilibrium ended with one more Hessian and
factorisation only to re-read the inertia.

Dimple position (``hold_dimple``): on a continuous sphere a single dimple may sit anywhere
(a neutral mode); on the icosphere it feels a weak lattice potential and drifts along it
(measured: 3 edges in 150 Newton iterations at 10,242 vertices, fvk 6.06e4, each iteration
moving ~0.05 edge because the step along that eigenvalue-1e-7 mode couples nonlinearly to
stretching; the run then never meets the tolerance). Two linear constraints then fix the
dipole moment of the radial displacement perpendicular to the dimple axis,
    c_j(x) = sum_i A_i (x0_i . e_j) x0_i . (x_i - xbar),   j = 1, 2,
(xbar the area-weighted centroid, so c_j is translation invariant), i.e. the dimple's
position in the material frame. Their multipliers are the force the lattice exerts on the
dimple; it is reported (``hold_force``, max force density over DeltaP_Landau) so that one
can see it is small. The polygonal modes (azimuthal order W >= 2) are not constrained.

Guards (solver 0.7.2, docs/solver.md "Folded faces"): no step longer than
``unchecked_step_edges`` is taken without the energy check, and an attempt whose iterate keeps a
pair of faces folded flat (hinge angle > ``flat_fold_deg``, where the midedge normal is undefined
and the system singular) for ``flat_fold_iterations`` iterations is given up, not run to max_iter.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .linalg import BorderedPattern, KKTSolver, lowest_projected_eigenpair
from .mesh import axis_frame, gauge_dofs, hinge_angles
from .model import ShellModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NewtonSettings:
    gtol: float = 1e-6           # projected force density / DeltaP_Landau
    vtol: float = 1e-10          # |V - V_t| / V_0
    max_iter: int = 200
    neutral_rel: float = 2e-7    # inertia counts tangent eigenvalues below -neutral_rel * mean diag(A)
    max_escapes: int = 6
    escape_every: int = 10       # eigenvector kick after this many regularised iterations
    max_step_edges: float = 2.0  # cap on a vertex's displacement per damped iteration (edges)
    backend: str = "auto"        # "auto" (PARDISO if installed) or "scipy"
    check_gradient_first: bool = True  # after a short full Newton step: gradient-only convergence check
    gradient_first_max_step: float = 0.05  # (edges) longest vertex move of that step
    # (edges) longest vertex move taken without the energy check (solver 0.7.2): a full Newton step
    # in the local regime, or a step whose line search found no descent (round-off). Longer ones go
    # through the line search, or end the attempt.
    unchecked_step_edges: float = 0.5
    # Folded flat (solver 0.7.2): stop the attempt after this many consecutive iterations away from
    # the local regime (residual > 1e-2) with a pair of faces folded beyond flat_fold_deg: there the
    # midedge normal is undefined and the Newton system singular, the residual stalls (measured:
    # 11-14 x DeltaP_Landau over 200 iterations, 30 min at 10,242 vertices; docs/solver.md "Folded
    # faces") and the attempt would only run into max_iter.
    flat_fold_deg: float = 178.0
    flat_fold_iterations: int = 10


@dataclass
class Equilibrium:
    x: np.ndarray
    lam: float                   # dE/dV = -DeltaP
    converged: bool
    stable: bool | None          # None: not determined
    n_negative: int | None       # negative pivots of the bordered matrix (k when stable)
    iterations: int
    escapes: int
    residual: float              # projected force density / DeltaP_Landau
    hold_force: float = 0.0      # dimple-holding reaction: max force density / DeltaP_Landau
    pin_reaction: float = 0.0    # gauge pins' reaction to its torque, same units (vertex forces)


class NewtonSolver:
    """Reused across the equilibria of one deflation (pattern, factorisation workspace,
    vertex areas, counters for the benchmark)."""

    def __init__(self, model: ShellModel, settings: NewtonSettings = NewtonSettings(), stop_check=None):
        self.model = model
        self.settings = settings
        g = model.geometry
        self.pinned = gauge_dofs(g.x0)
        self._kkts = {1: KKTSolver(BorderedPattern(model.hess_indptr, model.hess_indices, self.pinned), settings.backend)}
        self.kkt = self._kkts[1]
        self.hold = None       # (C (n, 2), targets (2,), axis (3,)) of the dimple-position constraints
        # (solve, k, V_t, x, x_f) of the last converged equilibrium x (tangent predictor); x_f is
        # where that factorisation was made (x itself, or the iterate one short step behind it).
        self._last = None
        self.dof_area = np.repeat(g.vertex_areas(), 3)
        self._free_mask = np.ones(g.n_dof, dtype=bool)
        self._free_mask[self.pinned] = False
        self.h = g.mean_edge_length
        self._mu_pd = None     # last shift that made the tangent-space Hessian positive
        # Called at the start of every iteration and before each factorisation of a shift search;
        # raises KeyboardInterrupt on a requested stop (interrupt.py). None: never.
        self.stop_check = stop_check
        self._eigvec = None
        self.iterations = 0
        self.escapes = 0
        self.eig_seconds = 0.0
        self.eig_checks = 0
        self.derivative_seconds = 0.0
        self.gradient_checks = 0
        # Work done before a resumed run's checkpoint (``restore_counters``).
        self._prior = dict(factorizations=0, analyses=0, factor_seconds=0.0)

    @property
    def factorizations(self) -> int:
        return self._prior["factorizations"] + sum(k.factorizations for k in self._kkts.values())

    @property
    def analyses(self) -> int:
        return self._prior["analyses"] + sum(k.analyses for k in self._kkts.values())

    @property
    def factor_seconds(self) -> float:
        return self._prior["factor_seconds"] + sum(k.seconds for k in self._kkts.values())

    _COUNTERS = ("iterations", "escapes", "eig_seconds", "eig_checks", "derivative_seconds", "gradient_checks")

    def counters(self) -> dict:
        """Work counters (for the summary and the benchmark), including a resumed run's prior work."""
        out = {name: getattr(self, name) for name in self._COUNTERS}
        out.update(factorizations=self.factorizations, analyses=self.analyses, factor_seconds=self.factor_seconds)
        return out

    def restore_counters(self, counters: dict):
        """Start from the counters of a checkpoint (a resumed run reports its whole work)."""
        for name in self._COUNTERS:
            setattr(self, name, type(getattr(self, name))(counters.get(name, 0)))
        for k in self._kkts.values():
            k.factorizations = k.analyses = 0
            k.seconds = 0.0
        self._prior = dict(factorizations=int(counters.get("factorizations", 0)),
                           analyses=int(counters.get("analyses", 0)),
                           factor_seconds=float(counters.get("factor_seconds", 0.0)))

    @property
    def n_constraints(self) -> int:
        return 1 if self.hold is None else 3

    def hold_dimple(self, x: np.ndarray, axis: np.ndarray):
        """Fix the dimple's position in the material frame at its value in x (module doc)."""
        C = self._hold_columns(axis)
        self._set_hold((C, C.T @ x.ravel(), np.array(axis, dtype=float)))

    def hold_state(self):
        """(axis, targets) of the current hold, or None: what a checkpoint needs to rebuild it."""
        return None if self.hold is None else (self.hold[2].copy(), self.hold[1].copy())

    def restore_hold_state(self, state):
        """Reinstate a hold from ``hold_state()`` (the columns are recomputed from the axis)."""
        if state is None:
            self._set_hold(None)
            return
        axis, targets = (np.asarray(a, dtype=float) for a in state)
        self._set_hold((self._hold_columns(axis), targets, axis))

    def _hold_columns(self, axis: np.ndarray) -> np.ndarray:
        """C (n, 2): the gradients of the two dimple-position constraints for this axis."""
        g = self.model.geometry
        x0, A = g.x0, g.vertex_areas()
        _, e1, e2 = axis_frame(axis)
        cols = []
        for e in (e1, e2):
            w = A * (x0 @ e)
            m = (w[:, None] * x0).sum(0) / A.sum()  # the centroid term, translation invariance
            cols.append((w[:, None] * x0 - A[:, None] * m[None, :]).ravel())
        if 3 not in self._kkts:
            self._kkts[3] = KKTSolver(BorderedPattern(self.model.hess_indptr, self.model.hess_indices, self.pinned, k=3),
                                      self.settings.backend)
        return np.column_stack(cols)

    def restore_hold(self, hold):
        """Reinstate a constraint set saved from ``self.hold`` (None: no hold)."""
        self._set_hold(hold)

    def release_dimple(self):
        self._set_hold(None, keep_predictor=self.hold is None)

    def _set_hold(self, hold, keep_predictor=False):
        """Switch the constraint set (its KKT solver) and forget the shift and eigenvector
        guesses; the tangent predictor survives only when the set does not change."""
        self.hold = hold
        self.kkt = self._kkts[self.n_constraints]
        if not keep_predictor:
            self._last = None
        self._mu_pd = None
        self._eigvec = None

    def _constraints(self, x, V, gV, v_target):
        """Gradients G (n, k) and values c (k,) of the constraints at x."""
        if self.hold is None:
            return gV[:, None], np.array([V - v_target])
        C, t, _ = self.hold
        return np.column_stack([gV, C]), np.concatenate([[V - v_target], C.T @ x.ravel() - t])

    def project(self, x: np.ndarray, v_target: float, iterations: int = 3) -> np.ndarray:
        """Onto the constraints (volume, and the dimple position when held): Gauss-Newton
        along their gradients."""
        if self.hold is None:
            return self.model.project_volume(x, v_target, iterations)
        for _ in range(iterations):
            V, gV = self.model.volume_gradient(x)
            G, c = self._constraints(x, V, gV, v_target)
            x = x - (G @ np.linalg.solve(G.T @ G, c)).reshape(x.shape)
        return x

    def has_predictor_at(self, x: np.ndarray) -> bool:
        """Whether the tangent predictor holds a factorisation made at x (same constraint set)."""
        return (self._last is not None and self._last[1] == self.n_constraints
                and self._last[3].shape == x.shape and np.array_equal(self._last[3], x))

    def continuation_state(self, x: np.ndarray) -> dict:
        """What the next solve carries over from the last one, for a checkpoint at the equilibrium
        x: the hold (axis, targets), the last shift, the eigenvector guess, and where the tangent
        predictor's factorisation was made (None: no predictor for x)."""
        return dict(hold=self.hold_state(), mu_pd=self._mu_pd,
                    eigvec=None if self._eigvec is None else np.array(self._eigvec),
                    predictor_at=self.predictor_point(x))

    def restore_continuation_state(self, x: np.ndarray, v_target: float, *, hold, mu_pd, eigvec, predictor_at):
        """Inverse of ``continuation_state`` (a resumed run): the predictor is refactorised where
        the interrupted run had factorised it."""
        self.restore_hold_state(hold)  # first: switching the constraint set clears the rest
        self._mu_pd = None if mu_pd is None else float(mu_pd)
        self._eigvec = None if eigvec is None else np.array(eigvec)
        if predictor_at is not None:
            self.refactor(x, v_target, at=np.asarray(predictor_at, float))

    def predictor_point(self, x: np.ndarray) -> np.ndarray | None:
        """Where the tangent predictor's factorisation for the equilibrium x was made (x itself, or
        the iterate one short Newton step behind it: the gradient-first check), None if it has
        none for x. A checkpoint stores it so that a resume refactorises the same matrix."""
        return self._last[4] if self.has_predictor_at(x) else None

    def refactor(self, x: np.ndarray, v_target: float, at: np.ndarray | None = None):
        """Rebuild the tangent predictor for the equilibrium x (volume ``v_target``): factorise the
        bordered Hessian at ``at`` (default x; ``predictor_point`` of the interrupted run), with
        the multiplier read there as in ``solve``. A resumed run rebuilds what the interrupted one
        held in memory."""
        at = x if at is None else at
        E, gE, V, gV1, HE, HV = self.model.derivatives(at)
        gV, c, mult, *_ = self._stationarity(at, gE, V, gV1, v_target)
        solve, _ = self.kkt.factor(HE.data - float(mult[0]) * HV.data, gV, 0.0)
        self._last = (solve, gV.shape[1], v_target, x, at)

    def tangent_predictor(self, x: np.ndarray, v_new: float) -> np.ndarray | None:
        """First-order continuation from the last converged equilibrium x (at V_t) to V_t = v_new:
        dx from the bordered system already factorised there, K [dx; dm] = [0; v_new - V_t; 0],
        i.e. the equilibrium branch's tangent dx/dV times the volume change (exact to first
        order, unlike a secant through the last two equilibria). None when unavailable."""
        if self._last is None:
            return None
        solve, k, v_old, x_last, _ = self._last
        if k != self.n_constraints or x_last.shape != x.shape or not np.array_equal(x_last, x):
            return None  # factorised at another state
        n = self.model.n_dof
        rhs = np.zeros(n + k)
        rhs[n] = v_new - v_old
        d = solve(rhs)[:n]
        if not np.all(np.isfinite(d)):
            return None
        return x + d.reshape(x.shape)

    def residual(self, r: np.ndarray) -> float:
        return float((np.abs(r) / self.dof_area).max()) / self.model.material.landau_pressure

    def _energy_at_volume(self, x, v_target):
        xp = self.project(x, v_target)
        return self.model.energy(xp), xp

    def _matrix(self, a_data):
        """A with the pinned DOFs decoupled (unit diagonal), as in the bordered system."""
        g = self.model.geometry
        A = sp.csc_matrix((a_data, self.model.hess_indices, self.model.hess_indptr), shape=(g.n_dof, g.n_dof)).tolil()
        A[self.pinned, :] = 0.0
        A[:, self.pinned] = 0.0
        for k in self.pinned:
            A[k, k] = 1.0
        return A.tocsc()

    def _positive_shift(self, a_data, gV, mu0, scale):
        """Smallest tried mu >= mu0 with stable inertia; returns (solve, mu). gV: all the
        constraint gradients (n, k)."""
        mu = max(mu0, self._mu_pd / 4.0) if self._mu_pd else 1e-6 * scale
        for _ in range(30):
            if self.stop_check is not None:
                self.stop_check()  # up to 30 factorisations: minutes at 10,242 vertices under load
            solve, n_neg = self.kkt.factor(a_data, gV, mu)
            if n_neg == gV.shape[1]:
                self._mu_pd = mu
                return solve, mu
            mu *= 6.0
        return solve, mu

    def _lowest(self, x, a_data, gV, rng, precondition):
        t0 = time.perf_counter()
        n = self.model.n_dof
        C = gV.copy()
        C[self.pinned] = 0.0
        w, v = lowest_projected_eigenpair(self._matrix(a_data), C, precondition, rng, v0=self._eigvec)
        self._eigvec = v
        self.eig_seconds += time.perf_counter() - t0
        self.eig_checks += 1
        return w, v.reshape(n // 3, 3)

    def _free(self, v):
        v = v.copy()
        v[self.pinned] = 0.0
        return v

    def _escape(self, x, v, v_target, e_ref):
        """Leave a saddle along the eigenvector v: both signs, a few amplitudes."""
        v = v / np.linalg.norm(v, axis=1).max()
        best_e, best_x = e_ref, None
        for amp in (0.03, 0.1, 0.3, 1.0, 3.0):
            for sign in (1.0, -1.0):
                e, xp = self._energy_at_volume(x + sign * amp * self.h * v, v_target)
                if e < best_e:
                    best_e, best_x = e, xp
        return best_x

    def _kick(self, x, a_data, gV, v_target, rng, scale):
        """Lowest tangent eigenvector, then the escape along it (None: no lower energy found)."""
        w, v = self._lowest(x, a_data, gV, rng, self._tangent_preconditioner(a_data, gV, scale))
        log.debug("escape: lowest tangent eigenvalue %.3g (scale %.3g)", w, scale)
        return self._escape(x, v, v_target, self.model.energy(x))

    def _tangent_preconditioner(self, a_data, gV, scale):
        solve, _ = self._positive_shift(a_data, gV, 1e-6 * scale, scale)
        n = self.model.n_dof
        zeros = np.zeros(gV.shape[1])
        return lambda v: solve(np.concatenate([v, zeros]))[:n]

    def solve(self, x: np.ndarray, v_target: float, rng: np.random.Generator, *,
              max_iter: int | None = None, stop_on_saddle: bool = False) -> Equilibrium:
        """Equilibrium at V = v_target from x. ``stop_on_saddle``: give up as soon as the
        tangent-space Hessian is indefinite (used on the spherical branch, whose loss of
        stability is the first buckling)."""
        s = self.settings
        max_iter = s.max_iter if max_iter is None else max_iter
        model = self.model
        n = model.n_dof
        escapes = 0
        res = np.inf
        lam = 0.0
        n_neg = None
        trust = s.max_step_edges
        damped = 0  # consecutive iterations in the regularised (saddle) regime
        reshifted = False  # the shift was searched afresh after a failed line search
        inherited = False
        # (solve, n_negative, x) of the factorisation behind a short full Newton step just taken
        # from a stable iterate: its end point is first checked with the gradient alone (a
        # fraction of the derivatives' cost, no factorisation), keeping that inertia (module doc).
        behind = None
        flat = 0  # consecutive iterations with a pair of faces folded flat (settings)
        for it in range(1, max_iter + 1):
            if self.stop_check is not None:
                self.stop_check()
            if behind is not None:
                solve_b, n_neg_b, x_b = behind
                behind = None
                t0 = time.perf_counter()
                E, gE, V, gV1, _, _ = model.derivatives(x, hessian=False)
                self.derivative_seconds += time.perf_counter() - t0
                self.gradient_checks += 1
                gV, c, mult, r, res, hold_force, pin_reaction = self._stationarity(x, gE, V, gV1, v_target)
                k = gV.shape[1]
                if self._converged(res, c):
                    self.iterations += it - 1
                    self._last = (solve_b, k, v_target, x, x_b)
                    return Equilibrium(x, float(mult[0]), True, n_neg_b == k, n_neg_b, it - 1, escapes,
                                       res, hold_force, pin_reaction)
            t0 = time.perf_counter()
            E, gE, V, gV1, HE, HV = model.derivatives(x)
            self.derivative_seconds += time.perf_counter() - t0
            gV, c, mult, r, res, hold_force, pin_reaction = self._stationarity(x, gE, V, gV1, v_target)
            k = gV.shape[1]
            lam = float(mult[0])
            if res > 1e-2:
                theta_max = np.degrees(hinge_angles(x, model.geometry.faces, model.geometry.opposite).max())
                flat = flat + 1 if theta_max > s.flat_fold_deg else 0
                if flat >= s.flat_fold_iterations:
                    log.info("attempt stopped: faces folded flat (hinge angle %.2f deg) for %d iterations, "
                             "residual %.3g", theta_max, flat, res)
                    break
            a_data = HE.data - lam * HV.data
            scale = float(np.abs(HE.diagonal()).mean())
            if damped and damped % 4 and res > 1e-2 and self._mu_pd:
                # Far from equilibrium in the regularised regime: go straight to the shifted
                # factorisation (the unshifted inertia is re-checked every 4th iteration).
                solve, n_neg_mu = self.kkt.factor(a_data, gV, self._mu_pd)
                if n_neg_mu == k:
                    damped += 1
                    d = solve(np.concatenate([-r, -c]))[:n].reshape(x.shape)
                    x, trust, ok = self._damped_step(x, d, v_target, trust)
                    log.debug("it %d res %.2e damped mu %.3g trust %.2f ok %s", it, res, self._mu_pd, trust, ok)
                    if ok:
                        self._mu_pd /= 1.5
                        continue
                    self._mu_pd *= 4.0
                    continue
            solve, n_neg = self.kkt.factor(a_data, gV, 0.0)
            if n_neg is not None and n_neg > k:
                # Neutral tolerance: tangent modes softer than neutral_rel * scale (the dimple
                # sliding over the discrete sphere, ~1e-6 of the stiffness scale) do not make
                # a state unstable; recount with that shift.
                _, n_neg_tol = self.kkt.factor(a_data, gV, s.neutral_rel * scale)
                if n_neg_tol == k:
                    n_neg = k
            converged = self._converged(res, c)
            if n_neg is None and converged:
                # No inertia from the fallback: probe the lowest tangent-space eigenvalue.
                w, v = self._lowest(x, a_data, gV, rng, self._tangent_preconditioner(a_data, gV, scale))
                n_neg = k if w > -1e-6 * scale else k + 1
            saddle = n_neg is not None and n_neg > k
            if saddle and stop_on_saddle:
                self.iterations += it
                return Equilibrium(x, lam, False, False, n_neg, it, escapes, res, hold_force, pin_reaction)
            if converged and not saddle:
                self.iterations += it
                self._last = (solve, k, v_target, x, x)
                return Equilibrium(x, lam, True, n_neg == k if n_neg is not None else None, n_neg, it, escapes,
                                   res, hold_force, pin_reaction)
            if saddle and converged:
                xn = self._kick(x, a_data, gV, v_target, rng, scale) if escapes < s.max_escapes else None
                if xn is None:
                    # A saddle no tried amplitude leaves (marginal mode): report it as such.
                    self.iterations += it
                    return Equilibrium(x, lam, True, False, n_neg, it, escapes, res, hold_force, pin_reaction)
                escapes += 1
                self.escapes += 1
                x = xn
                continue
            mu = 0.0
            if saddle and damped >= s.escape_every and damped % s.escape_every == 0 \
                    and escapes < s.max_escapes:
                # Stuck near an unstable branch (e.g. the bowl at the second buckling): kick
                # along the lowest tangent eigenvector instead of creeping with shifted steps.
                xn = self._kick(x, a_data, gV, v_target, rng, scale)
                damped += 1
                if xn is not None:
                    escapes += 1
                    self.escapes += 1
                    x = xn
                    continue
            if saddle:
                inherited = self._mu_pd is not None
                solve, mu = self._positive_shift(a_data, gV, 0.0, scale)
                damped += 1
            else:
                damped = 0
            d = solve(np.concatenate([-r, -c]))[:n].reshape(x.shape)
            if not np.all(np.isfinite(d)):
                break
            d_max = np.linalg.norm(d, axis=1).max()
            if not saddle and res < 1e-2 and d_max <= s.unchecked_step_edges * self.h:
                x_f, x = x, x + d  # local Newton regime: full steps, quadratic convergence
                # Not on the spherical branch (its loss of stability is the first buckling, read
                # exactly where it happens), and only after a short step: the inertia must be the
                # new point's too.
                if (n_neg is not None and s.check_gradient_first and not stop_on_saddle
                        and d_max < s.gradient_first_max_step * self.h):
                    behind = (solve, n_neg, x_f)
                continue
            # Positive on the tangent space: the Newton step is a descent direction; only a
            # generous cap (8 edges) and backtracking. Saddles: trust-radius steps.
            x_new, trust_new, ok = self._damped_step(x, d, v_target, trust if saddle else 8.0)
            if saddle:
                trust = trust_new
            log.debug("it %d res %.2e saddle %s n_neg %s mu %.3g trust %.2f ok %s", it, res, saddle, n_neg, mu, trust, ok)
            if not ok:
                if not saddle:
                    if d_max <= s.unchecked_step_edges * self.h:
                        x = x + d  # no measurable descent: the energy change is at round-off level
                        continue
                    # A long step with no descent although the tangent inertia is right (a
                    # near-singular factorisation, likely; not established). Until 0.7.2 it was
                    # taken unchecked: at fvk 86390 a 6.1-edge one preceded an energy of 5.8e4
                    # (from ~200) and a degenerate mesh (docs/solver.md "Folded faces").
                    log.info("no descent along a %.3g-edge Newton step (residual %.2e): attempt stopped",
                             d_max / self.h, res)
                    break
                if inherited and not reshifted:
                    # The shift search started from a carried-over shift (earlier iterations, or an
                    # earlier attempt's divergence) that can be orders too large: the step is then
                    # below the energy's round-off and no backtracking finds descent. Search the
                    # shift afresh once before giving up (at most once per successful step).
                    self._mu_pd = None
                    reshifted = True
                    continue
                break
            reshifted = False
            x = x_new
        self.iterations += it
        # A failed attempt's shift (x4 per failed shortcut step, up to 6^30 x per inertia search)
        # must not seed the next attempt's: in table runs every retry after a divergence then
        # stopped at iteration 2 (a vanishing step), truncating them (docs/solver.md; test_newton).
        self._mu_pd = None
        return Equilibrium(x, lam, False, None, n_neg, it, escapes, res, hold_force, pin_reaction)

    def _stationarity(self, x, gE, V, gV1, v_target):
        """Constraint gradients G (n, k) and values c, multipliers (lstsq on the free DOFs),
        the free residual r, its measure res, and the dimple hold's and pins' reactions."""
        gV, c = self._constraints(x, V, gV1, v_target)
        free = self._free_mask
        mult = np.linalg.lstsq(gV[free], gE[free], rcond=None)[0]
        r_all = gE - gV @ mult
        r = self._free(r_all)
        if gV.shape[1] == 1:
            # All DOFs: the gauge reactions vanish at equilibrium.
            return gV, c, mult, r, self.residual(r_all), 0.0, 0.0
        # The dimple constraints are not rotation invariant: the pins take the torque of their
        # reaction, a few concentrated vertex forces (reported as pin_reaction).
        return (gV, c, mult, r, self.residual(r), self.residual(gV[:, 1:] @ mult[1:]),
                self.residual(r_all - r))

    def _converged(self, res, c) -> bool:
        s = self.settings
        return bool(res < s.gtol and abs(c[0]) < s.vtol * self.model.volume0 and np.all(np.abs(c[1:]) < s.vtol))

    def _damped_step(self, x, d, v_target, trust):
        """Backtracking line search on the energy at imposed volume, with a trust radius on
        vertex displacements (edge lengths) that grows after clean steps."""
        s = self.settings
        e_ref, _ = self._energy_at_volume(x, v_target)
        step = np.linalg.norm(d, axis=1).max()
        alpha = min(1.0, trust * self.h / step) if step > 0 else 1.0
        for k in range(25):
            e_try, x_try = self._energy_at_volume(x + alpha * d, v_target)
            if e_try < e_ref:
                break
            alpha *= 0.5
        else:
            return x, max(0.25, trust / 2.0), False
        if k == 0 and alpha < 1.0:
            trust = min(s.max_step_edges * 16, trust * 2.0)
        elif k > 0:
            trust = max(0.25, trust / 2.0)
        return x_try, trust, True
