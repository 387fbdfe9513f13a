"""Shared algebra: isotropic quadratic forms of a symmetric 2x2 tensor change.

For a face with rest first fundamental form a0 (in its edge basis e1, e2) and Q = a0^-1,
a symmetric tensor change D (covariant components D11, D22, D12) gives the mixed tensor
M = Q D with
    tr M   = t . d,          t = (Q11, Q22, 2 Q12)
    tr M^2 = d^T S d,        S_ab = tr(Q E_a Q E_b)
for d = (D11, D22, D12) and E_a the symmetric basis matrices.
"""

import numpy as np


def trace_vectors(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, S) of the module docstring for Q of shape (F, 2, 2)."""
    E = np.zeros((3, 2, 2))
    E[0, 0, 0] = 1.0
    E[1, 1, 1] = 1.0
    E[2, 0, 1] = E[2, 1, 0] = 1.0
    QE = np.einsum("fij,ajk->faik", Q, E)  # (F, 3, 2, 2)
    S = np.einsum("faij,fbji->fab", QE, QE)
    t = np.stack([Q[:, 0, 0], Q[:, 1, 1], 2.0 * Q[:, 0, 1]], axis=1)
    return t, S


def rest_metric(x0: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rest first fundamental form a0 (F, 2, 2) in the edge basis and rest face areas (F,)."""
    e1 = x0[faces[:, 1]] - x0[faces[:, 0]]
    e2 = x0[faces[:, 2]] - x0[faces[:, 0]]
    a = np.empty((len(faces), 2, 2))
    a[:, 0, 0] = np.einsum("ij,ij->i", e1, e1)
    a[:, 1, 1] = np.einsum("ij,ij->i", e2, e2)
    a[:, 0, 1] = a[:, 1, 0] = np.einsum("ij,ij->i", e1, e2)
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    return a, area
