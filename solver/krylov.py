"""Krylov solve of the bordered Newton system, preconditioned by an earlier LDL^T factorisation.

Along a deflation the bordered matrix K(x) = [[A(x), G], [G^T, 0]] (linalg.py) changes little
from one Newton iterate to the next (creeping steps, a stable branch). A factorisation made at an
earlier iterate x_f, K(x_f) = L D L^T, then makes K(x_f)^{-1} K(x) close to the identity, and a
few GMRES iterations with that preconditioner solve K(x) [dx; m] = b at the cost of a few
triangular solves and sparse products instead of a fresh factorisation.

GMRES, not MINRES: MINRES needs a positive definite preconditioner, and K(x_f)^{-1} is
indefinite (k negative pivots on a stable state, Sylvester). Right preconditioning (solve
K M y = b, x = M y) keeps the residual that GMRES minimises the true one, ||b - K x||, which
is what the inexact-Newton tolerance bounds; it is checked once more with an explicit product
at the end. Written here rather than scipy.sparse.linalg.gmres, whose preconditioned variant
measures the preconditioned residual.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class KrylovResult:
    x: np.ndarray
    converged: bool      # true relative residual <= rtol
    iterations: int      # preconditioner applications
    rel_residual: float  # ||b - K x|| / ||b||, from an explicit product


def symmetric_matvec(upper: sp.csr_matrix) -> Callable[[np.ndarray], np.ndarray]:
    """v -> K v for the symmetric K stored as its upper triangle (the bordered CSR of linalg.py)."""
    lower = upper.T.tocsr()
    diag = upper.diagonal()
    return lambda v: upper @ v + lower @ v - diag * v


def gmres(matvec: Callable, precondition: Callable, b: np.ndarray, rtol: float, maxiter: int) -> KrylovResult:
    """Right-preconditioned GMRES from x = 0, at most ``maxiter`` iterations (no restart):
    Arnoldi with modified Gram-Schmidt on K M, the small least-squares problem solved each
    iteration. Converged when the explicit residual ||b - K x|| <= rtol ||b||."""
    b = np.asarray(b, dtype=float)
    beta = float(np.linalg.norm(b))
    if beta == 0.0:
        return KrylovResult(np.zeros_like(b), True, 0, 0.0)
    V = [b / beta]
    Z = []
    H = np.zeros((maxiter + 1, maxiter))
    y = np.zeros(0)
    for j in range(maxiter):
        z = precondition(V[j])
        Z.append(z)
        w = matvec(z)
        for i in range(j + 1):
            H[i, j] = w @ V[i]
            w = w - H[i, j] * V[i]
        H[j + 1, j] = np.linalg.norm(w)
        e1 = np.zeros(j + 2)
        e1[0] = beta
        y = np.linalg.lstsq(H[:j + 2, :j + 1], e1, rcond=None)[0]
        rel = float(np.linalg.norm(H[:j + 2, :j + 1] @ y - e1)) / beta
        if rel <= rtol or H[j + 1, j] <= 1e-14 * beta or not np.isfinite(rel):
            break
        V.append(w / H[j + 1, j])
    x = np.column_stack(Z) @ y
    true_rel = float(np.linalg.norm(b - matvec(x))) / beta
    ok = bool(np.isfinite(true_rel) and true_rel <= rtol)
    return KrylovResult(x, ok, len(Z), true_rel)
