"""Equilibrium at imposed volume: sparse Newton on the bordered (KKT) system.

``find_equilibrium(solver, x, v_target, continuation, rng)`` -> (equilibrium, continuation): the
solver is the per-mesh workspace (``NewtonSolver``: patterns, pins, KKT solvers, work counters),
the continuation what one solve hands the next (``Continuation``: the dimple hold, the last shift,
the eigenvector guess, the tangent predictor). One iteration is a sequence of named steps
(``_iteration``); every threshold is a ``NewtonSettings`` field.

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
local regime, residual < ``local_residual`` DeltaP_Landau) that moved no vertex by more than
``gradient_first_max_step`` (0.05 edge), the new point is first tested with the gradient
alone; if it meets the tolerance it is returned with the inertia of the factorisation
behind that step (an eigenvalue would have to cross zero within that short step to make
it wrong), and that factorisation also serves the next tangent predictor (to first order
in that step). Not on the spherical branch (``stop_on_saddle``), whose loss of stability
is the first buckling. Until 0.5.2 every equilibrium ended with one more Hessian and
factorisation only to re-read the inertia.

Factorisation reuse (Krylov steps, ``NewtonSettings.krylov``, off by default): away from the
local regime (residual >= ``local_residual``), on an iterate whose last inertia read was stable (k negative pivots, no shift), off the spherical
branch, the Newton system K(x) [dx; m] = [-r; -c] is first solved by GMRES preconditioned by the
last unshifted stable factorisation (the last equilibrium's, or an earlier iterate's of this
solve; krylov.py), and the step is taken as a stable iterate's (backtracking on the energy at
imposed volume). It assumes the inertia read at the factorisation: the line search's descent
test is what guards it, and a fresh factorisation (with its inertia) follows in the same iteration
when GMRES misses ``krylov_rtol`` within ``krylov_max_iter`` applications, when the line search
finds no descent, and after ``krylov_max_reuse`` steps on one factorisation. The local regime
keeps the direct step (its factorisation feeds the gradient-first check), so every equilibrium's
inertia is still read from a factorisation at it or one short step behind it, as without reuse.

Dimple position (``DimpleHold``, in the continuation): on a continuous sphere a single dimple may sit anywhere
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
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import scipy.sparse as sp

from . import krylov
from .linalg import BorderedPattern, KKTSolver, WorkCounters, lowest_projected_eigenpair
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
    # the local regime (residual > local_residual) with a pair of faces folded beyond flat_fold_deg:
    # there the midedge normal is undefined and the Newton system singular, the residual stalls
    # (measured: 11-14 x DeltaP_Landau over 200 iterations, 30 min at 10,242 vertices;
    # docs/solver.md "Folded faces") and the attempt would only run into max_iter.
    flat_fold_deg: float = 178.0
    flat_fold_iterations: int = 10
    # The local (Newton) regime: residual below this (x DeltaP_Landau). There a stable iterate takes
    # full Newton steps (up to unchecked_step_edges) unchecked; above it the regularised regime may
    # skip the unshifted factorisation, and the flat-fold guard counts.
    local_residual: float = 1e-2
    # Regularised regime far from equilibrium: the last shift is reused directly (one factorisation
    # instead of the unshifted one, its inertia and the shift search) except every recheck_every-th
    # iteration, where the unshifted inertia is read again. After such a step the shift is divided
    # by shift_relax (descent) or multiplied by shift_penalty (no descent).
    recheck_every: int = 4
    shift_relax: float = 1.5
    shift_penalty: float = 4.0
    # Shift search (A + mu I positive on the tangent space): from shift_start x the stiffness scale
    # (mean |diag H_E|), or from the last shift / shift_restart_divisor, times shift_growth per
    # failed try, at most shift_tries factorisations.
    shift_start: float = 1e-6
    shift_restart_divisor: float = 4.0
    shift_growth: float = 6.0
    shift_tries: int = 30
    # Without inertia (SuperLU): a converged state is stable when its lowest tangent eigenvalue
    # (LOBPCG) exceeds -eigen_stable_rel x the stiffness scale.
    eigen_stable_rel: float = 1e-6
    # Descent steps on a stable iterate (Newton direction, positive on the tangent space): cap on
    # a vertex's move (edges) before backtracking.
    stable_step_edges: float = 8.0
    # Line search: at most line_search_halvings halvings; the saddle regime's trust radius (edges)
    # doubles after an uncut capped step, halves after a cut one, within [trust_min_edges,
    # trust_max_factor x max_step_edges].
    line_search_halvings: int = 25
    trust_min_edges: float = 0.25
    trust_max_factor: float = 16.0
    # Saddle escape: kick amplitudes along the lowest tangent eigenvector (edges), both signs.
    escape_amplitudes: tuple = (0.03, 0.1, 0.3, 1.0, 3.0)
    # Gauss-Newton iterations of the projection onto the constraints.
    project_iterations: int = 3
    # Factorisation reuse (krylov.py; module doc): away from the local regime (residual >=
    # local_residual), off the spherical branch, on an iterate whose last inertia read was stable,
    # the Newton system is first solved by GMRES preconditioned by the last unshifted stable
    # factorisation (the last equilibrium's or an earlier iterate's), to a relative residual
    # krylov_rtol in at most krylov_max_iter preconditioner applications; one factorisation serves
    # at most krylov_max_reuse such steps. PARDISO only (the inertia is needed). Off by default: at
    # 10,242 vertices it saved a fifth of the factorisations and no wall time (docs/solver.md).
    krylov: bool = False
    krylov_rtol: float = 1e-2
    krylov_max_iter: int = 10
    krylov_max_reuse: int = 4
    # The deflation's start (deflate._predict): the tangent predictor's step taken at these
    # fractions, each projected onto the constraints; the one of lowest energy starts the solve.
    # (1.0,): the tangent as it is. Where the branch has soft modes the linear tangent overshoots
    # them (docs/solver.md "The deep W 4 branch").
    predictor_fractions: tuple = (1.0,)

    def __post_init__(self):
        fractions = self.predictor_fractions
        fractions = (fractions,) if np.isscalar(fractions) else tuple(fractions)
        if not fractions or any(not f > 0 for f in fractions):
            raise ValueError(f"predictor_fractions: positive step fractions, at least one (got {self.predictor_fractions!r})")
        object.__setattr__(self, "predictor_fractions", tuple(float(f) for f in fractions))


@dataclass(frozen=True)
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


@dataclass(frozen=True)
class DimpleHold:
    """The two dimple-position constraints c_j(x) = targets_j about ``axis`` (module doc): the
    dimple's position in the material frame, fixed at its value where the hold was anchored
    (``NewtonSolver.hold_at``). Mesh-dependent (the targets are moments over the vertices)."""

    axis: np.ndarray     # (3,)
    targets: np.ndarray  # (2,)


@dataclass(frozen=True)
class Constraints:
    """The constraint set of one solve: the volume V_t and, when held, the dimple position
    (``columns``: the two linear constraints' gradients, (n, 2), from the hold's axis)."""

    v_target: float
    hold: DimpleHold | None = None
    columns: np.ndarray | None = None

    @property
    def k(self) -> int:
        return 1 if self.hold is None else 3


@dataclass(frozen=True)
class Predictor:
    """The factorisation behind the last converged equilibrium ``x`` (at volume ``v_target``, k
    constraints), made at ``at`` (x itself, or the iterate one short Newton step behind it: the
    gradient-first check). ``solve`` is None where it is to be rebuilt (a checkpoint keeps ``at``
    only: ``refactor``)."""

    x: np.ndarray
    at: np.ndarray
    v_target: float
    k: int
    solve: Callable | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class Continuation:
    """What one solve hands the next along a deflation: the dimple hold (None: volume only), the
    last shift that made the tangent-space Hessian positive, the eigenvector guess of the saddle
    escapes, and the tangent predictor. A change of constraint set (``with_hold``) forgets the
    shift and the eigenvector guess, and the predictor unless both sets are volume-only."""

    hold: DimpleHold | None = None
    mu_pd: float | None = None
    eigvec: np.ndarray | None = None
    predictor: Predictor | None = None

    def with_hold(self, hold: DimpleHold | None) -> "Continuation":
        keep = hold is None and self.hold is None
        return Continuation(hold=hold, predictor=self.predictor if keep else None)

    def predictor_for(self, x: np.ndarray) -> Predictor | None:
        """The predictor when it was made at the equilibrium x for this constraint set, else None."""
        p = self.predictor
        k = 1 if self.hold is None else 3
        if p is None or p.k != k or p.x.shape != x.shape or not np.array_equal(p.x, x):
            return None
        return p

    def at_equilibrium(self, x: np.ndarray) -> "Continuation":
        """This continuation as stored with the equilibrium x (a deflation state): the predictor
        kept only when it is x's."""
        return replace(self, predictor=self.predictor_for(x))


@dataclass(frozen=True)
class _Linearisation:
    """Derivatives and stationarity at an iterate: constraint gradients G (n, k) and values c,
    multipliers, free residual r and its measure, the hold's and pins' reactions; with the
    Hessian (``a_data``: the Lagrangian's A = H_E - lambda H_V, ``scale``: mean |diag H_E|)
    unless gradient-only."""

    G: np.ndarray
    c: np.ndarray
    mult: np.ndarray
    r: np.ndarray
    res: float
    hold_force: float
    pin_reaction: float
    a_data: np.ndarray | None = None
    scale: float = 0.0

    @property
    def lam(self) -> float:
        return float(self.mult[0])

    @property
    def k(self) -> int:
        return self.G.shape[1]


@dataclass(frozen=True)
class _Progress:
    """What one Newton iteration hands the next within one attempt."""

    x: np.ndarray
    trust: float                  # saddle regime's trust radius (edges)
    mu_pd: float | None           # last shift that made the tangent-space Hessian positive
    eigvec: np.ndarray | None     # lowest tangent eigenvector guess
    escapes: int = 0
    damped: int = 0               # consecutive iterations in the regularised (saddle) regime
    reshifted: bool = False       # the shift was searched afresh after a failed line search
    # (solve, n_negative, x) of the factorisation behind a short full Newton step just taken from a
    # stable iterate: its end point is first checked with the gradient alone (module doc).
    behind: tuple | None = None
    flat: int = 0                 # consecutive iterations with a pair of faces folded flat
    n_neg: int | None = None      # last inertia read
    lin: _Linearisation | None = None  # last linearisation (for an unconverged report)
    # (solve, uses): the last unshifted factorisation with stable inertia, as the preconditioner of
    # the Krylov steps (krylov.py), and how many steps it has served. None: a factorisation is due.
    reuse: tuple | None = None


@dataclass(frozen=True)
class _End:
    """The attempt ends: with ``equilibrium`` (None: unconverged, given up) and, when converged
    on a stable state, the ``predictor`` for the next solve."""

    progress: _Progress
    equilibrium: Equilibrium | None = None
    predictor: Predictor | None = None


class NewtonSolver:
    """The per-mesh workspace of Newton (model, settings, gauge pins, vertex areas, KKT solvers
    with their fixed patterns, the stop check) and the work counters of all its solves
    (``counters``). Holds no state of a solve: what a solve carries to the next is the
    ``Continuation`` value that ``find_equilibrium`` takes and returns."""

    def __init__(self, model: ShellModel, settings: NewtonSettings = NewtonSettings(), stop_check=None):
        self.model = model
        self.settings = settings
        g = model.geometry
        self.pinned = gauge_dofs(g.x0)
        self.counters = WorkCounters()
        self._kkts = {}
        self.dof_area = np.repeat(g.vertex_areas(), 3)
        self._free_mask = np.ones(g.n_dof, dtype=bool)
        self._free_mask[self.pinned] = False
        self.h = g.mean_edge_length
        # Called at the start of every iteration and before each factorisation of a shift search;
        # raises KeyboardInterrupt on a requested stop (interrupt.py). None: never.
        self.stop_check = stop_check

    def kkt_for(self, k: int) -> KKTSolver:
        """The KKT solver of the bordered system with k constraints (pattern analysed once)."""
        if k not in self._kkts:
            pattern = BorderedPattern(self.model.hess_indptr, self.model.hess_indices, self.pinned, k=k)
            self._kkts[k] = KKTSolver(pattern, self.settings.backend, counters=self.counters)
        return self._kkts[k]

    @property
    def kkt(self) -> KKTSolver:
        """The volume-only KKT solver."""
        return self.kkt_for(1)

    def check_stop(self):
        if self.stop_check is not None:
            self.stop_check()

    # -- constraints -------------------------------------------------------------------------
    def hold_columns(self, axis: np.ndarray) -> np.ndarray:
        """C (n, 2): the gradients of the two dimple-position constraints for this axis."""
        g = self.model.geometry
        x0, A = g.x0, g.vertex_areas()
        _, e1, e2 = axis_frame(axis)
        cols = []
        for e in (e1, e2):
            w = A * (x0 @ e)
            m = (w[:, None] * x0).sum(0) / A.sum()  # the centroid term, translation invariance
            cols.append((w[:, None] * x0 - A[:, None] * m[None, :]).ravel())
        return np.column_stack(cols)

    def hold_at(self, x: np.ndarray, axis: np.ndarray) -> DimpleHold:
        """The dimple hold about ``axis`` anchored at x (module doc)."""
        axis = np.array(axis, dtype=float)
        return DimpleHold(axis, self.hold_columns(axis).T @ x.ravel())

    def constraints(self, v_target: float, hold: DimpleHold | None) -> Constraints:
        return Constraints(v_target, hold, None if hold is None else self.hold_columns(hold.axis))

    def _constraint_values(self, x, V, gV, cons: Constraints):
        """Gradients G (n, k) and values c (k,) of the constraints at x."""
        if cons.hold is None:
            return gV[:, None], np.array([V - cons.v_target])
        C = cons.columns
        return np.column_stack([gV, C]), np.concatenate([[V - cons.v_target], C.T @ x.ravel() - cons.hold.targets])

    def project(self, x: np.ndarray, v_target: float, hold: DimpleHold | None = None) -> np.ndarray:
        """Onto the constraints (volume, and the dimple position when held): Gauss-Newton
        along their gradients."""
        return self._project(x, self.constraints(v_target, hold))

    def _project(self, x, cons: Constraints):
        iterations = self.settings.project_iterations
        if cons.hold is None:
            return self.model.project_volume(x, cons.v_target, iterations)
        for _ in range(iterations):
            V, gV = self.model.volume_gradient(x)
            G, c = self._constraint_values(x, V, gV, cons)
            x = x - (G @ np.linalg.solve(G.T @ G, c)).reshape(x.shape)
        return x

    # -- linearisation and convergence ---------------------------------------------------------
    def residual(self, r: np.ndarray) -> float:
        return float((np.abs(r) / self.dof_area).max()) / self.model.material.landau_pressure

    def linearise(self, x: np.ndarray, cons: Constraints, hessian: bool = True) -> _Linearisation:
        """Derivatives at x (timed) and the stationarity they give (``_stationarity``)."""
        t0 = time.perf_counter()
        E, gE, V, gV1, HE, HV = self.model.derivatives(x, hessian=hessian)
        self.counters.derivative_seconds += time.perf_counter() - t0
        lin = self._stationarity(x, gE, V, gV1, cons)
        if not hessian:
            return lin
        return replace(lin, a_data=HE.data - lin.lam * HV.data, scale=float(np.abs(HE.diagonal()).mean()))

    def _stationarity(self, x, gE, V, gV1, cons: Constraints) -> _Linearisation:
        """Multipliers by least squares on the free DOFs, the free residual, and the dimple hold's
        and pins' reactions."""
        gV, c = self._constraint_values(x, V, gV1, cons)
        free = self._free_mask
        mult = np.linalg.lstsq(gV[free], gE[free], rcond=None)[0]
        r_all = gE - gV @ mult
        r = self._free(r_all)
        if gV.shape[1] == 1:
            # All DOFs: the gauge reactions vanish at equilibrium.
            return _Linearisation(gV, c, mult, r, self.residual(r_all), 0.0, 0.0)
        # The dimple constraints are not rotation invariant: the pins take the torque of their
        # reaction, a few concentrated vertex forces (reported as pin_reaction).
        return _Linearisation(gV, c, mult, r, self.residual(r), self.residual(gV[:, 1:] @ mult[1:]),
                              self.residual(r_all - r))

    def converged(self, lin: _Linearisation) -> bool:
        s, c = self.settings, lin.c
        return bool(lin.res < s.gtol and abs(c[0]) < s.vtol * self.model.volume0 and np.all(np.abs(c[1:]) < s.vtol))

    def _free(self, v):
        v = v.copy()
        v[self.pinned] = 0.0
        return v

    def _energy_at_volume(self, x, cons: Constraints):
        xp = self._project(x, cons)
        return self.model.energy(xp), xp

    # -- factorisations ------------------------------------------------------------------------
    def inertia(self, lin: _Linearisation):
        """Unshifted factorisation and its inertia (solve, n_negative), with the neutral tolerance:
        tangent modes softer than neutral_rel x scale (the dimple sliding over the discrete
        sphere, ~1e-6 of the stiffness scale) do not make a state unstable."""
        kkt = self.kkt_for(lin.k)
        solve, n_neg = kkt.factor(lin.a_data, lin.G, 0.0)
        if n_neg is not None and n_neg > lin.k:
            _, n_neg_tol = kkt.factor(lin.a_data, lin.G, self.settings.neutral_rel * lin.scale)
            if n_neg_tol == lin.k:
                n_neg = lin.k
        return solve, n_neg

    def positive_shift(self, lin: _Linearisation, mu0: float, mu_pd: float | None):
        """Smallest tried shift mu >= mu0 with stable inertia, from the last one ``mu_pd``
        (settings: shift search). Returns (solve, mu, the new last shift)."""
        s = self.settings
        kkt = self.kkt_for(lin.k)
        mu = max(mu0, mu_pd / s.shift_restart_divisor) if mu_pd else s.shift_start * lin.scale
        for _ in range(s.shift_tries):
            self.check_stop()  # up to 30 factorisations: minutes at 10,242 vertices under load
            solve, n_neg = kkt.factor(lin.a_data, lin.G, mu)
            if n_neg == lin.k:
                return solve, mu, mu
            mu *= s.shift_growth
        return solve, mu, mu_pd

    def _matrix(self, a_data):
        """A with the pinned DOFs decoupled (unit diagonal), as in the bordered system."""
        g = self.model.geometry
        A = sp.csc_matrix((a_data, self.model.hess_indices, self.model.hess_indptr), shape=(g.n_dof, g.n_dof)).tolil()
        A[self.pinned, :] = 0.0
        A[:, self.pinned] = 0.0
        for k in self.pinned:
            A[k, k] = 1.0
        return A.tocsc()

    def lowest_tangent_mode(self, lin: _Linearisation, rng, mu_pd, eigvec):
        """Lowest tangent-space eigenpair by LOBPCG, preconditioned by a positive shifted
        factorisation. Returns (w, v (n/3, 3), the new last shift, the new eigenvector guess)."""
        solve, _, mu_pd = self.positive_shift(lin, self.settings.shift_start * lin.scale, mu_pd)
        n = self.model.n_dof
        zeros = np.zeros(lin.k)
        t0 = time.perf_counter()
        C = lin.G.copy()
        C[self.pinned] = 0.0
        w, v = lowest_projected_eigenpair(self._matrix(lin.a_data), C,
                                          lambda u: solve(np.concatenate([u, zeros]))[:n], rng, v0=eigvec)
        self.counters.eig_seconds += time.perf_counter() - t0
        self.counters.eig_checks += 1
        return w, v.reshape(n // 3, 3), mu_pd, v

    # -- steps ---------------------------------------------------------------------------------
    def _escape(self, x, v, cons: Constraints, e_ref):
        """Leave a saddle along the eigenvector v: both signs, a few amplitudes."""
        v = v / np.linalg.norm(v, axis=1).max()
        best_e, best_x = e_ref, None
        for amp in self.settings.escape_amplitudes:
            for sign in (1.0, -1.0):
                e, xp = self._energy_at_volume(x + sign * amp * self.h * v, cons)
                if e < best_e:
                    best_e, best_x = e, xp
        return best_x

    def kick(self, x, lin: _Linearisation, cons: Constraints, rng, mu_pd, eigvec):
        """Lowest tangent eigenvector, then the escape along it. Returns (new x or None when no
        lower energy was found, the new last shift, the new eigenvector guess)."""
        w, v, mu_pd, eigvec = self.lowest_tangent_mode(lin, rng, mu_pd, eigvec)
        log.debug("escape: lowest tangent eigenvalue %.3g (scale %.3g)", w, lin.scale)
        return self._escape(x, v, cons, self.model.energy(x)), mu_pd, eigvec

    def _damped_step(self, x, d, cons: Constraints, trust):
        """Backtracking line search on the energy at imposed volume, with a trust radius on
        vertex displacements (edge lengths) that grows after clean steps."""
        s = self.settings
        e_ref, _ = self._energy_at_volume(x, cons)
        step = np.linalg.norm(d, axis=1).max()
        alpha = min(1.0, trust * self.h / step) if step > 0 else 1.0
        for k in range(s.line_search_halvings):
            e_try, x_try = self._energy_at_volume(x + alpha * d, cons)
            if e_try < e_ref:
                break
            alpha *= 0.5
        else:
            return x, max(s.trust_min_edges, trust / 2.0), False
        if k == 0 and alpha < 1.0:
            trust = min(s.max_step_edges * s.trust_max_factor, trust * 2.0)
        elif k > 0:
            trust = max(s.trust_min_edges, trust / 2.0)
        return x_try, trust, True

    def solve(self, x: np.ndarray, v_target: float, rng: np.random.Generator, *,
              max_iter: int | None = None, stop_on_saddle: bool = False) -> Equilibrium:
        """One volume-only equilibrium from a fresh continuation (``find_equilibrium``)."""
        return find_equilibrium(self, x, v_target, Continuation(), rng, max_iter=max_iter,
                                stop_on_saddle=stop_on_saddle)[0]


# -- continuation ---------------------------------------------------------------------------------
def tangent_predictor(solver: NewtonSolver, continuation: Continuation, x: np.ndarray,
                      v_new: float) -> np.ndarray | None:
    """First-order continuation from the last converged equilibrium x (at V_t) to V_t = v_new:
    dx from the bordered system already factorised there, K [dx; dm] = [0; v_new - V_t; 0],
    i.e. the equilibrium branch's tangent dx/dV times the volume change (exact to first
    order, unlike a secant through the last two equilibria). None when unavailable."""
    p = continuation.predictor_for(x)
    if p is None or p.solve is None:
        return None  # factorised at another state
    n = solver.model.n_dof
    rhs = np.zeros(n + p.k)
    rhs[n] = v_new - p.v_target
    d = p.solve(rhs)[:n]
    if not np.all(np.isfinite(d)):
        return None
    return x + d.reshape(x.shape)


def refactor(solver: NewtonSolver, continuation: Continuation, x: np.ndarray, v_target: float,
             at: np.ndarray | None = None) -> Continuation:
    """The continuation with the tangent predictor for the equilibrium x (volume ``v_target``)
    rebuilt: the bordered Hessian factorised at ``at`` (default x; where the interrupted run had
    made it, ``Predictor.at``), with the multiplier read there as in ``find_equilibrium``. A
    resumed run rebuilds what the interrupted one held in memory."""
    at = x if at is None else np.asarray(at, float)
    cons = solver.constraints(v_target, continuation.hold)
    lin = solver.linearise(at, cons)
    solve, _ = solver.kkt_for(lin.k).factor(lin.a_data, lin.G, 0.0)
    return replace(continuation, predictor=Predictor(x, at, v_target, lin.k, solve))


# -- the Newton iteration, step by step -------------------------------------------------------------
def find_equilibrium(solver: NewtonSolver, x: np.ndarray, v_target: float, continuation: Continuation,
                     rng: np.random.Generator, *, max_iter: int | None = None,
                     stop_on_saddle: bool = False) -> tuple[Equilibrium, Continuation]:
    """Equilibrium at V = v_target (and the dimple position, when ``continuation.hold``) from x;
    returns it with the continuation for the next solve. ``stop_on_saddle``: give up as soon as
    the tangent-space Hessian is indefinite (used on the spherical branch, whose loss of
    stability is the first buckling). An unconverged attempt leaves no shift behind (a failed
    attempt's, x4 per failed shortcut step and up to 6^30 x per inertia search, must not seed the
    next one's: in table runs every retry after a divergence then stopped at iteration 2, a
    vanishing step; docs/solver.md, test_newton)."""
    s = solver.settings
    max_iter = s.max_iter if max_iter is None else max_iter
    cons = solver.constraints(v_target, continuation.hold)
    p = _Progress(x=x, trust=s.max_step_edges, mu_pd=continuation.mu_pd, eigvec=continuation.eigvec,
                  reuse=_reusable(solver, continuation.predictor, cons.k))
    for it in range(1, max_iter + 1):
        solver.check_stop()
        out = _iteration(solver, p, cons, rng, it, stop_on_saddle)
        if isinstance(out, _Progress):
            p = out
            continue
        p = out.progress
        if out.equilibrium is not None:
            solver.counters.iterations += out.equilibrium.iterations
            return out.equilibrium, Continuation(continuation.hold, p.mu_pd, p.eigvec,
                                                 out.predictor or continuation.predictor)
        break
    solver.counters.iterations += it
    lin = p.lin
    eq = Equilibrium(p.x, lin.lam, False, None, p.n_neg, it, p.escapes, lin.res, lin.hold_force, lin.pin_reaction)
    return eq, Continuation(continuation.hold, None, p.eigvec, continuation.predictor)


def _equilibrium(p: _Progress, lin: _Linearisation, converged: bool, stable, n_neg, it: int) -> Equilibrium:
    return Equilibrium(p.x, lin.lam, converged, stable, n_neg, it, p.escapes, lin.res, lin.hold_force,
                       lin.pin_reaction)


def _iteration(solver: NewtonSolver, p: _Progress, cons: Constraints, rng, it: int, stop_on_saddle: bool):
    """One Newton iteration: the next _Progress, or the _End of the attempt."""
    s = solver.settings
    if p.behind is not None:
        end = _gradient_first(solver, p, cons, it)
        if end is not None:
            return end
        p = replace(p, behind=None)
    lin = solver.linearise(p.x, cons)
    p = replace(p, lin=lin)
    if lin.res > s.local_residual:
        p = _count_flat(solver, p)
        if p.flat >= s.flat_fold_iterations:
            return _End(p)
    converged = solver.converged(lin)
    if p.reuse is not None and lin.res >= s.local_residual and not stop_on_saddle and not p.damped:
        q = _krylov_step(solver, p, lin, cons, it)
        if q is not None:
            return q
        p = replace(p, reuse=None)
    if p.damped and p.damped % s.recheck_every and lin.res > s.local_residual and p.mu_pd:
        q = _shifted_shortcut(solver, p, lin, cons, it)
        if q is not None:
            return q
    solve, n_neg = solver.inertia(lin)
    p = replace(p, n_neg=n_neg, reuse=(solve, 0) if s.krylov and n_neg == lin.k else None)
    if n_neg is None and converged:
        # No inertia from the fallback: probe the lowest tangent-space eigenvalue.
        w, _, mu_pd, eigvec = solver.lowest_tangent_mode(lin, rng, p.mu_pd, p.eigvec)
        n_neg = lin.k if w > -s.eigen_stable_rel * lin.scale else lin.k + 1
        p = replace(p, n_neg=n_neg, mu_pd=mu_pd, eigvec=eigvec)
    saddle = n_neg is not None and n_neg > lin.k
    if saddle and stop_on_saddle:
        return _End(p, _equilibrium(p, lin, False, False, n_neg, it))
    if converged and not saddle:
        stable = n_neg == lin.k if n_neg is not None else None
        return _End(p, _equilibrium(p, lin, True, stable, n_neg, it), Predictor(p.x, p.x, cons.v_target, lin.k, solve))
    if saddle and converged:
        return _escape_saddle(solver, p, lin, cons, rng, it)
    if saddle and p.damped >= s.escape_every and p.damped % s.escape_every == 0 and p.escapes < s.max_escapes:
        # Stuck near an unstable branch (e.g. the bowl at the second buckling): kick along the
        # lowest tangent eigenvector instead of creeping with shifted steps.
        xn, mu_pd, eigvec = solver.kick(p.x, lin, cons, rng, p.mu_pd, p.eigvec)
        p = replace(p, damped=p.damped + 1, mu_pd=mu_pd, eigvec=eigvec)
        if xn is not None:
            solver.counters.escapes += 1
            return replace(p, x=xn, escapes=p.escapes + 1)
    return _descend(solver, p, lin, cons, solve, saddle, stop_on_saddle, it)


def _gradient_first(solver: NewtonSolver, p: _Progress, cons: Constraints, it: int) -> _End | None:
    """After a short full Newton step from a stable iterate: the new point checked with the
    gradient alone; converged, it keeps the inertia of the factorisation behind that step
    (module doc), which also serves the tangent predictor. None: not converged."""
    solve_b, n_neg_b, x_b = p.behind
    lin = solver.linearise(p.x, cons, hessian=False)
    solver.counters.gradient_checks += 1
    if not solver.converged(lin):
        return None
    return _End(p, _equilibrium(p, lin, True, n_neg_b == lin.k, n_neg_b, it - 1),
                Predictor(p.x, x_b, cons.v_target, lin.k, solve_b))


def _reusable(solver: NewtonSolver, predictor: Predictor | None, k: int) -> tuple | None:
    """The last equilibrium's factorisation as the first preconditioner of a solve (Krylov steps),
    when it is for the same constraint set and PARDISO still holds it."""
    if not solver.settings.krylov or predictor is None or predictor.solve is None or predictor.k != k:
        return None
    return (predictor.solve, 0) if getattr(predictor.solve, "is_current", lambda: False)() else None


def _krylov_step(solver: NewtonSolver, p: _Progress, lin: _Linearisation, cons: Constraints,
                 it: int) -> _Progress | None:
    """The Newton step of a stable iterate by GMRES on the bordered system at x, preconditioned by
    an earlier factorisation (``p.reuse``; krylov.py), taken as ``_descend`` takes a stable
    iterate's step (full and unchecked in the local regime when short, else backtracked). None
    (a fresh factorisation follows in this iteration): the factorisation has served
    krylov_max_reuse steps or PARDISO no longer holds it, GMRES did not reach krylov_rtol within
    krylov_max_iter, or the line search found no descent."""
    s, c = solver.settings, solver.counters
    solve, uses = p.reuse
    if uses >= s.krylov_max_reuse or not getattr(solve, "is_current", lambda: False)():
        return None
    t0 = time.perf_counter()
    K = solver.kkt_for(lin.k).pattern.assemble_upper(lin.a_data, lin.G, 0.0)
    out = krylov.gmres(krylov.symmetric_matvec(K), solve.precondition, np.concatenate([-lin.r, -lin.c]),
                       s.krylov_rtol, s.krylov_max_iter)
    c.krylov_solves += 1
    c.krylov_iterations += out.iterations
    c.krylov_seconds += time.perf_counter() - t0
    d = out.x[:solver.model.n_dof].reshape(p.x.shape)
    if not out.converged or not np.all(np.isfinite(d)):
        log.debug("it %d res %.2e krylov: %d iterations, residual %.2e: refactorise", it, lin.res, out.iterations,
                  out.rel_residual)
        c.krylov_fallbacks += 1
        return None
    reuse = (solve, uses + 1)
    d_max = np.linalg.norm(d, axis=1).max()
    x_new, _, ok = solver._damped_step(p.x, d, cons, s.stable_step_edges)
    log.debug("it %d res %.2e krylov %d its, step %.3g edges, ok %s", it, lin.res, out.iterations,
              d_max / solver.h, ok)
    if not ok:
        c.krylov_fallbacks += 1
        return None
    return replace(p, x=x_new, reuse=reuse, reshifted=False)


def _count_flat(solver: NewtonSolver, p: _Progress) -> _Progress:
    """Away from the local regime: count consecutive iterations with a pair of faces folded flat
    (settings); the attempt ends at flat_fold_iterations."""
    g = solver.model.geometry
    theta_max = np.degrees(hinge_angles(p.x, g.faces, g.opposite).max())
    flat = p.flat + 1 if theta_max > solver.settings.flat_fold_deg else 0
    if flat >= solver.settings.flat_fold_iterations:
        log.info("attempt stopped: faces folded flat (hinge angle %.2f deg) for %d iterations, "
                 "residual %.3g", theta_max, flat, p.lin.res)
    return replace(p, flat=flat)


def _newton_direction(solver: NewtonSolver, solve, lin: _Linearisation, shape) -> np.ndarray:
    n = solver.model.n_dof
    return solve(np.concatenate([-lin.r, -lin.c]))[:n].reshape(shape)


def _shifted_shortcut(solver: NewtonSolver, p: _Progress, lin: _Linearisation, cons: Constraints,
                      it: int) -> _Progress | None:
    """Far from equilibrium in the regularised regime: the step straight from the last shift's
    factorisation (the unshifted inertia is re-checked every recheck_every-th iteration). None
    when that shift no longer gives the right inertia."""
    s = solver.settings
    solve, n_neg_mu = solver.kkt_for(lin.k).factor(lin.a_data, lin.G, p.mu_pd)
    if n_neg_mu != lin.k:
        return None
    d = _newton_direction(solver, solve, lin, p.x.shape)
    x, trust, ok = solver._damped_step(p.x, d, cons, p.trust)
    log.debug("it %d res %.2e damped mu %.3g trust %.2f ok %s", it, lin.res, p.mu_pd, trust, ok)
    mu_pd = p.mu_pd / s.shift_relax if ok else p.mu_pd * s.shift_penalty
    return replace(p, x=x, trust=trust, damped=p.damped + 1, mu_pd=mu_pd)


def _escape_saddle(solver: NewtonSolver, p: _Progress, lin: _Linearisation, cons: Constraints, rng,
                   it: int):
    """A converged saddle: left along its lowest tangent eigenvector; one that no tried amplitude
    leaves (a marginal mode), or after max_escapes, is reported as a converged saddle."""
    if p.escapes < solver.settings.max_escapes:
        xn, mu_pd, eigvec = solver.kick(p.x, lin, cons, rng, p.mu_pd, p.eigvec)
        p = replace(p, mu_pd=mu_pd, eigvec=eigvec)
    else:
        xn = None
    if xn is None:
        return _End(p, _equilibrium(p, lin, True, False, p.n_neg, it))
    solver.counters.escapes += 1
    return replace(p, x=xn, escapes=p.escapes + 1)


def _descend(solver: NewtonSolver, p: _Progress, lin: _Linearisation, cons: Constraints, solve,
             saddle: bool, stop_on_saddle: bool, it: int):
    """The step from a non-converged iterate: on a saddle the shifted (regularised) Newton step
    with a trust radius; on a stable iterate the full Newton step in the local regime (short
    enough to take unchecked), else the Newton direction with backtracking."""
    s = solver.settings
    mu = 0.0
    inherited = False
    if saddle:
        inherited = p.mu_pd is not None
        solve, mu, mu_pd = solver.positive_shift(lin, 0.0, p.mu_pd)
        p = replace(p, mu_pd=mu_pd, damped=p.damped + 1)
    else:
        p = replace(p, damped=0)
    d = _newton_direction(solver, solve, lin, p.x.shape)
    if not np.all(np.isfinite(d)):
        return _End(p)
    d_max = np.linalg.norm(d, axis=1).max()
    unchecked = d_max <= s.unchecked_step_edges * solver.h
    if not saddle and lin.res < s.local_residual and unchecked:
        return _full_step(solver, p, d, d_max, solve, stop_on_saddle)
    # Positive on the tangent space: the Newton step is a descent direction; only a generous cap
    # and backtracking. Saddles: trust-radius steps.
    x_new, trust_new, ok = solver._damped_step(p.x, d, cons, p.trust if saddle else s.stable_step_edges)
    if saddle:
        p = replace(p, trust=trust_new)
    log.debug("it %d res %.2e saddle %s n_neg %s mu %.3g trust %.2f ok %s", it, lin.res, saddle, p.n_neg, mu,
              p.trust, ok)
    if ok:
        return replace(p, x=x_new, reshifted=False)
    if not saddle:
        if unchecked:
            return replace(p, x=p.x + d)  # no measurable descent: the energy change is at round-off level
        # A long step with no descent although the tangent inertia is right (a near-singular
        # factorisation, likely; not established). Until 0.7.2 it was taken unchecked: at fvk 86390
        # a 6.1-edge one preceded an energy of 5.8e4 (from ~200) and a degenerate mesh
        # (docs/solver.md "Folded faces"); until 0.9.0 it ended the attempt.
        return _shortened_step(solver, p, lin, cons, d_max)
    if inherited and not p.reshifted:
        # The shift search started from a carried-over shift (earlier iterations, or an earlier
        # attempt's divergence) that can be orders too large: the step is then below the energy's
        # round-off and no backtracking finds descent. Search the shift afresh once before giving
        # up (at most once per successful step).
        return replace(p, mu_pd=None, reshifted=True)
    return _End(p)


def _shortened_step(solver: NewtonSolver, p: _Progress, lin: _Linearisation, cons: Constraints, d_max):
    """A stable iterate whose long Newton step (``d_max``) found no descent: the step of A + mu I
    instead (Levenberg-Marquardt), mu from shift_start x the stiffness scale up by shift_growth
    until the tangent inertia is right and the step moves no vertex more than
    unchecked_step_edges, with backtracking; the attempt ends when that finds no descent either.
    Measured (docs/solver.md "Deep equilibria"): the benchmark's step to dV/V 0.745 met a 1.28-edge
    Newton step with no descent at iteration 5 and was retried at half the volume step; with the
    shortened step (mu 1e-6 x scale, 0.31 edge) it converged in 24 iterations."""
    s = solver.settings
    mu = s.shift_start * lin.scale
    for _ in range(s.shift_tries):
        solver.check_stop()
        solve, n_neg = solver.kkt_for(lin.k).factor(lin.a_data, lin.G, mu)
        d = _newton_direction(solver, solve, lin, p.x.shape)
        if n_neg == lin.k and np.linalg.norm(d, axis=1).max() <= s.unchecked_step_edges * solver.h:
            break
        mu *= s.shift_growth
    else:
        return _End(p)
    x_new, _, ok = solver._damped_step(p.x, d, cons, s.stable_step_edges)
    log.info("no descent along a %.3g-edge Newton step (residual %.2e): shifted step (mu %.3g x scale), "
             "descent %s", d_max / solver.h, lin.res, mu / lin.scale, ok)
    return replace(p, x=x_new, reshifted=False) if ok else _End(p)


def _full_step(solver: NewtonSolver, p: _Progress, d, d_max, solve, stop_on_saddle: bool) -> _Progress:
    """Local Newton regime: the full step (quadratic convergence). After a short one (not on the
    spherical branch, whose loss of stability is the first buckling, read exactly where it
    happens) the next iteration first checks the gradient alone, keeping this inertia."""
    s = solver.settings
    short = d_max < s.gradient_first_max_step * solver.h
    behind = None
    if p.n_neg is not None and s.check_gradient_first and not stop_on_saddle and short:
        behind = (solve, p.n_neg, p.x)
    return replace(p, x=p.x + d, behind=behind)
