"""Small robust fits shared by the outline and rim stages: circles and closed curves r(phi)."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np


@dataclass(frozen=True)
class CircleFit:
    """Circle (x, y, r) in pixels with 1-sigma uncertainties; ``inliers`` marks the points kept."""

    x: float
    y: float
    r: float
    x_sd: float
    y_sd: float
    r_sd: float
    rms: float
    inliers: np.ndarray
    # Largest significant harmonic (order 2..12) of the radial residuals, relative to r, and its order
    # (see :func:`outline_modulation`); 0 when none stands out of the residual noise, NaN when the points
    # cannot measure one (gaps) or the fit gives one beyond OUTLINE_MODULATION_BOUND (a failed fit).
    modulation: float = 0.0
    modulation_order: int = 0


def _kasa(x, y):
    """Algebraic circle fit: x^2 + y^2 + D x + E y + F = 0 by linear least squares (Kasa 1976)."""
    A = np.column_stack([x, y, np.ones_like(x)])
    b = -(x * x + y * y)
    (D, E, F), *_ = np.linalg.lstsq(A, b, rcond=None)
    cx, cy = -D / 2, -E / 2
    return cx, cy, np.sqrt(max(cx * cx + cy * cy - F, 1e-12))


# The W corners of a deep polygonal state push the crest to 1.05-1.09 R and the silhouette's W-fold harmonic
# to 1-5 % of R (solver shells, docs/image.md): a larger outline harmonic is a fit that failed, not a shape.
OUTLINE_MODULATION_BOUND = 0.1
# Fewest edge points a circle is fitted to (three determine one; eight leave its residual scatter,
# hence its covariance and outlier cut, estimated from five degrees of freedom).
CIRCLE_POINTS_MIN = 8
# Outlier cut of the circle fits, in robust sigmas (1.4826 MAD) of the edge points' scatter: Tukey's
# usual 3, beyond which a Gaussian scatter leaves 0.3 % of points.
OUTLIER_SIGMAS = 3.0
# Floors of that cut in pixels: the residual scatter of a perfect synthetic circle is ~0 (fit_circle),
# and the edge points' noise from neighbouring rays is at least sub-pixel quantisation (fit_silhouette).
RESIDUAL_FLOOR_PX = 0.05
EDGE_NOISE_FLOOR_PX = 0.5


def outline_modulation(x, y, fit: CircleFit, *, kmax: int = 12, corr_len: float = 1.0,
                       snr_min: float = 5.0) -> tuple[float, int]:
    """Largest significant harmonic of the radial residuals d_i - r, orders 2 <= k <= kmax.

    Order k is read from the fit of sum_{j <= k} a_j cos j phi + b_j sin j phi (the orders above it left in
    the residual) and is significant when its Wald statistic z^2 = (a_k, b_k) C^-1 (a_k, b_k)^T exceeds
    ``snr_min``^2, C the coefficients' covariance s^2 (A^T A)^-1 from that fit's residual scatter s,
    inflated by corr_len. On a full turn this is a_k > snr_min sqrt(2 / n) s (orthogonal harmonics); over
    part of a turn C grows where the gap leaves an order undetermined, and a fit of all kmax orders at once
    lets them trade off in the gap (small capsules seen over 240 deg read 2-fold amplitudes of 1e3-1e5 % of
    R so). Returns (sqrt(a_k^2 + b_k^2) / r, k) for the largest significant one, (0, 0) if none, (NaN, 0)
    if it is beyond OUTLINE_MODULATION_BOUND (a failed fit, not a shape).
    """
    x, y = np.asarray(x, float)[fit.inliers], np.asarray(y, float)[fit.inliers]
    if len(x) < 4 * kmax + 8:
        return 0.0, 0
    ph = np.arctan2(y - fit.y, x - fit.x)
    res = np.hypot(x - fit.x, y - fit.y) - fit.r
    best = (0.0, 0)
    for k in range(2, kmax + 1):
        j = np.arange(1, k + 1)
        A = np.column_stack([np.ones_like(ph), np.cos(ph[:, None] * j), np.sin(ph[:, None] * j)])
        coef, *_ = np.linalg.lstsq(A, res, rcond=None)
        s2 = np.mean((res - A @ coef) ** 2) * max(corr_len, 1.0)
        cols = [k, 2 * k]  # cos k phi, sin k phi
        v = coef[cols]
        cov = s2 * np.linalg.pinv(A.T @ A)[np.ix_(cols, cols)]
        z2 = v @ np.linalg.pinv(cov) @ v if s2 > 0 else np.inf
        if z2 > snr_min ** 2 and np.hypot(*v) > best[0]:
            best = (float(np.hypot(*v)), k)
    if best[0] / fit.r > OUTLINE_MODULATION_BOUND:
        return float("nan"), 0
    return best[0] / fit.r, best[1]


def fit_circle(x, y, *, corr_len: float = 1.0, n_iter: int = 6) -> CircleFit | None:
    """Geometric circle fit minimising sum (|p_i - c| - r)^2 with Tukey-style outlier rejection.

    Start from the algebraic fit, then Gauss-Newton; points beyond 3 robust sigmas (1.4826 MAD) are
    dropped and the fit repeated. The covariance is s^2 (J^T J)^-1 from the residual scatter s, inflated by
    sqrt(corr_len) because neighbouring edge points (closer than the blur) are not independent.
    Returns None when fewer than CIRCLE_POINTS_MIN points survive.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if len(x) < CIRCLE_POINTS_MIN:
        return None
    keep = np.ones(len(x), bool)
    cx, cy, r = _kasa(x, y)
    for _ in range(n_iter):
        xs, ys = x[keep], y[keep]
        for _gn in range(8):
            dx, dy = xs - cx, ys - cy
            d = np.hypot(dx, dy)
            d = np.where(d > 0, d, 1e-12)
            res = d - r
            J = np.column_stack([-dx / d, -dy / d, -np.ones_like(d)])
            step, *_ = np.linalg.lstsq(J, -res, rcond=None)
            cx, cy, r = cx + step[0], cy + step[1], r + step[2]
            if np.abs(step).max() < 1e-6:
                break
        res_all = np.hypot(x - cx, y - cy) - r
        sig = 1.4826 * np.median(np.abs(res_all[keep] - np.median(res_all[keep])))
        new = np.abs(res_all) <= max(OUTLIER_SIGMAS * sig, RESIDUAL_FLOOR_PX)
        if new.sum() < CIRCLE_POINTS_MIN:
            return None
        if np.array_equal(new, keep):
            break
        keep = new
    xs, ys = x[keep], y[keep]
    dx, dy = xs - cx, ys - cy
    d = np.hypot(dx, dy)
    res = d - r
    J = np.column_stack([-dx / d, -dy / d, -np.ones_like(d)])
    dof = max(len(xs) - 3, 1)
    s2 = float(res @ res) / dof
    try:
        cov = s2 * np.linalg.inv(J.T @ J) * max(corr_len, 1.0)
    except np.linalg.LinAlgError:
        return None
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    return CircleFit(float(cx), float(cy), float(r), float(sd[0]), float(sd[1]), float(sd[2]),
                     float(np.sqrt(s2)), keep)


def _in_annulus(c, phi, x0, y0, r_lo, r_hi):
    """Whether circle c crosses every ray from (x0, y0) at angle phi (y up) between r_lo and r_hi."""
    ux, uy = np.cos(phi), -np.sin(phi)
    bx, by = x0 - c.x, y0 - c.y
    b = bx * ux + by * uy
    disc = b * b - (bx * bx + by * by - c.r * c.r)
    if np.any(disc < 0):
        return False
    t = -b + np.sqrt(disc)  # the ray's exit from the circle (the centre (x0, y0) lies inside it)
    return bool(np.all((t >= r_lo) & (t <= r_hi)))


SILHOUETTE_SECTORS = 12  # azimuth sectors whose triples seed fit_silhouette's candidate circles
# Fewest points in a triple of sectors whose circle is scored (two per sector: a circle through the
# triple, not through three isolated points).
TRIPLE_POINTS_MIN = 6


def _best_sector_circle(x, y, phi, tol):
    """Of the algebraic (Kasa) circles through the points of each triple of azimuth sectors, the one with
    the most points within ``tol`` of it (the larger on ties); None if no triple has TRIPLE_POINTS_MIN points. The normal
    equations of a union are the sums of its sectors' (all triples solved in one batch)."""
    sector = np.minimum((np.mod(phi, 2 * np.pi) / (2 * np.pi) * SILHOUETTE_SECTORS).astype(int),
                        SILHOUETTE_SECTORS - 1)
    x0, y0 = float(np.mean(x)), float(np.mean(y))  # centred: the normal equations stay well conditioned
    x, y = x - x0, y - y0
    A = np.column_stack([x, y, np.ones_like(x)])
    b = -(x * x + y * y)
    M = np.zeros((SILHOUETTE_SECTORS, 3, 3))
    v = np.zeros((SILHOUETTE_SECTORS, 3))
    np.add.at(M, sector, A[:, :, None] * A[:, None, :])
    np.add.at(v, sector, A * b[:, None])
    n = np.bincount(sector, minlength=SILHOUETTE_SECTORS)
    tri = np.array([t for t in combinations(range(SILHOUETTE_SECTORS), 3) if n[list(t)].sum() >= TRIPLE_POINTS_MIN])
    if len(tri) == 0:
        return None
    Mt, vt = M[tri].sum(axis=1), v[tri].sum(axis=1)
    ok = np.abs(np.linalg.det(Mt)) > 1e-12 * np.abs(Mt).max(axis=(1, 2)) ** 3
    if not ok.any():
        return None
    D, E, F = np.linalg.solve(Mt[ok], vt[ok][:, :, None])[:, :, 0].T
    cx, cy = -D / 2, -E / 2
    r = np.sqrt(np.maximum(cx * cx + cy * cy - F, 1e-12))
    hits = (np.abs(np.hypot(x[None, :] - cx[:, None], y[None, :] - cy[:, None]) - r[:, None]) <= tol).sum(axis=1)
    i = np.lexsort((r, hits))[-1]
    return float(cx[i]) + x0, float(cy[i]) + y0, float(r[i])


def fit_silhouette(x, y, phi, *, corr_len: float = 1.0, searched=None) -> CircleFit | None:
    """fit_circle of a convex body's outermost edge, dropping an arc of points that lies on an inner edge.

    Where one side of a capsule is unlit (reflected light, dark background) its limb has the background's
    intensity and the outermost edge on those rays is the dimple's, 15-25 % of R inside: fit_circle's
    compromise circle is then small and off-centre and its residual a step (harmonics 2-4 of several % of
    R, read as a k-fold outline). Circles through the points of every triple of azimuth sectors (``phi``,
    the rays' angles) are scored by the points within 3 noise sigmas of them (noise from neighbouring rays'
    radius differences); about the best one, points more than OUTLINE_MODULATION_BOUND x R inside (deeper
    than any shape of the silhouette) are not on it. fit_circle of the rest replaces the plain fit when no
    point lies that far outside the best circle (a convex silhouette has nothing beyond it) and, given
    ``searched`` = (x0, y0, r_lo, r_hi), the annulus the rays were searched in, the new circle lies in it
    at every ray angle (a circle the rays did not search is not measured by them).
    """
    x, y, phi = (np.asarray(a, float) for a in (x, y, phi))
    first = fit_circle(x, y, corr_len=corr_len)
    if first is None or len(x) < 4 * SILHOUETTE_SECTORS:
        return first
    d = np.hypot(x - first.x, y - first.y)[np.argsort(phi)]
    # OUTLIER_SIGMAS of the edge points' noise (neighbouring rays' radius differences), at least half a pixel.
    tol = max(OUTLIER_SIGMAS * 1.4826 * np.median(np.abs(np.diff(d))) / np.sqrt(2.0), EDGE_NOISE_FLOOR_PX)
    best = _best_sector_circle(x, y, phi, tol)
    if best is None:
        return first
    res = np.hypot(x - best[0], y - best[1]) - best[2]
    inner = res < -OUTLINE_MODULATION_BOUND * best[2]
    if not inner.any() or np.any(res > OUTLINE_MODULATION_BOUND * best[2]) or (~inner).sum() < CIRCLE_POINTS_MIN:
        return first
    rest = fit_circle(x[~inner], y[~inner], corr_len=corr_len)
    if rest is None or (searched is not None and not _in_annulus(rest, phi, *searched)):
        return first
    keep = np.zeros(len(x), bool)
    keep[np.nonzero(~inner)[0][rest.inliers]] = True
    return CircleFit(rest.x, rest.y, rest.r, rest.x_sd, rest.y_sd, rest.r_sd, rest.rms, keep)


@dataclass(frozen=True)
class FourierCurve:
    """Closed curve r(phi) = a0 + sum_k a_k cos k phi + b_k sin k phi about a fixed centre.

    coef_cos[k], coef_sin[k] (k = 0..K, coef_sin[0] = 0) with standard errors; sigma is the robust
    residual scatter, n_eff the number of independent samples used for the errors.
    """

    coef_cos: np.ndarray
    coef_sin: np.ndarray
    se_cos: np.ndarray
    se_sin: np.ndarray
    sigma: float
    n_eff: float
    inliers: np.ndarray

    def __call__(self, phi):
        k = np.arange(len(self.coef_cos))
        phi = np.asarray(phi, float)[..., None]
        return np.sum(self.coef_cos * np.cos(k * phi) + self.coef_sin * np.sin(k * phi), axis=-1)

    def amplitude(self):
        return np.hypot(self.coef_cos, self.coef_sin)

    def amplitude_se(self):
        return np.sqrt((self.se_cos ** 2 + self.se_sin ** 2) / 2.0)


# Curvature penalty of the Fourier fit, relative to the data's weight at the highest order (see fit_fourier).
SMOOTH_REL = 1e-3


def fit_fourier(phi, r, order: int, *, corr_len: float = 1.0, n_iter: int = 5,
                smooth: float = SMOOTH_REL) -> FourierCurve | None:
    """Robust linear least-squares Fourier series of r(phi), order K, dropping > 3.5 robust sigma outliers.

    A small curvature penalty lam sum_k k^4 (a_k^2 + b_k^2) (the integral of (d2r/dphi2)^2), with
    lam = smooth (n / 2) / K^4, i.e. ``smooth`` of the data's own weight at k = K, fixes the combinations
    that the points do not determine: without it an order-48 series diverges through a gap of a few
    degrees left by missing or rejected points (seen as a spike to the outline, and a broadband spectrum
    that hid the fold harmonics); where points are dense it changes nothing measurable.
    """
    phi = np.asarray(phi, float)
    r = np.asarray(r, float)
    k = np.arange(order + 1)
    A = np.concatenate([np.cos(np.outer(phi, k)), np.sin(np.outer(phi, k[1:]))], axis=1)
    keep = np.isfinite(r)
    if keep.sum() < 2 * order + 8:
        return None
    lam = smooth * 0.5 * len(phi) / max(order, 1) ** 4
    pen = lam * np.concatenate([k, k[1:]]).astype(float) ** 4

    def solve(rows):
        G = A[rows].T @ A[rows] + np.diag(pen)
        return np.linalg.solve(G, A[rows].T @ r[rows]), G

    for _ in range(n_iter):
        c, _G = solve(keep)
        res = r - A @ c
        sig = 1.4826 * np.median(np.abs(res[keep]))
        new = np.isfinite(r) & (np.abs(res) <= max(3.5 * sig, 1e-3))
        if new.sum() < 2 * order + 8 or np.array_equal(new, keep):
            break
        keep = new
    c, G = solve(keep)
    res = (r - A @ c)[keep]
    dof = max(keep.sum() - A.shape[1], 1)
    s2 = float(res @ res) / dof
    Gi = np.linalg.inv(G)
    cov = s2 * (Gi @ (A[keep].T @ A[keep]) @ Gi) * max(corr_len, 1.0)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    n = order + 1
    cc, ss = c[:n], np.concatenate([[0.0], c[n:]])
    sc, sss = se[:n], np.concatenate([[0.0], se[n:]])
    return FourierCurve(cc, ss, sc, sss, float(np.sqrt(s2)), float(keep.sum() / max(corr_len, 1.0)), keep)


@dataclass(frozen=True)
class EllipseFit:
    """Closed curve p(t) = c + M (cos t, sin t) fitted to points (pixels, y down as in the image).

    ``M`` (2 x 2) maps the unit circle onto the ellipse; ``a`` >= ``b`` are its semi-axes (the singular
    values of M), ``minor_dir`` the unit image vector of the minor axis. ``cov`` is the covariance of
    (cx, cy, M00, M01, M10, M11); ``a_sd``, ``b_sd`` propagate it. A tilted circle projects to such an
    ellipse (orthographic view): its centre is the projected centre, ``a`` the circle's radius.
    """

    cx: float
    cy: float
    M: np.ndarray
    a: float
    b: float
    a_sd: float
    b_sd: float
    minor_dir: np.ndarray
    cov: np.ndarray
    rms: float
    inliers: np.ndarray

    def to_frame(self, x, y):
        """Points -> (t, rho) in the ellipse's own frame, u = M^-1 (p - c) = rho (cos t, sin t)."""
        u = np.linalg.solve(self.M, np.vstack([np.asarray(x, float) - self.cx, np.asarray(y, float) - self.cy]))
        return np.arctan2(u[1], u[0]), np.hypot(u[0], u[1])

    def from_frame(self, t, rho):
        """(t, rho) in the ellipse's frame -> image points (x, y)."""
        u = np.vstack([rho * np.cos(t), rho * np.sin(t)])
        p = self.M @ u
        return self.cx + p[0], self.cy + p[1]


def _axes(m):
    s = np.linalg.svd(np.asarray(m, float).reshape(2, 2), compute_uv=False)
    return s[0], s[1]


def _conic_start(x, y):
    """Centre and M of the algebraic conic fit (A x^2 + B xy + C y^2 + D x + E y + F = 0, |coef| = 1, on
    centred and scaled points): exact for points on an ellipse; the circle through the points' mean if
    the conic is not an ellipse."""
    m = np.array([np.mean(x), np.mean(y)])
    s = float(np.mean(np.hypot(x - m[0], y - m[1]))) or 1.0
    u, v = (x - m[0]) / s, (y - m[1]) / s
    D = np.column_stack([u * u, u * v, v * v, u, v, np.ones_like(u)])
    A, B, C, Dx, Ey, F = np.linalg.svd(D, full_matrices=False)[2][-1]
    Q = np.array([[A, B / 2], [B / 2, C]])
    if np.linalg.det(Q) > 0:
        c = np.linalg.solve(2 * Q, -np.array([Dx, Ey]))
        f = F + 0.5 * (Dx * c[0] + Ey * c[1])
        lam, V = np.linalg.eigh(Q)
        if np.all(-f / lam > 0):
            return m + s * c, s * V @ np.diag(np.sqrt(-f / lam))
    return m, np.eye(2) * s


def fit_ellipse(x, y, *, corr_len: float = 1.0, n_iter: int = 200) -> EllipseFit | None:
    """Ellipse p_i = c + M (cos t_i, sin t_i) by alternating least squares (robust, 3.5 sigma).

    For fixed parameters t_i the model is linear in (c, M); t_i is then re-read as the angle of
    M^-1 (p_i - c). Started from the circle fit, this converges in a few passes for the near-circular
    to 0.6-axis-ratio curves of tilted rims (linearly: up to n_iter passes, stopping at 1e-6 px). A W-fold modulation (W >= 3) of the points is orthogonal to
    the model's harmonics (0 and 1 in t) and stays in the residuals. The covariance is the linear
    least-squares one, s^2 (A^T A)^-1, inflated by ``corr_len`` (neighbouring rim points are correlated).
    Returns None with fewer than 12 points.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 12:
        return None
    keep = ok.copy()
    c, M = _conic_start(x[ok], y[ok])
    P = np.vstack([x, y])
    for it in range(n_iter):
        u = np.linalg.solve(M, np.where(ok, P - c[:, None], 0.0))
        t = np.arctan2(u[1], u[0])
        A = np.column_stack([np.ones_like(t), np.cos(t), np.sin(t)])  # x = cx + M00 cos + M01 sin
        cx_, *_ = np.linalg.lstsq(A[keep], x[keep], rcond=None)
        cy_, *_ = np.linalg.lstsq(A[keep], y[keep], rcond=None)
        c_new = np.array([cx_[0], cy_[0]])
        M_new = np.array([[cx_[1], cx_[2]], [cy_[1], cy_[2]]])
        if abs(np.linalg.det(M_new)) < 1e-9:
            return None
        res = np.hypot(x - (A @ cx_), y - (A @ cy_))
        sig = 1.4826 * np.median(res[keep])
        new = ok & (res <= max(3.5 * sig, 1e-3))
        done = np.allclose(M_new, M, atol=1e-6) and np.allclose(c_new, c, atol=1e-6) and np.array_equal(new, keep)
        c, M = c_new, M_new
        if new.sum() >= 12:
            keep = new
        if done:
            break
    n = int(keep.sum())
    rx, ry = x[keep] - A[keep] @ cx_, y[keep] - A[keep] @ cy_
    s2 = float(rx @ rx + ry @ ry) / max(2 * n - 6, 1)
    G = np.linalg.pinv(A[keep].T @ A[keep]) * s2 * max(corr_len, 1.0)
    cov = np.zeros((6, 6))
    cov[np.ix_([0, 2, 3], [0, 2, 3])] = G
    cov[np.ix_([1, 4, 5], [1, 4, 5])] = G
    # Semi-axes' sd by a finite-difference Jacobian of the singular values in (M00, M01, M10, M11).
    m0 = M.ravel()
    J = np.zeros((2, 4))
    for k in range(4):
        h = 1e-6 * max(1.0, abs(m0[k]))
        e = np.zeros(4)
        e[k] = h
        J[:, k] = (np.array(_axes(m0 + e)) - np.array(_axes(m0 - e))) / (2 * h)
    cm = cov[2:, 2:]
    sab = np.sqrt(np.clip(np.diag(J @ cm @ J.T), 0, None))
    U, S, _ = np.linalg.svd(M)
    return EllipseFit(float(c[0]), float(c[1]), M, float(S[0]), float(S[1]), float(sab[0]), float(sab[1]),
                      U[:, 1].copy(), cov, float(np.sqrt(s2)), keep)
