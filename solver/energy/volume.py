"""Enclosed volume V = 1/6 sum_f x0 . (x1 x x2) and its exact derivatives.

dV/dx0 = (x1 x x2)/6 (cyclically); d2V/dx_i dx_j = -[x_k]_x / 6 for (i, j, k) cyclic,
with [v]_x the cross-product matrix.
"""

import numba
import numpy as np


def volume(x, faces):
    return float(np.einsum("ij,ij->", x[faces[:, 0]], np.cross(x[faces[:, 1]], x[faces[:, 2]])) / 6.0)


def _skew(v):
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def volume_grad_hess(x, faces, *, hessian=True):
    """(V, local gradient (F, 9), local Hessian (F, 9, 9) or None)."""
    p = [x[faces[:, i]] for i in range(3)]
    g = np.concatenate([np.cross(p[1], p[2]), np.cross(p[2], p[0]), np.cross(p[0], p[1])], axis=1) / 6.0
    V = float(np.einsum("ij,ij->", p[0], g[:, 0:3]))
    if not hessian:
        return V, g, None
    H = np.zeros((len(faces), 9, 9))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        B = -_skew(p[k]) / 6.0
        H[:, 3 * i:3 * i + 3, 3 * j:3 * j + 3] = B
        H[:, 3 * j:3 * j + 3, 3 * i:3 * i + 3] = np.swapaxes(B, 1, 2)
    return V, g, H


def volume_and_gradient(x, faces):
    """(V, dV/dx as (3N,)) in one compiled pass over the faces: what volume_grad_hess and
    assemble_gradient give, without the per-face arrays (the projection onto the volume constraint
    calls it three times per line-search trial: 0.006 s a call in numpy at 10,242 vertices)."""
    g = np.zeros(x.size)
    return _volume_gradient(np.ascontiguousarray(x, dtype=np.float64), faces, g), g


@numba.njit(cache=True, nogil=True)
def _volume_gradient(x, faces, g):
    """V = 1/6 sum_f x0 . (x1 x x2), its gradient added into g (3N,) face by face (face_terms)."""
    X, gf, H = np.empty(9), np.empty(9), np.empty((9, 9))
    vol = 0.0
    for f in range(faces.shape[0]):
        for a in range(3):
            for c in range(3):
                X[3 * a + c] = x[faces[f, a], c]
        vol += face_terms(X, gf, H, False)
        for a in range(3):
            for c in range(3):
                g[3 * faces[f, a] + c] += gf[3 * a + c]
    return vol


def assemble_gradient(g_local, faces, n_vertices):
    """Sum a per-face (F, 9) gradient into a (3N,) vector."""
    dof = (3 * faces[:, :, None] + np.arange(3)).reshape(len(faces), 9)
    return np.bincount(dof.ravel(), weights=g_local.ravel(), minlength=3 * n_vertices)


@numba.njit(cache=True, nogil=True, inline="always")
def face_terms(X, g, H, hessian):
    """One face, X (9+,) = (x0, x1, x2) flat: returns V_f = x0 . (x1 x x2) / 6, fills g (9,) and,
    if ``hessian``, H (9, 9) (module docstring: blocks (i, j) = -[x_k]_x / 6 for (i, j, k)
    cyclic, their transposes at (j, i), zero diagonal blocks)."""
    for i in range(3):
        j, k = 3 * ((i + 1) % 3), 3 * ((i + 2) % 3)
        g[3 * i] = (X[j + 1] * X[k + 2] - X[j + 2] * X[k + 1]) / 6.0
        g[3 * i + 1] = (X[j + 2] * X[k] - X[j] * X[k + 2]) / 6.0
        g[3 * i + 2] = (X[j] * X[k + 1] - X[j + 1] * X[k]) / 6.0
    if hessian:
        H[:, :] = 0.0
        for i in range(3):
            p, q, r = 3 * i, 3 * ((i + 1) % 3), 3 * ((i + 2) % 3)
            v0, v1, v2 = -X[r] / 6.0, -X[r + 1] / 6.0, -X[r + 2] / 6.0  # B = [-x_k / 6]_x
            H[p, q + 1], H[p, q + 2] = -v2, v1
            H[p + 1, q], H[p + 1, q + 2] = v2, -v0
            H[p + 2, q], H[p + 2, q + 1] = -v1, v0
            for a in range(3):
                for b in range(3):
                    H[q + b, p + a] = H[p + a, q + b]
    return X[0] * g[0] + X[1] * g[1] + X[2] * g[2]
