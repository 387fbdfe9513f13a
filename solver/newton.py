"""Equilibrium at imposed volume: sparse Newton on the bordered (KKT) system.

Minimise E(x) subject to V(x) = V_t. Stationarity: grad E = lambda grad V, with
lambda = dE/dV = -DeltaP (DeltaP = P_ext - P_int, SPEC 2). Each iteration solves the
bordered system of linalg.py with the exact Hessian A = H_E - lambda H_V (membrane stress
stiffness and pressure term included); its inertia tells whether A is positive on the
constraint's tangent space. Where it is not, the step is regularised (A + mu I, mu raised
until the inertia is right) so that it descends, with a backtracking line search on the
energy at imposed volume and a cap on vertex displacements. A converged saddle (inertia
> 1) is left along its lowest tangent-space eigenvector (escape). Convergence: projected
force density max_i |r_i| / A_i < gtol * DeltaP_Landau and |V - V_t| < vtol V_0. An
unconverged state is reported as such, never recorded as an equilibrium.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .linalg import BorderedPattern, KKTSolver, lowest_projected_eigenpair
from .mesh import gauge_dofs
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


@dataclass
class Equilibrium:
    x: np.ndarray
    lam: float                   # dE/dV = -DeltaP
    converged: bool
    stable: bool | None          # None: not determined
    n_negative: int | None       # negative pivots of the bordered matrix (1 when stable)
    iterations: int
    escapes: int
    residual: float              # projected force density / DeltaP_Landau


class NewtonSolver:
    """Reused across the equilibria of one deflation (pattern, factorisation workspace,
    vertex areas, counters for the benchmark)."""

    def __init__(self, model: ShellModel, settings: NewtonSettings = NewtonSettings()):
        self.model = model
        self.settings = settings
        g = model.geometry
        self.pinned = gauge_dofs(g.x0)
        self.kkt = KKTSolver(BorderedPattern(g.hess_indptr, g.hess_indices, self.pinned), settings.backend)
        self.dof_area = np.repeat(g.vertex_areas(), 3)
        self.h = g.mean_edge_length
        self._mu_pd = None     # last shift that made the tangent-space Hessian positive
        self._eigvec = None
        self.iterations = 0
        self.escapes = 0
        self.eig_seconds = 0.0
        self.eig_checks = 0
        self.derivative_seconds = 0.0

    def residual(self, r: np.ndarray) -> float:
        return float((np.abs(r) / self.dof_area).max()) / self.model.material.landau_pressure

    def _energy_at_volume(self, x, v_target):
        xp = self.model.project_volume(x, v_target)
        return self.model.energy(xp), xp

    def _matrix(self, a_data):
        """A with the pinned DOFs decoupled (unit diagonal), as in the bordered system."""
        g = self.model.geometry
        A = sp.csc_matrix((a_data, g.hess_indices, g.hess_indptr), shape=(g.n_dof, g.n_dof)).tolil()
        A[self.pinned, :] = 0.0
        A[:, self.pinned] = 0.0
        for k in self.pinned:
            A[k, k] = 1.0
        return A.tocsc()

    def _positive_shift(self, a_data, gV, mu0, scale):
        """Smallest tried mu >= mu0 with inertia 1; returns (solve, mu)."""
        mu = max(mu0, self._mu_pd / 4.0) if self._mu_pd else 1e-6 * scale
        for _ in range(30):
            solve, n_neg = self.kkt.factor(a_data, gV, mu)
            if n_neg == 1:
                self._mu_pd = mu
                return solve, mu
            mu *= 6.0
        return solve, mu

    def _lowest(self, x, a_data, gV, rng, precondition):
        t0 = time.perf_counter()
        n = self.model.n_dof
        C = self._free(gV)[:, None]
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
        return lambda v: solve(np.concatenate([v, [0.0]]))[:n]

    def solve(self, x: np.ndarray, v_target: float, rng: np.random.Generator, *,
              max_iter: int | None = None, stop_on_saddle: bool = False) -> Equilibrium:
        """Equilibrium at V = v_target from x. ``stop_on_saddle``: give up as soon as the
        tangent-space Hessian is indefinite (used on the spherical branch, whose loss of
        stability is the first buckling)."""
        s = self.settings
        max_iter = s.max_iter if max_iter is None else max_iter
        model = self.model
        n = model.n_dof
        V0 = model.volume0
        escapes = 0
        res = np.inf
        lam = 0.0
        n_neg = None
        trust = s.max_step_edges
        damped = 0  # consecutive iterations in the regularised (saddle) regime
        for it in range(1, max_iter + 1):
            t0 = time.perf_counter()
            E, gE, V, gV, HE, HV = model.derivatives(x)
            self.derivative_seconds += time.perf_counter() - t0
            lam = float(gE @ gV / (gV @ gV))
            r = gE - lam * gV
            res = self.residual(r)  # all DOFs: the gauge reactions vanish at equilibrium
            r = self._free(r)
            c = V - v_target
            a_data = HE.data - lam * HV.data
            scale = float(np.abs(HE.diagonal()).mean())
            if damped and damped % 4 and res > 1e-2 and self._mu_pd:
                # Far from equilibrium in the regularised regime: go straight to the shifted
                # factorisation (the unshifted inertia is re-checked every 4th iteration).
                solve, n_neg_mu = self.kkt.factor(a_data, gV, self._mu_pd)
                if n_neg_mu == 1:
                    damped += 1
                    d = solve(np.concatenate([-r, [-c]]))[:n].reshape(x.shape)
                    x, trust, ok = self._damped_step(x, d, v_target, trust)
                    log.debug("it %d res %.2e damped mu %.3g trust %.2f ok %s", it, res, self._mu_pd, trust, ok)
                    if ok:
                        self._mu_pd /= 1.5
                        continue
                    self._mu_pd *= 4.0
                    continue
            solve, n_neg = self.kkt.factor(a_data, gV, 0.0)
            if n_neg is not None and n_neg > 1:
                # Neutral tolerance: tangent modes softer than neutral_rel * scale (the dimple
                # sliding over the discrete sphere, ~1e-6 of the stiffness scale) do not make
                # a state unstable; recount with that shift.
                _, n_neg_tol = self.kkt.factor(a_data, gV, s.neutral_rel * scale)
                if n_neg_tol == 1:
                    n_neg = 1
            converged = res < s.gtol and abs(c) < s.vtol * V0
            if n_neg is None and converged:
                # No inertia from the fallback: probe the lowest tangent-space eigenvalue.
                w, v = self._lowest(x, a_data, gV, rng, self._tangent_preconditioner(a_data, gV, scale))
                n_neg = 1 if w > -1e-6 * scale else 2
            saddle = n_neg is not None and n_neg > 1
            if saddle and stop_on_saddle:
                self.iterations += it
                return Equilibrium(x, lam, False, False, n_neg, it, escapes, res)
            if converged and not saddle:
                self.iterations += it
                return Equilibrium(x, lam, True, n_neg == 1 if n_neg is not None else None, n_neg, it, escapes, res)
            if saddle and converged:
                xn = self._kick(x, a_data, gV, v_target, rng, scale) if escapes < s.max_escapes else None
                if xn is None:
                    # A saddle no tried amplitude leaves (marginal mode): report it as such.
                    self.iterations += it
                    return Equilibrium(x, lam, True, False, n_neg, it, escapes, res)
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
                solve, mu = self._positive_shift(a_data, gV, 0.0, scale)
                damped += 1
            else:
                damped = 0
            d = solve(np.concatenate([-r, [-c]]))[:n].reshape(x.shape)
            if not np.all(np.isfinite(d)):
                break
            if not saddle and res < 1e-2:
                x = x + d  # local Newton regime: full steps, quadratic convergence
                continue
            # Positive on the tangent space: the Newton step is a descent direction; only a
            # generous cap (8 edges) and backtracking. Saddles: trust-radius steps.
            x_new, trust_new, ok = self._damped_step(x, d, v_target, trust if saddle else 8.0)
            if saddle:
                trust = trust_new
            log.debug("it %d res %.2e saddle %s n_neg %s mu %.3g trust %.2f ok %s", it, res, saddle, n_neg, mu, trust, ok)
            if not ok:
                if not saddle:
                    x = x + d  # no measurable descent: the energy change is at roundoff level
                    continue
                break
            x = x_new
        self.iterations += it
        return Equilibrium(x, lam, False, None, n_neg, it, escapes, res)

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
