"""Compiled kernels of the midedge bending energy (energy/bending.py): the unit normal of a
triangle and the hinge scalar of a (face, edge) pair, with exact first and second derivatives.

Notation: J is a Jacobian (rows: components, columns: coordinates), v . H the Hessian of the
scalar v . n_hat (a vector's components contracted with the components' Hessians), [w]_x the
cross product matrix ([w]_x z = w x z), eps the Levi-Civita symbol. All scratch arrays are
allocated once per kernel call: the per-hinge work allocates nothing. The two kernels,
hinge_kernel (value, gradient, Hessian) and hinge_kernel_grad (value, gradient), are called by
bending.midedge_s_derivatives and bending.midedge_s_gradient.
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)
#: Helpers compiled into their caller (a call would pass and reference-count the work arrays).
_inline = numba.njit(cache=True, nogil=True, inline="always")

#: The two hinge scalar forms (bending.HINGES), as the kernels' ``form`` argument.
SIN, TAN = 0, 1
#: A hinge is X (12,) = [x, p, q, y] (bending.py's stacking): face f = (x, p, q) and its neighbour
#: g = (y, q, p) across the edge (p, q), both counter-clockwise. Vertex slots of g's corners:
_G_SLOTS = (3, 2, 1)
#: Column of X for each of g's 9 local coordinates (f's local coordinates are X's first 9).
_G_COLS = np.array([3 * _G_SLOTS[u // 3] + u % 3 for u in range(9)])


@_inline
def unit_normal(X, ia, ib, ic, nh, J, Jn, alpha):
    """n_hat = n / r of the triangle whose corners a, b, c are the vertex slots ia, ib, ic of X,
    n = (b - a) x (c - a), r = |n|. Fills nh (3,) = n_hat, Jn (3, 9) = dn/d(a, b, c),
    alpha (9,) = n_hat^T Jn (= dr/d(a, b, c)) and J (3, 9) = dn_hat/d(a, b, c); returns r.

        dn/dv_k = [e_k]_x, e_k the edge facing corner k: e_a = c - b, e_b = a - c, e_c = b - a
        dn_hat = (I - n_hat n_hat^T) dn / r,  so  J = (Jn - n_hat alpha^T) / r.
    """
    slots = (ia, ib, ic)
    for k in range(3):
        o1, o2 = 3 * slots[(k + 1) % 3], 3 * slots[(k + 2) % 3]
        e0, e1, e2 = X[o2] - X[o1], X[o2 + 1] - X[o1 + 1], X[o2 + 2] - X[o1 + 2]
        col = 3 * k
        Jn[0, col], Jn[0, col + 1], Jn[0, col + 2] = 0.0, -e2, e1
        Jn[1, col], Jn[1, col + 1], Jn[1, col + 2] = e2, 0.0, -e0
        Jn[2, col], Jn[2, col + 1], Jn[2, col + 2] = -e1, e0, 0.0
    a, b, c = 3 * ia, 3 * ib, 3 * ic
    u0, u1, u2 = X[b] - X[a], X[b + 1] - X[a + 1], X[b + 2] - X[a + 2]
    v0, v1, v2 = X[c] - X[a], X[c + 1] - X[a + 1], X[c + 2] - X[a + 2]
    n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    r = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    inv_r = 1.0 / r
    nh[0], nh[1], nh[2] = n0 * inv_r, n1 * inv_r, n2 * inv_r
    for u in range(9):
        alpha[u] = nh[0] * Jn[0, u] + nh[1] * Jn[1, u] + nh[2] * Jn[2, u]
        for i in range(3):
            J[i, u] = (Jn[i, u] - nh[i] * alpha[u]) * inv_r
    return r


@_inline
def unit_normal_hessian_dot(v, nh, r, J, Jn, alpha, vJ, out):
    """out (9, 9) = v . H, H (3, 9, 9) the Hessian of n_hat in (a, b, c) (unit_normal's outputs):

        v . H[u, w] = -(alpha_u (v^T J)_w + alpha_w (v^T J)_u) / r
                      - (v . n_hat) (Jn[:, u] . Jn[:, w] - alpha_u alpha_w) / r^2
                      + sigma(P, Q) (v_t . eps[:, j, k]) / r,    v_t = v - (v . n_hat) n_hat,
    for u = (corner P, axis j), w = (corner Q, axis k): the second derivative of n / |n| in n
    contracted twice with Jn, plus the normalisation's Jacobian applied to the cross product's
    constant Hessian d2n_i / (dv_P,j dv_Q,k) = sigma(P, Q) eps_ijk, sigma = +1 if Q follows P in
    the cycle (a, b, c), -1 if P follows Q, 0 for P = Q. vJ (9,) is scratch.
    """
    vn = v[0] * nh[0] + v[1] * nh[1] + v[2] * nh[2]
    for u in range(9):
        vJ[u] = v[0] * J[0, u] + v[1] * J[1, u] + v[2] * J[2, u]
    inv_r2 = 1.0 / (r * r)
    for u in range(9):
        for w in range(u, 9):
            jj = Jn[0, u] * Jn[0, w] + Jn[1, u] * Jn[1, w] + Jn[2, u] * Jn[2, w] - alpha[u] * alpha[w]
            val = -(alpha[u] * vJ[w] + alpha[w] * vJ[u]) / r - vn * jj * inv_r2
            out[u, w] = val
            out[w, u] = val
    _add_cross_hessian_dot((v[0] - vn * nh[0]) / r, (v[1] - vn * nh[1]) / r, (v[2] - vn * nh[2]) / r, out)


@_inline
def _add_cross_hessian_dot(t0, t1, t2, out):
    """out (9, 9) += t . d2n, t = (t0, t1, t2), d2n the constant Hessian of n = (b - a) x (c - a) in (a, b, c):
    d2n_i / (dv_P,j dv_Q,k) = sigma(P, Q) eps_ijk (sigma as in unit_normal_hessian_dot), so
    t . d2n is -[t]_x on the blocks (P, P + 1) and its transpose [t]_x on (P + 1, P)."""
    for P in range(3):
        p, q = 3 * P, 3 * ((P + 1) % 3)
        # -[t]_x = [[0, t2, -t1], [-t2, 0, t0], [t1, -t0, 0]]
        out[p, q + 1] += t2
        out[p, q + 2] -= t1
        out[p + 1, q] -= t2
        out[p + 1, q + 2] += t0
        out[p + 2, q] += t1
        out[p + 2, q + 1] -= t0
        out[q + 1, p] += t2
        out[q + 2, p] -= t1
        out[q, p + 1] -= t2
        out[q + 2, p + 1] += t0
        out[q, p + 2] += t1
        out[q + 1, p + 2] -= t0


@_jit
def unit_normal_hessian(X, ia, ib, ic, H):
    """H (3, 9, 9): the full Hessian of n_hat (component i is e_i . H), for tests and reading."""
    nh, alpha, J, Jn = np.empty(3), np.empty(9), np.empty((3, 9)), np.empty((3, 9))
    r = unit_normal(X, ia, ib, ic, nh, J, Jn, alpha)
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        unit_normal_hessian_dot(e, nh, r, J, Jn, alpha, np.empty(9), H[i])
    return nh


@_inline
def _phi(form, w, mu):
    """The hinge scalar as a function of w = n_g . (x - p) and mu = |n_f + n_g|^2, with its
    derivatives (phi, phi_w, phi_mu, phi_wmu, phi_mumu) (phi_ww = 0 for both forms):
        sin: phi = w / sqrt(mu) = h sin(theta/2),    tan: phi = 2 w / mu = h tan(theta/2),
    as w = h sin(theta) and mu = 2 + 2 cos(theta) = 4 cos^2(theta/2) (h the height of x over the
    edge, theta the dihedral turning angle)."""
    if form == TAN:
        inv = 1.0 / mu
        return 2.0 * w * inv, 2.0 * inv, -2.0 * w * inv * inv, -2.0 * inv * inv, 4.0 * w * inv * inv * inv
    inv_sqrt = 1.0 / np.sqrt(mu)
    inv_15 = inv_sqrt / mu
    return w * inv_sqrt, inv_sqrt, -0.5 * w * inv_15, -0.5 * inv_15, 0.75 * w * inv_15 / mu


@_jit
def _scratch():
    """Work arrays of _hinge, allocated once per kernel call: n_f, n_g, d, m (3,), alpha_f, alpha_g (9,), J_f, J_g, Jn_f, Jn_g
    (3, 9), M (3, 12), dw, dmu (12,), m . Hf and (.) . Hg (9, 9), their vectors cf, cg (3,), and
    unit_normal_hessian_dot's (9,)."""
    return (np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(9), np.empty(9),
            np.empty((3, 9)), np.empty((3, 9)), np.empty((3, 9)), np.empty((3, 9)),
            np.empty((3, 12)), np.empty(12), np.empty(12), np.empty((9, 9)), np.empty((9, 9)),
            np.empty(3), np.empty(3), np.empty(9))


@_inline
def _hinge(X, form, g, h, sc):
    """One hinge X (12,) = [x, p, q, y]: returns s, fills g (12,) and h (12, 12).

    With d = x - p, w = n_g . d, m = n_f + n_g, mu = m . m and M = dm/dX (3, 12):
        dw = Jg^T d (on g's columns) + n_g (x's) - n_g (p's),         dmu = 2 M^T m,
        ds = phi_w dw + phi_mu dmu  (phi: _phi),
    and the Hessian from _hinge_hessian.
    """
    nf, ng, d, m, af, ag, Jf, Jg, Jnf, Jng, M, dw, dmu, Cf, Cg, cf, cg, work9 = sc
    rf = unit_normal(X, 0, 1, 2, nf, Jf, Jnf, af)
    rg = unit_normal(X, 3, 2, 1, ng, Jg, Jng, ag)
    for i in range(3):
        d[i] = X[i] - X[3 + i]
        m[i] = nf[i] + ng[i]
    w = ng[0] * d[0] + ng[1] * d[1] + ng[2] * d[2]
    mu = m[0] * m[0] + m[1] * m[1] + m[2] * m[2]
    for i in range(3):
        for u in range(9):
            M[i, u] = Jf[i, u]
        for u in range(9, 12):
            M[i, u] = 0.0
        for u in range(9):
            M[i, _G_COLS[u]] += Jg[i, u]
    dw[:] = 0.0
    for u in range(9):
        dw[_G_COLS[u]] = d[0] * Jg[0, u] + d[1] * Jg[1, u] + d[2] * Jg[2, u]
    for i in range(3):
        dw[i] += ng[i]
        dw[3 + i] -= ng[i]
    for u in range(12):
        dmu[u] = 2.0 * (m[0] * M[0, u] + m[1] * M[1, u] + m[2] * M[2, u])
    phi, phi_w, phi_mu, phi_wmu, phi_mumu = _phi(form, w, mu)
    for u in range(12):
        g[u] = phi_w * dw[u] + phi_mu * dmu[u]
    # The normal Hessians enter only through two contractions: (2 phi_mu m) . Hf and
    # (2 phi_mu m + phi_w d) . Hg.
    for i in range(3):
        cf[i] = 2.0 * phi_mu * m[i]
        cg[i] = 2.0 * phi_mu * m[i] + phi_w * d[i]
    unit_normal_hessian_dot(cf, nf, rf, Jf, Jnf, af, work9, Cf)
    unit_normal_hessian_dot(cg, ng, rg, Jg, Jng, ag, work9, Cg)
    _hinge_hessian(h, phi_w, phi_mu, phi_wmu, phi_mumu, M, dw, dmu, Jg, Cf, Cg)
    return phi


@_inline
def _hinge_hessian(h, phi_w, phi_mu, phi_wmu, phi_mumu, M, dw, dmu, Jg, Cf, Cg):
    """h (12, 12) = d2s of _hinge, from Cf = (2 phi_mu m) . Hf and Cg = (2 phi_mu m + phi_w d) . Hg:
        d2w = d . Hg + dd^T Jg + Jg^T dd  (dd = d(x - p)/dX),     d2mu = 2 (M^T M + m . Hf + m . Hg),
        d2s = phi_w d2w + phi_mu d2mu + phi_wmu (dw dmu^T + dmu dw^T) + phi_mumu dmu dmu^T
    (phi_ww = 0), Hf and Hg on their faces' columns."""
    for u in range(12):
        for v in range(u, 12):
            mm = M[0, u] * M[0, v] + M[1, u] * M[1, v] + M[2, u] * M[2, v]
            h[u, v] = (2.0 * phi_mu * mm + phi_wmu * (dw[u] * dmu[v] + dmu[u] * dw[v])
                       + phi_mumu * dmu[u] * dmu[v])
    for u in range(9):
        gu = _G_COLS[u]
        for v in range(9):
            h[u, v] += Cf[u, v]
            h[gu, _G_COLS[v]] += Cg[u, v]
        for i in range(3):  # phi_w (dd^T Jg + Jg^T dd): dd/dx = I, dd/dp = -I
            t = phi_w * Jg[i, u]
            h[gu, i] += t
            h[i, gu] += t
            h[gu, 3 + i] -= t
            h[3 + i, gu] -= t
    for u in range(12):  # exactly symmetric: the upper triangle, mirrored
        for v in range(u + 1, 12):
            h[v, u] = h[u, v]


@_jit
def hinge_kernel(X, form, s, g, h):
    """Rows of X (n, 12) = [x, p, q, y]: s (n,), gradient g (n, 12), Hessian h (n, 12, 12)."""
    sc = _scratch()
    for e in range(X.shape[0]):
        s[e] = _hinge(X[e], form, g[e], h[e], sc)


@_inline
def _normal(X, ia, ib, ic, nh):
    """n_hat = n / r (into nh) of corners a, b, c = slots ia, ib, ic of X, n = (b - a) x (c - a);
    returns r = |n|."""
    a, b, c = 3 * ia, 3 * ib, 3 * ic
    u0, u1, u2 = X[b] - X[a], X[b + 1] - X[a + 1], X[b + 2] - X[a + 2]
    v0, v1, v2 = X[c] - X[a], X[c + 1] - X[a + 1], X[c + 2] - X[a + 2]
    n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    r = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    inv_r = 1.0 / r  # as unit_normal, so that both kernels give the same s to the bit
    nh[0], nh[1], nh[2] = n0 * inv_r, n1 * inv_r, n2 * inv_r
    return r


@_inline
def _add_normal_dot_gradient(X, ia, ib, ic, nh, r, v, g):
    """g[slot k] += d(v . n_hat)/dv_k = t x e_k for each corner k, t = (v - (v . n_hat) n_hat) / r
    (v fixed, e_k as in unit_normal): dn_hat = (I - n_hat n_hat^T) dn / r with dn = e_k x dv_k,
    and t . (e_k x dv_k) = (t x e_k) . dv_k."""
    vn = v[0] * nh[0] + v[1] * nh[1] + v[2] * nh[2]
    t0, t1, t2 = (v[0] - vn * nh[0]) / r, (v[1] - vn * nh[1]) / r, (v[2] - vn * nh[2]) / r
    slots = (ia, ib, ic)
    for k in range(3):
        o1, o2 = 3 * slots[(k + 1) % 3], 3 * slots[(k + 2) % 3]
        e0, e1, e2 = X[o2] - X[o1], X[o2 + 1] - X[o1 + 1], X[o2 + 2] - X[o1 + 2]
        o = 3 * slots[k]
        g[o] += t1 * e2 - t2 * e1
        g[o + 1] += t2 * e0 - t0 * e2
        g[o + 2] += t0 * e1 - t1 * e0


@_inline
def _hinge_gradient(X, form, g, nf, ng, zf, zg):
    """One hinge without the Hessian: returns s, fills g (12,). By _hinge's chain rule,
    ds = d(zf . n_f) + d(zg . n_g) + phi_w (n_g on x, -n_g on p) at fixed vectors
    zf = 2 phi_mu m and zg = 2 phi_mu m + phi_w d (the Jacobians never formed)."""
    rf = _normal(X, 0, 1, 2, nf)
    rg = _normal(X, 3, 2, 1, ng)
    w, mu = 0.0, 0.0
    for i in range(3):
        w += ng[i] * (X[i] - X[3 + i])
        mu += (nf[i] + ng[i]) ** 2
    phi, phi_w, phi_mu, _, _ = _phi(form, w, mu)
    for i in range(3):
        zf[i] = 2.0 * phi_mu * (nf[i] + ng[i])
        zg[i] = zf[i] + phi_w * (X[i] - X[3 + i])
        g[i] = phi_w * ng[i]
        g[3 + i] = -phi_w * ng[i]
    g[6:] = 0.0
    _add_normal_dot_gradient(X, 0, 1, 2, nf, rf, zf, g)
    _add_normal_dot_gradient(X, 3, 2, 1, ng, rg, zg, g)
    return phi


@_jit
def hinge_kernel_grad(X, form, s, g):
    """As hinge_kernel without the Hessian."""
    nf, ng, zf, zg = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for e in range(X.shape[0]):
        s[e] = _hinge_gradient(X[e], form, g[e], nf, ng, zf, zg)
