"""The paper's vertex form of the bending energy, minimisable (Quilliet 2012, eq. (6)).

    E_b = sum_v a_v [ 1/2 kappa (c_v - c0*)^2 + gamma_eff ],   c0* = (1 + nu)/R,
    gamma_eff = (1 - nu^2) kappa / (2 R^2),

with, at each vertex v,
    g_v = dA/dx_v = sum_f dA_f/dx_v      (area gradient = 1/2 sum_j (cot a_vj + cot b_vj)(x_v - x_j),
                                          the cotangent Laplacian: g_v = c_v n_v a_v)
    N_v = sum_f (x_j - x_v) x (x_k - x_v) (twice the star's vector area, unnormalised normal)
and two forms (kappa = 1, beta = c0^2/2 + gamma_eff):

``perp=False`` (the default): a_v the mixed area (Voronoi share for non-obtuse faces, A_f/2 at an
obtuse corner, A_f/4 at the other corners: Meyer et al. 2003), s = g . N/|N|, c = s/a, and
    psi = |g|^2 / (2 a) - c0 s + beta a = a [1/2 (c - c0)^2 + gamma_eff] + |g_t|^2 / (2 a),
the whole discrete mean-curvature vector (g_t its tangential part). Barycentric areas would
leave a ~15 % curvature error at the icosphere's 12 five-fold vertices that refinement does not
remove (c/2 = 1.146/R instead of 1/R, measured by the project); mixed areas leave ~1e-4 of the
buckling force there.

``perp=True``: Surface Evolver's star_perp_sq_mean_curvature, exactly (its source, sqcurve3.c,
PERP_SQ; the manual's quantity methods): a_v = A_star/3 (a third of the area of the faces around
v), h = F . N / N . N with F = g_v the area gradient and N = N_v/2 the star's vector area, the
mean curvature H = 3h/2 = 3 g . N_v / |N_v|^2, and the energy (A_star/3)(H - h_zero)^2 per unit
modulus. With c = 2H, c0* = 2 h_zero and modulus 2 kappa this is
    psi = a [1/2 (c - c0)^2 + gamma_eff],   c = 6 g . N / |N|^2   (= (g . N/|N|) / (|N|/6)),
the normal force divided by a third of the star's vector-area norm (|N|/6 ~ a on a smooth
mesh), the facet tension gamma_eff on the same areas (they sum to the total area). It drops g_t
and has no branches: smooth wherever |N_v| > 0. Equal to Surface Evolver 2.70's value to 1e-15 on
deformed meshes (tests/data/se_perp_reference.py). It is unsound as a *minimised* energy: it
leaves mesh-scale modes with a tangential area gradient unpenalised, and Newton finds them
(docs/solver.md, measured on the earlier, mixed-area variant of this form).

Derivatives: z_v = (g_v, N_v, a_v) is a sum of per-face terms of the face's 9 coordinates, so
    grad E = sum_v J_v^T dpsi,   H = sum_v [ J_v^T d2psi J_v + sum_{f, k} dpsi_k d2z_{f,k} ],
J_v the (7, 3 |star|) Jacobian of z_v on the vertex star. Per-face terms and psi are generated
with sympy (codegen/gen_cotangent.py). The Hessian couples every pair of vertices of a star:
the pattern is the union of the vertex-star blocks (StarPattern). Unlike the Koiter energy the
rest icosphere is force-free only up to the discretisation error of c_v (tested).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from ._cotangent_numba import face_quantities, vertex_psi, vertex_psi_perp


@dataclass(frozen=True, eq=False)
class StarPattern:
    """Vertex stars of a closed mesh and the Hessian pattern they span (CSC).

    star : (N, S) star vertices (centre first), padded with -1; size : (N,) valid entries.
    star_faces : (N, M) faces around each vertex, padded with -1; roles : (N, M) local index of
        the vertex in each face; local : (N, M, 3) star-local index of (v, j, k), the face's
        vertices starting at v in counter-clockwise order.
    star_pos : (N, 3S, 3S) position of each local Hessian entry in the CSC data (-1: padding).
    face_pos : (F * 81,) positions of each face's own (9, 9) block (stretching, volume).
    """

    star: np.ndarray
    size: np.ndarray
    star_faces: np.ndarray
    roles: np.ndarray
    local: np.ndarray
    indptr: np.ndarray = field(repr=False)
    indices: np.ndarray = field(repr=False)
    star_pos: np.ndarray = field(repr=False)
    face_pos: np.ndarray = field(repr=False)


def build_star_pattern(faces: np.ndarray, n_vertices: int) -> StarPattern:
    faces = np.asarray(faces, dtype=np.int64)
    F = len(faces)
    valence = np.bincount(faces.ravel(), minlength=n_vertices)
    M = int(valence.max())
    S = M + 1  # closed manifold: as many neighbours as faces
    star_faces = -np.ones((n_vertices, M), np.int64)
    roles = -np.ones((n_vertices, M), np.int64)
    fill = np.zeros(n_vertices, np.int64)
    for r in range(3):  # vectorised over faces, a loop over the three corners
        v = faces[:, r]
        order = np.argsort(v, kind="stable")
        vs = v[order]
        first = np.searchsorted(vs, vs)
        slot = fill[vs] + (np.arange(F) - first)
        star_faces[vs, slot] = order
        roles[vs, slot] = r
        fill += np.bincount(v, minlength=n_vertices)
    star = -np.ones((n_vertices, S), np.int64)
    local = np.zeros((n_vertices, M, 3), np.int64)
    size = np.zeros(n_vertices, np.int64)
    for v in range(n_vertices):
        m = fill[v]
        fs, rs = star_faces[v, :m], roles[v, :m]
        rot = np.stack([faces[fs, (rs + t) % 3] for t in range(3)], axis=1)  # (m, 3), rot[:, 0] == v
        nb = np.unique(rot[:, 1:])
        verts = np.concatenate([[v], nb])
        size[v] = len(verts)
        star[v, :len(verts)] = verts
        lookup = {int(u): i for i, u in enumerate(verts)}
        local[v, :m] = np.vectorize(lookup.__getitem__)(rot)
    # Pattern: all DOF pairs within a star.
    n = 3 * n_vertices
    d = 3 * S
    sdof = np.where(star[:, :, None] >= 0, 3 * star[:, :, None] + np.arange(3), -1).reshape(n_vertices, d)
    rows = np.broadcast_to(sdof[:, :, None], (n_vertices, d, d))
    cols = np.broadcast_to(sdof[:, None, :], (n_vertices, d, d))
    valid = (rows >= 0) & (cols >= 0)
    key = np.where(valid, cols * n + rows, -1).ravel()
    uniq, inv = np.unique(key[key >= 0], return_inverse=True)
    star_pos = -np.ones(key.shape, np.int64)
    star_pos[key >= 0] = inv
    star_pos = star_pos.reshape(n_vertices, d, d)
    ucol, urow = uniq // n, uniq % n
    indptr = np.searchsorted(ucol, np.arange(n + 1)).astype(np.int64)
    # Each face's own block sits in the star of its first vertex.
    v0 = faces[:, 0]
    slot0 = np.argmax((star_faces[v0] == np.arange(F)[:, None]), axis=1)
    loc = local[v0, slot0]  # (F, 3) local indices of (v0, v1, v2): role 0, so already in face order
    ldof = (3 * loc[:, :, None] + np.arange(3)).reshape(F, 9)
    face_pos = star_pos[v0[:, None, None], ldof[:, :, None], ldof[:, None, :]].ravel()
    return StarPattern(star=star, size=size, star_faces=star_faces, roles=roles, local=local,
                       indptr=indptr, indices=urow.astype(np.int64), star_pos=star_pos,
                       face_pos=np.ascontiguousarray(face_pos))


def vertex_terms(x: np.ndarray, faces: np.ndarray, n_vertices: int, perp: bool = False):
    """(a_v, s_v = g_v . N_v/|N_v|, c_v, |g_v|^2) of the form ``perp`` (module docstring), numpy
    (values only): c_v = s_v / a_v on mixed areas, or Surface Evolver's 6 g . N/|N|^2 on A_star/3."""
    p = [x[faces[:, i]] for i in range(3)]
    Nf = np.cross(p[1] - p[0], p[2] - p[0])
    twoA = np.linalg.norm(Nf, axis=1)
    nhat = Nf / twoA[:, None]
    g = np.zeros((n_vertices, 3))
    N = np.zeros((n_vertices, 3))
    a = np.zeros(n_vertices)
    dots = [np.einsum("ij,ij->i", p[(r + 1) % 3] - p[r], p[(r + 2) % 3] - p[r]) for r in range(3)]
    obtuse = np.stack(dots, axis=1) < 0
    any_obt = obtuse.any(axis=1)
    for r in range(3):
        v, j, k = p[r], p[(r + 1) % 3], p[(r + 2) % 3]
        gA = 0.5 * np.cross(j - k, nhat)
        cot_j = np.einsum("ij,ij->i", v - j, k - j) / twoA
        cot_k = np.einsum("ij,ij->i", v - k, j - k) / twoA
        vor = (np.sum((k - v) ** 2, 1) * cot_j + np.sum((j - v) ** 2, 1) * cot_k) / 8.0
        share = np.where(any_obt, np.where(obtuse[:, r], 0.25 * twoA, 0.125 * twoA), vor)
        idx = faces[:, r]
        for c in range(3):
            g[:, c] += np.bincount(idx, weights=gA[:, c], minlength=n_vertices)
            N[:, c] += np.bincount(idx, weights=Nf[:, c], minlength=n_vertices)
        a += np.bincount(idx, weights=twoA / 6.0 if perp else share, minlength=n_vertices)
    gN = np.einsum("ij,ij->i", g, N)
    NN = np.einsum("ij,ij->i", N, N)
    s = gN / np.sqrt(NN)
    c = 6.0 * gN / NN if perp else s / a
    return a, s, c, np.einsum("ij,ij->i", g, g)


def energy(x, faces, n_vertices, c0, gamma_eff, perp=False):
    """E_b of the module docstring (kappa = 1)."""
    a, s, c, g2 = vertex_terms(x, faces, n_vertices, perp)
    if perp:
        return float(np.sum(a * (0.5 * (c - c0) ** 2 + gamma_eff)))
    return float(np.sum(g2 / (2.0 * a) - c0 * s + (0.5 * c0 * c0 + gamma_eff) * a))


@numba.njit(cache=True, nogil=True)
def _area_share(X9, perp):
    """(scale, index into q) of the vertex v's area in the face X9 = [x_v, x_j, x_k]: A_f / 3
    for the perp form (q[6] is A_f), else the mixed area (A_f / 2 at an obtuse corner v, A_f / 4
    at the other corners of an obtuse face, the Voronoi share q[7] in a non-obtuse one)."""
    if perp:
        return 1.0 / 3.0, 6
    dv = 0.0
    dj = 0.0
    dk = 0.0
    for c in range(3):
        dv += (X9[3 + c] - X9[c]) * (X9[6 + c] - X9[c])
        dj += (X9[c] - X9[3 + c]) * (X9[6 + c] - X9[3 + c])
        dk += (X9[c] - X9[6 + c]) * (X9[3 + c] - X9[6 + c])
    if dv < 0.0:
        return 0.5, 6
    if dj < 0.0 or dk < 0.0:
        return 0.25, 6
    return 1.0, 7


@numba.njit(cache=True, nogil=True)
def _assemble(x, faces, star, size, star_faces, roles, local, star_pos, c0, beta, perp, want_hess, grad, data):
    N = star.shape[0]
    M = star_faces.shape[1]
    d = 3 * star.shape[1]
    X9 = np.empty(9)
    q = np.empty(8)
    dq = np.empty((8, 9))
    hq = np.empty((8, 9, 9))
    hsel = np.empty((M, 7, 9, 9))
    J = np.empty((7, d))
    z = np.empty(7)
    dp = np.empty(7)
    hp = np.empty((7, 7))
    HJ = np.empty((7, d))
    loc = np.empty((M, 3), np.int64)
    E = 0.0
    for v in range(N):
        nd = 3 * size[v]
        z[:] = 0.0
        J[:, :nd] = 0.0
        m_count = 0
        for m in range(M):
            f = star_faces[v, m]
            if f < 0:
                break
            m_count += 1
            r = roles[v, m]
            for t in range(3):
                u = faces[f, (r + t) % 3]
                loc[m, t] = local[v, m, t]
                for c in range(3):
                    X9[3 * t + c] = x[u, c]
            face_quantities(X9, q, dq, hq, want_hess)
            qa, ia = _area_share(X9, perp)
            for comp in range(7):
                src = comp if comp < 6 else ia
                scale = 1.0 if comp < 6 else qa
                z[comp] += scale * q[src]
                for t in range(3):
                    for c in range(3):
                        J[comp, 3 * loc[m, t] + c] += scale * dq[src, 3 * t + c]
                if want_hess:
                    for a in range(9):
                        for b in range(9):
                            hsel[m, comp, a, b] = scale * hq[src, a, b]
        if perp:
            val = vertex_psi_perp(z, c0, beta, dp, hp)
        else:
            val = vertex_psi(z, c0, beta, dp, hp)
        E += val
        for a in range(nd):
            acc = 0.0
            for comp in range(7):
                acc += J[comp, a] * dp[comp]
            u = star[v, a // 3]
            grad[3 * u + a % 3] += acc
        if not want_hess:
            continue
        for comp in range(7):
            for b in range(nd):
                acc = 0.0
                for c2 in range(7):
                    acc += hp[comp, c2] * J[c2, b]
                HJ[comp, b] = acc
        for a in range(nd):
            for b in range(nd):
                acc = 0.0
                for comp in range(7):
                    acc += J[comp, a] * HJ[comp, b]
                data[star_pos[v, a, b]] += acc
        for m in range(m_count):
            for ta in range(3):
                for ca in range(3):
                    la = 3 * loc[m, ta] + ca
                    for tb in range(3):
                        for cb in range(3):
                            lb = 3 * loc[m, tb] + cb
                            acc = 0.0
                            for comp in range(7):
                                acc += dp[comp] * hsel[m, comp, 3 * ta + ca, 3 * tb + cb]
                            data[star_pos[v, la, lb]] += acc
    return E


def energy_grad_hess(x, faces, pattern: StarPattern, c0, gamma_eff, *, perp=False, hessian=True):
    """(E_b, gradient (3N,), Hessian data over pattern (nnz,) or None)."""
    n = len(x)
    grad = np.zeros(3 * n)
    data = np.zeros(len(pattern.indices)) if hessian else np.zeros(1)
    E = _assemble(np.ascontiguousarray(x, dtype=np.float64), faces, pattern.star, pattern.size,
                  pattern.star_faces, pattern.roles, pattern.local, pattern.star_pos,
                  float(c0), float(0.5 * c0 * c0 + gamma_eff), bool(perp), bool(hessian), grad, data)
    return E, grad, (data if hessian else None)
