"""Sparse symmetric-indefinite solves of the bordered (KKT) system of a Newton step.

At imposed volume the Newton step solves
    [ A + mu I   G ] [dx]   [ -r ]
    [ G^T        0 ] [ m] = [ -c ]
with A = H_E - lambda H_V the exact Hessian of the Lagrangian and G the k constraint
gradients (the volume's, and after buckling two linear ones that hold the dimple in place).
A is indefinite on stable states after buckling (the volume constraint stabilises them),
so the whole bordered matrix is factorised by a symmetric-indefinite sparse LDL^T with
pivoting: MKL PARDISO (pypardiso, mtype -2). By Sylvester's law of inertia its number of
negative pivots is k + the number of negative eigenvalues of A on the constraints' tangent
space: exactly k on a stable equilibrium, more on a saddle. Without pypardiso, scipy's
SuperLU solves the same system (slower) and reports no inertia (None); stability is then checked by LOBPCG.
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from dataclasses import asdict, dataclass, fields

import numpy as np
import scipy.sparse as sp

log = logging.getLogger(__name__)

# MKL's conditional numerical reproducibility. Without it PARDISO's threaded factorisation is not
# bitwise repeatable (measured: the same KKT solve, 2,562 vertices, two threads, differed by 8.5e-16
# between calls in 8 of 8 processes, in 2 of 4 with MKL_DYNAMIC=FALSE, in 0 of 14 with MKL_CBWR set
# to any value), and a relaxation from far away (a fold probe's sharp crease) can then end on another
# branch: the likely cause of a fold-probe test failing in 1 of 5 full test runs. With it a seeded run
# is repeatable on one machine, and a factorisation at 10,242 vertices was not slower (1.23-1.42 s
# against 1.47-1.78 s, two other processes beside). Set before MKL loads; a user's own value is kept
# and recorded in the run summary (simulate.versions).
os.environ.setdefault("MKL_CBWR", "AUTO")

try:  # optional fast path (MKL)
    import pypardiso

    HAVE_PARDISO = True
except ImportError:  # pragma: no cover - depends on the install
    HAVE_PARDISO = False


# PARDISO's input parameters (MKL's 1-based iparm numbers), mtype -2. iparm(1) = 1 makes PARDISO
# read the others: with iparm(1) = 0 it silently replaces all of them by its defaults (so until
# solver 0.9.0 the scaling, matching and 4 refinement steps set here were never used; what ran was
# the defaults, which are kept below except iparm(8)). iparm(2) = 3: parallel nested dissection
# (METIS); iparm(10) = 8: pivots perturbed at 1e-8; iparm(11) = iparm(13) = 0: no scaling or
# weighted matching (measured on a buckled 10,242-vertex system with 3 constraint rows: no
# perturbed pivot and solution residual 8e-12 without them; docs/solver.md); iparm(21) = 1:
# Bunch-Kaufman 1x1/2x2 pivoting. iparm(8) = 0: no iterative refinement (the default is 2 steps,
# each about a plain solve; PARDISO still refines twice when it had to perturb pivots).
PARDISO_IPARM = {1: 1, 2: 3, 8: 0, 10: 8, 11: 0, 13: 0, 21: 1}


def backend_name(prefer: str = "auto") -> str:
    if prefer == "scipy" or not HAVE_PARDISO:
        return "scipy-superlu"
    return "mkl-pardiso"


class BorderedPattern:
    """Fixed upper-triangular CSR pattern of the bordered matrix, from the (symmetric,
    CSC) Hessian pattern and k dense constraint columns; ``assemble_upper`` only fills data."""

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, pinned: np.ndarray, k: int = 1):
        n = len(indptr) - 1
        self.n = n
        self.k = k
        self.pinned = np.asarray(pinned, dtype=np.int64)
        # Symmetric pattern: CSC arrays read as CSR give the same matrix. Row i = column i.
        row = np.repeat(np.arange(n), np.diff(indptr))
        upper = indices >= row
        self.h_src = np.nonzero(upper)[0]           # entries of A.data kept (upper part)
        counts = np.bincount(row[upper], minlength=n) + k  # + border columns n .. n+k-1
        k_indptr = np.zeros(n + k + 1, dtype=np.int64)
        k_indptr[1:n + 1] = np.cumsum(counts)
        # Rows n .. n+k-1: only their (structurally zero) diagonal, which PARDISO needs.
        k_indptr[n + 1:] = k_indptr[n] + np.arange(1, k + 1)
        nnz = int(k_indptr[-1])
        k_indices = np.empty(nnz, dtype=np.int32)
        # Position of each kept entry: its row's start + its rank within the row.
        r_up = row[upper]
        rank = np.arange(len(r_up)) - np.searchsorted(r_up, r_up)
        self.h_dst = k_indptr[r_up] + rank
        k_indices[self.h_dst] = indices[upper]
        # border_dst[i, j]: entry (i, n + j)
        self.border_dst = (k_indptr[1:n + 1] - k)[:, None] + np.arange(k)[None, :]
        k_indices[self.border_dst] = n + np.arange(k)[None, :]
        k_indices[k_indptr[n]:] = n + np.arange(k)
        diag = np.nonzero(indices[upper] == r_up)[0]
        if len(diag) != n:
            raise ValueError("Hessian pattern lacks diagonal entries")
        self.diag_dst = self.h_dst[diag]
        # Pinned DOFs (gauge fix for the rigid motions) become decoupled unit rows/columns.
        is_pin = np.zeros(n, dtype=bool)
        is_pin[self.pinned] = True
        self.pin_entries = np.nonzero(is_pin[r_up] | is_pin[indices[upper]])[0]
        self.pin_diag = self.h_dst[diag][self.pinned]
        self.indptr = k_indptr.astype(np.int32)
        self.indices = k_indices

    def assemble_upper(self, a_data: np.ndarray, G: np.ndarray, mu: float) -> sp.csr_matrix:
        """G: the constraint gradients, shape (n,) for one constraint or (n, k)."""
        G = np.asarray(G).reshape(self.n, -1)
        if G.shape[1] != self.k:
            raise ValueError(f"pattern has {self.k} constraint columns, got {G.shape[1]}")
        data = np.zeros(len(self.indices))
        data[self.h_dst] = a_data[self.h_src]
        data[self.diag_dst] += mu
        data[self.h_dst[self.pin_entries]] = 0.0
        data[self.pin_diag] = self.pin_value
        data[self.border_dst] = G
        data[self.border_dst[self.pinned]] = 0.0
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n + self.k, self.n + self.k))


BorderedPattern.pin_value = 1.0


@dataclass
class WorkCounters:
    """The work of a solver's equilibria, tallied in one place (summary, benchmark, checkpoint):
    Newton iterations, saddle escapes, eigen-checks and their time, derivative evaluations
    (full and gradient-only) and their time, factorisations, symbolic analyses and their time.
    Mutable on purpose: a tally, shared by the KKT solvers of one NewtonSolver."""

    iterations: int = 0
    escapes: int = 0
    eig_seconds: float = 0.0
    eig_checks: int = 0
    derivative_seconds: float = 0.0
    gradient_checks: int = 0
    factorizations: int = 0
    analyses: int = 0
    factor_seconds: float = 0.0
    # Newton steps solved by GMRES on an earlier factorisation (krylov.py): solves, their
    # preconditioner applications, those that fell back to a fresh factorisation, their time.
    krylov_solves: int = 0
    krylov_iterations: int = 0
    krylov_fallbacks: int = 0
    krylov_seconds: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)

    def load(self, counters: dict):
        """Continue from the counters of a checkpoint (a resumed run reports its whole work);
        names the dict lacks start at zero."""
        for f in fields(self):
            setattr(self, f.name, type(f.default)(counters.get(f.name, 0)))


class KKTSolver:
    """Factorise-and-solve the bordered system; one instance per mesh (pattern reuse).

    PARDISO's symbolic analysis (the fill-reducing ordering) is two thirds of a
    factorisation at 10,242 vertices (measured 1.0 s of 1.5 s under load, 0.3 s of 0.45 s
    alone), and the pattern never changes: after ``analyse_every`` numerical factorisations
    (phase 22) or whenever one needed perturbed pivots (iparm[13] > 0, when the analysed pivot order
    no longer suits the values and the inertia could be off), the next factorisation redoes
    the analysis (phase 12). ``reanalyse()`` forces it. Until solver 0.5.2 Newton forced it
    once per equilibrium, which cost ~0.6 s per equilibrium at 10,242 vertices for nothing the
    perturbed-pivot check does not already catch.
    """

    def __init__(self, pattern: BorderedPattern, backend: str = "auto", analyse_every: int = 25,
                 counters: WorkCounters | None = None):
        self.pattern = pattern
        self.backend = backend_name(backend)
        # Factorisations, analyses and their time go to ``counters`` (a NewtonSolver's, shared by
        # its KKT solvers; by default this solver's own).
        self.counters = WorkCounters() if counters is None else counters
        self.analyse_every = analyse_every
        self._pardiso = None
        self._since_analysis = None   # None: no valid analysis
        self._current = 0             # id of the factorisation PARDISO now holds
        if self.backend == "mkl-pardiso":
            ps = pypardiso.PyPardisoSolver(mtype=-2)
            for i, value in PARDISO_IPARM.items():
                ps.set_iparm(i, value)
            ps.set_statistical_info_off()
            self._pardiso = ps
            self._raw = hasattr(ps, "_call_pardiso") and hasattr(ps, "set_phase")

    @property
    def factorizations(self) -> int:
        return self.counters.factorizations

    @property
    def analyses(self) -> int:
        return self.counters.analyses

    @property
    def seconds(self) -> float:
        return self.counters.factor_seconds

    def reanalyse(self):
        self._since_analysis = None

    def _pardiso_factor(self, K):
        ps = self._pardiso
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if not self._raw:  # pragma: no cover - other pypardiso versions: public API only
                ps.factorize(K)
                return
            ps._check_A(K)
            zero = np.zeros((K.shape[0], 1))
            if self._since_analysis is not None and self._since_analysis < self.analyse_every:
                ps.set_phase(22)
                ps._call_pardiso(K, zero)
                self._since_analysis += 1
                if int(ps.iparm[13]) == 0:
                    return
            ps.set_phase(12)
            ps._call_pardiso(K, zero)
            self.counters.analyses += 1
            self._since_analysis = 0

    def factor(self, a_data: np.ndarray, g: np.ndarray, mu: float):
        """Returns (solve, n_negative); n_negative is None without PARDISO. ``g``: the
        constraint gradients, (n,) or (n, k); the right-hand side has n + k entries and its
        pinned entries must be zero (they are returned as zero). On a stable state
        n_negative = k (Sylvester: one negative pivot per independent constraint). A ``solve``
        stays valid after later factorisations (it refactorises its own matrix if needed)."""
        t0 = time.perf_counter()
        self.counters.factorizations += 1
        K = self.pattern.assemble_upper(a_data, g, mu)
        try:
            if self._pardiso is not None:
                self._pardiso_factor(K)
                n_neg = int(self._pardiso.iparm[22])
                self._current += 1
                held = [self._current]  # id of this factorisation while PARDISO holds it

                def _solve(b, _K=K, _fid=held):
                    if self._current != _fid[0]:  # PARDISO holds another matrix's factors now
                        t1 = time.perf_counter()
                        self.counters.factorizations += 1
                        self._pardiso_factor(_K)
                        self._current += 1
                        _fid[0] = self._current
                        self.counters.factor_seconds += time.perf_counter() - t1
                    ps = self._pardiso
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        if not self._raw:  # pragma: no cover
                            return ps.solve(_K, b)
                        ps.set_phase(33)
                        return ps._call_pardiso(_K, np.asfortranarray(np.asarray(b, dtype=np.float64)))

                def solve(b):
                    return _solve(b)

                # As a preconditioner of another matrix (krylov.py): the same solve (no iterative
                # refinement, PARDISO_IPARM). Through _solve, not solve: an attribute of solve that
                # refers back to solve is a reference cycle, which keeps every factorised matrix K
                # alive until the cyclic garbage collector runs (measured: peak RSS 1,140 MB against
                # 923 MB over the 10,242-vertex benchmark).
                solve.precondition = _solve
                # Whether PARDISO still holds this factorisation (else a solve refactorises first).
                solve.is_current = lambda: self._current == held[0]
                return solve, n_neg
            from scipy.sparse.linalg import splu

            full = (K + sp.triu(K, 1).T).tocsc()
            lu = splu(full, permc_spec="COLAMD")
            return lu.solve, None
        finally:
            self.counters.factor_seconds += time.perf_counter() - t0


def lowest_projected_eigenpair(A, constraints, precondition, rng, v0=None, tol=None, maxiter=80):
    """Smallest eigenvalue/vector of A on {C^T v = 0} by LOBPCG. ``precondition(v)`` should
    approximate the inverse of A on that space and be positive definite there (a bordered
    solve of A + mu I with mu large enough, or a Gauss-Newton Cholesky)."""
    from scipy.sparse.linalg import LinearOperator, lobpcg

    n = A.shape[0]
    M = LinearOperator((n, n), matvec=lambda v: precondition(np.asarray(v).ravel()), dtype=float)
    X = rng.standard_normal((n, 2)) if v0 is None else np.column_stack([v0, rng.standard_normal(n)])
    Y, _ = np.linalg.qr(constraints)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w, v = lobpcg(A, X, M=M, Y=Y, largest=False, tol=tol, maxiter=maxiter)
    i = int(np.argmin(w))
    return float(w[i]), v[:, i]
