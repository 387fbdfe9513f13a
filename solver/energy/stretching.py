"""Hookean in-plane energy on constant-strain triangles (Quilliet 2012, eq. (6), second term).

Per face, with Green strain eps = 1/2 a0^-1 (a - a0) against the rest triangle,
    E_f = A0_f * Y2D / (2 (1 + nu)) [ tr(eps^2) + nu / (1 - nu) (tr eps)^2 ]
        = 1/2 delta^T C_f delta,   delta = (a11, a22, a12) - rest,
    C_f = A0_f Y2D / (4 (1 + nu)) [ S + nu / (1 - nu) t t^T ]   (see quadform.py).
This reproduces Y2D and nu exactly for any triangle shape (a spring network does not).
a11 = e1.e1, a22 = e2.e2, a12 = e1.e2 with e1 = x1 - x0, e2 = x2 - x0 are quadratic in
positions, so the Hessian is J^T C J + sum_k (C delta)_k d2a_k with constant d2a_k: the
second term is the membrane stress stiffness that drives buckling.
"""

from __future__ import annotations

import numba
import numpy as np

# Constant second derivatives of (a11, a22, a12) w.r.t. the 9 face coordinates.
_D1 = np.array([-1.0, 1.0, 0.0])
_D2 = np.array([-1.0, 0.0, 1.0])
_I3 = np.eye(3)
_HA = np.stack([
    2.0 * np.kron(np.outer(_D1, _D1), _I3),
    2.0 * np.kron(np.outer(_D2, _D2), _I3),
    np.kron(np.outer(_D1, _D2) + np.outer(_D2, _D1), _I3),
])  # (3, 9, 9)


def stiffness(t: np.ndarray, S: np.ndarray, area0: np.ndarray, stretch_modulus: float, poisson: float) -> np.ndarray:
    """C_f of the module docstring, (F, 3, 3)."""
    pre = area0 * stretch_modulus / (4.0 * (1.0 + poisson))
    return pre[:, None, None] * (S + poisson / (1.0 - poisson) * np.einsum("fa,fb->fab", t, t))


def metric(x: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """alpha = (a11, a22, a12) (F, 3) and its Jacobian (F, 3, 9) w.r.t. (x0, x1, x2)."""
    x0, x1, x2 = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    e1, e2 = x1 - x0, x2 - x0
    alpha = np.stack([np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2), np.einsum("ij,ij->i", e1, e2)], 1)
    J = np.zeros((len(faces), 3, 9))
    J[:, 0, 0:3] = -2.0 * e1
    J[:, 0, 3:6] = 2.0 * e1
    J[:, 1, 0:3] = -2.0 * e2
    J[:, 1, 6:9] = 2.0 * e2
    J[:, 2, 0:3] = -(e1 + e2)
    J[:, 2, 3:6] = e2
    J[:, 2, 6:9] = e1
    return alpha, J


def energy(x, faces, alpha0, C):
    """Total in-plane energy (units of kappa)."""
    alpha, _ = metric(x, faces)
    d = alpha - alpha0
    return 0.5 * float(np.einsum("fa,fab,fb->", d, C, d))


@numba.njit(cache=True, nogil=True, inline="always")
def face_terms(X, alpha0, C, HA, g, H, hessian, J, CJ):
    """One face, X (9+,) = (x0, x1, x2) flat: returns E_f, fills g (9,) = J^T sigma and, if
    ``hessian``, H (9, 9) = J^T C J + sum_a sigma_a d2a_a (module docstring; sigma = C delta).
    alpha0 (3,) and C (3, 3) are the face's; J and CJ (3, 9) are scratch."""
    a11 = a22 = a12 = 0.0
    for c in range(3):
        e1 = X[3 + c] - X[c]
        e2 = X[6 + c] - X[c]
        a11 += e1 * e1
        a22 += e2 * e2
        a12 += e1 * e2
        J[0, c], J[0, 3 + c], J[0, 6 + c] = -2.0 * e1, 2.0 * e1, 0.0
        J[1, c], J[1, 3 + c], J[1, 6 + c] = -2.0 * e2, 0.0, 2.0 * e2
        J[2, c], J[2, 3 + c], J[2, 6 + c] = -(e1 + e2), e2, e1
    d0, d1, d2 = a11 - alpha0[0], a22 - alpha0[1], a12 - alpha0[2]
    s0 = C[0, 0] * d0 + C[0, 1] * d1 + C[0, 2] * d2
    s1 = C[1, 0] * d0 + C[1, 1] * d1 + C[1, 2] * d2
    s2 = C[2, 0] * d0 + C[2, 1] * d1 + C[2, 2] * d2
    for i in range(9):
        g[i] = s0 * J[0, i] + s1 * J[1, i] + s2 * J[2, i]
    if hessian:
        for a in range(3):
            for i in range(9):
                CJ[a, i] = C[a, 0] * J[0, i] + C[a, 1] * J[1, i] + C[a, 2] * J[2, i]
        for i in range(9):
            for j in range(i, 9):
                acc = J[0, i] * CJ[0, j] + s0 * HA[0, i, j]
                acc += J[1, i] * CJ[1, j] + s1 * HA[1, i, j]
                acc += J[2, i] * CJ[2, j] + s2 * HA[2, i, j]
                H[i, j] = acc
                H[j, i] = acc
    return 0.5 * (d0 * s0 + d1 * s1 + d2 * s2)


# The per-face terms over all faces with the Hessian (the cotangent models' stretching); the
# gradient-only evaluation stays vectorised numpy (energy_grad_hess with hessian=False).
@numba.njit(cache=True, nogil=True)
def _kernel(x, faces, alpha0, C, HA):
    F = faces.shape[0]
    g = np.zeros((F, 9))
    H = np.zeros((F, 9, 9))
    X = np.empty(9)
    J = np.zeros((3, 9))
    CJ = np.zeros((3, 9))
    E = 0.0
    for f in range(F):
        for k in range(3):
            for c in range(3):
                X[3 * k + c] = x[faces[f, k], c]
        E += face_terms(X, alpha0[f], C[f], HA, g[f], H[f], True, J, CJ)
    return E, g, H


def energy_grad_hess(x, faces, alpha0, C, *, hessian=True):
    """(E, local gradient (F, 9), local Hessian (F, 9, 9) or None)."""
    if hessian:
        return _kernel(np.ascontiguousarray(x, dtype=np.float64), faces, alpha0, C, _HA)
    alpha, J = metric(x, faces)
    d = alpha - alpha0
    sigma = np.einsum("fab,fb->fa", C, d)
    E = 0.5 * float(np.einsum("fa,fa->", d, sigma))
    return E, np.einsum("fa,fai->fi", sigma, J), None
