"""Discrete Koiter bending energy on a midedge shape operator (Quilliet 2012, eq. (6)).

Per face f with vertices (v0, v1, v2), edge basis e1 = v1 - v0, e2 = v2 - v0, the normal
field interpolating the midedge normals n_i (edge opposite v_i, n_i = normalised mean of
the two face normals) is n(lambda) = sum_i n_i (1 - 2 lambda_i). Its second fundamental form
b_jk = -dn(e_j) . e_k is linear in the three hinge scalars
    s_i = n_i . (v_i - v_{i+1}) = h_i sin(theta_i / 2)
(h_i the height of v_i over edge i, theta_i the dihedral angle):
    (b11, b22, b12) = B s,   B = 2 [[1, 1, 0], [1, 0, 1], [1, 0, 0]].
With M = a0^-1 (b - b0) (change of the shape operator against the rest mesh) the Koiter
bending energy of the face is
    E_f = A0_f kappa / 2 [ (tr M)^2 - 2 (1 - nu) det M ]
        = A0_f kappa / 2 [ nu (tr M)^2 + (1 - nu) tr M^2 ]  = 1/2 ds^T K_f ds,
    K_f = B^T [A0_f kappa (nu t t^T + (1 - nu) S)] B,   ds = s - s_rest.
On a rest sphere of radius R this equals the paper's 1/2 kappa (c - c0*)^2 + gamma_eff
(c0* = (1 + nu)/R, gamma_eff = (1 - nu^2) kappa / 2R^2) plus the Gauss-Bonnet constant
-kappa (1 - nu) K (Quilliet 2012, eqs. (4) and (6), and the definitions after eq. (6)). Unlike
dihedral-hinge energies it keeps the bending Poisson ratio nu, and the rest mesh is exactly
force-free (ds = 0). Same construction as the midedge "average" formulation of the libshell
library (Chen et al. 2018), written independently.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from ._hinge_kernels import SIN, TAN, hinge_kernel, hinge_kernel_grad

#: Hinge scalar of a (face, edge) pair: "sin", s = h sin(theta/2) (the default, module docstring),
#: or "tan", s = h tan(theta/2) (solver 0.7.2, bending form "koiter-tan"): equal to first order in
#: theta, so the same continuum energy, but diverging when the two faces fold onto each other,
#: where the sin form saturates (docs/solver.md "Folded faces"; libshell's midedge tan variant).
HINGES = ("sin", "tan")


def _form(hinge):
    """The kernels' code (_hinge_kernels.SIN or TAN) of a hinge name."""
    if hinge not in HINGES:
        raise ValueError(f"hinge must be one of {HINGES}, got {hinge!r}")
    return TAN if hinge == "tan" else SIN


_B = 2.0 * np.array([[1.0, 1.0, 0.0], [1.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
# For local edge i: slots of (x, p, q, y) in the 6-vertex face stencil (v0, v1, v2, y0, y1, y2).
_SLOTS = np.array([[i, (i + 1) % 3, (i + 2) % 3, 3 + i] for i in range(3)])
_DOF = (3 * _SLOTS[:, :, None] + np.arange(3)).reshape(3, 12)  # (3 edges, 12) into the 18 local DOFs


def stiffness(t, S, area0, poisson, bending_modulus=1.0):
    """K_f of the module docstring, (F, 3, 3) in hinge-scalar space."""
    Cb = (area0 * bending_modulus)[:, None, None] * (
        poisson * np.einsum("fa,fb->fab", t, t) + (1.0 - poisson) * S)
    return np.einsum("ai,fab,bj->fij", _B, Cb, _B)


def _stacked(x, stencil):
    """(3F, 12) coordinates [x, p, q, y] for every (face, local edge), face-major."""
    F = len(stencil)
    idx = stencil[:, _SLOTS]  # (F, 3, 4)
    return x[idx].reshape(F * 3, 12)


def hinge_scalars(x, stencil, hinge="sin"):
    """s (F, 3) without derivatives (cheap path for energies): n_g.(x - p) / |n_f + n_g| =
    h sin(theta/2), or for ``hinge`` "tan" 2 n_g.(x - p) / |n_f + n_g|^2 = h tan(theta/2)."""
    X = _stacked(x, stencil)
    xv, p, q, y = X[:, 0:3], X[:, 3:6], X[:, 6:9], X[:, 9:12]
    nf = np.cross(p - xv, q - xv)
    ng = np.cross(q - y, p - y)
    nf /= np.linalg.norm(nf, axis=1, keepdims=True)
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    m = np.linalg.norm(nf + ng, axis=1)
    s = np.einsum("ij,ij->i", ng, xv - p) / (m if hinge == "sin" else 0.5 * m * m)
    return s.reshape(len(stencil), 3)


def energy(x, stencil, s0, K, hinge="sin"):
    ds = hinge_scalars(x, stencil, hinge) - s0
    return 0.5 * float(np.einsum("fa,fab,fb->", ds, K, ds))


def _in_chunks(fn, n, *arrays, strides=None):
    """fn(*chunks) over contiguous row ranges of ``arrays`` on numba's thread count (the
    kernels release the GIL; NUMBA_NUM_THREADS, set to 1 per table worker, caps it). Array j
    is cut at strides[j] rows per item (default 1). Measured at 10,242 vertices on 2 cores:
    the midedge Hessian kernel 0.25 s serial, 0.15 s on two threads."""
    k = min(numba.get_num_threads(), max(1, n // 4096))
    strides = strides or (1,) * len(arrays)
    if k <= 1:
        fn(*arrays)
        return
    cuts = np.linspace(0, n, k + 1).astype(np.int64)
    parts = [tuple(a[st * lo:st * hi] for a, st in zip(arrays, strides)) for lo, hi in zip(cuts[:-1], cuts[1:])]
    with ThreadPoolExecutor(k) as ex:
        for f in [ex.submit(fn, *p) for p in parts]:
            f.result()  # re-raises a kernel's error


def midedge_s_derivatives(X, hinge="sin"):
    """X: (n, 12) = [x, p, q, y]. Returns s (n,), grad (n, 12), hess (n, 12, 12)."""
    form = _form(hinge)
    X = np.ascontiguousarray(X, dtype=np.float64)
    n = X.shape[0]
    s, g, h = np.empty(n), np.empty((n, 12)), np.empty((n, 12, 12))
    _in_chunks(lambda X_, s_, g_, h_: hinge_kernel(X_, form, s_, g_, h_), n, X, s, g, h)
    return s, g, h


def midedge_s_gradient(X, hinge="sin"):
    """X: (n, 12). Returns s (n,), grad (n, 12) (the Hessian-free kernel)."""
    form = _form(hinge)
    X = np.ascontiguousarray(X, dtype=np.float64)
    n = X.shape[0]
    s, g = np.empty(n), np.empty((n, 12))
    _in_chunks(lambda X_, s_, g_: hinge_kernel_grad(X_, form, s_, g_), n, X, s, g)
    return s, g


@numba.njit(cache=True, nogil=True, inline="always")
def assemble_face(K, sigma, gs, hs, dofmap, hessian, G, KG, g, H):
    """One face from its three hinges' s-gradients gs (3, 12) and s-Hessians hs (3, 12, 12):
    gradient g (18,) = G^T sigma and, if ``hessian``, H (18, 18) = G^T K G + sum_i sigma_i h_i
    (the chain rule of E_f = 1/2 ds^T K ds, module docstring), G (3, 18) the hinge gradients on
    the face stencil's DOFs (dofmap: _DOF). K (3, 3) and sigma = K ds (3,) are the face's; G and
    KG (3, 18) are scratch."""
    G[:, :] = 0.0
    for i in range(3):
        for a in range(12):
            G[i, dofmap[i, a]] = gs[i, a]
    for a in range(18):
        g[a] = sigma[0] * G[0, a] + sigma[1] * G[1, a] + sigma[2] * G[2, a]
    if not hessian:
        return
    for i in range(3):
        for a in range(18):
            KG[i, a] = K[i, 0] * G[0, a] + K[i, 1] * G[1, a] + K[i, 2] * G[2, a]
    for a in range(18):
        for b in range(a, 18):
            H[a, b] = G[0, a] * KG[0, b] + G[1, a] * KG[1, b] + G[2, a] * KG[2, b]
    for i in range(3):
        si = sigma[i]
        for a in range(12):
            da = dofmap[i, a]
            for b in range(12):
                db = dofmap[i, b]
                if db >= da:
                    H[da, db] += si * hs[i, a, b]
    for a in range(18):
        for b in range(a + 1, 18):
            H[b, a] = H[a, b]


@numba.njit(cache=True, nogil=True)
def _assemble_faces_into(K, sigma, gs, hs, dofmap, g, H):
    """assemble_face over faces; gs (3F, 12) and hs (3F, 12, 12) face-major."""
    G, KG = np.zeros((3, 18)), np.zeros((3, 18))
    for f in range(K.shape[0]):
        assemble_face(K[f], sigma[f], gs[3 * f:3 * f + 3], hs[3 * f:3 * f + 3], dofmap, True, G, KG, g[f], H[f])


def _assemble_faces(K, sigma, gs, hs, dofmap):
    F = K.shape[0]
    g, H = np.zeros((F, 18)), np.zeros((F, 18, 18))
    _in_chunks(lambda K_, s_, gs_, hs_, g_, H_: _assemble_faces_into(K_, s_, gs_, hs_, dofmap, g_, H_),
               F, K, sigma, gs, hs, g, H, strides=(1, 1, 3, 3, 1, 1))
    return g, H


def energy_grad_hess(x, stencil, s0, K, *, hessian=True, hinge="sin"):
    """(E, local gradient (F, 18), local Hessian (F, 18, 18) or None) over the 6-vertex stencil."""
    F = len(stencil)
    X = _stacked(x, stencil)
    s, gs, hs = midedge_s_derivatives(X, hinge) if hessian else (*midedge_s_gradient(X, hinge), None)
    ds = s.reshape(F, 3) - s0
    sigma = np.einsum("fab,fb->fa", K, ds)
    E = 0.5 * float(np.einsum("fa,fa->", ds, sigma))
    if hessian:
        g, H = _assemble_faces(K, sigma, gs, hs, _DOF)
        return E, g, H
    g = np.zeros((F, 18))  # gradient only: G^T sigma, edge i's 12 entries onto its DOFs
    gs = gs.reshape(F, 3, 12)
    for i in range(3):
        g[:, _DOF[i]] += sigma[:, i, None] * gs[:, i]
    return E, g, None


def mean_curvature(x, stencil, faces):
    """Per-face c = -tr(a^-1 b) on the current metric (c = 2/R on a sphere), for reporting."""
    s = hinge_scalars(x, stencil)
    b = s @ _B.T  # (b11, b22, b12)
    e1 = x[faces[:, 1]] - x[faces[:, 0]]
    e2 = x[faces[:, 2]] - x[faces[:, 0]]
    a11 = np.einsum("ij,ij->i", e1, e1)
    a22 = np.einsum("ij,ij->i", e2, e2)
    a12 = np.einsum("ij,ij->i", e1, e2)
    det = a11 * a22 - a12**2
    tr = (a22 * b[:, 0] + a11 * b[:, 1] - 2.0 * a12 * b[:, 2]) / det
    return -tr
