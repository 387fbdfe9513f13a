"""Small robust fits shared by the outline and rim stages: circles and closed curves r(phi)."""

from __future__ import annotations

from dataclasses import dataclass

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
    # (see :func:`outline_modulation`); 0 when none stands out of the residual noise.
    modulation: float = 0.0
    modulation_order: int = 0


def _kasa(x, y):
    """Algebraic circle fit: x^2 + y^2 + D x + E y + F = 0 by linear least squares (Kasa 1976)."""
    A = np.column_stack([x, y, np.ones_like(x)])
    b = -(x * x + y * y)
    (D, E, F), *_ = np.linalg.lstsq(A, b, rcond=None)
    cx, cy = -D / 2, -E / 2
    return cx, cy, np.sqrt(max(cx * cx + cy * cy - F, 1e-12))


def outline_modulation(x, y, fit: CircleFit, *, kmax: int = 12, corr_len: float = 1.0,
                       snr_min: float = 5.0) -> tuple[float, int]:
    """Largest harmonic of the radial residuals d_i - r = sum_k a_k cos k phi + b_k sin k phi, 2 <= k <= kmax.

    Returns (sqrt(a_k^2 + b_k^2) / r, k) for the largest one if it exceeds ``snr_min`` standard errors
    (residual scatter after the fit, sqrt(2 / n) per coefficient, inflated by sqrt(corr_len)), else (0, 0).
    """
    x, y = np.asarray(x, float)[fit.inliers], np.asarray(y, float)[fit.inliers]
    if len(x) < 4 * kmax + 8:
        return 0.0, 0
    ph = np.arctan2(y - fit.y, x - fit.x)
    res = np.hypot(x - fit.x, y - fit.y) - fit.r
    k = np.arange(1, kmax + 1)
    A = np.column_stack([np.ones_like(ph), np.cos(ph[:, None] * k), np.sin(ph[:, None] * k)])
    coef, *_ = np.linalg.lstsq(A, res, rcond=None)
    amp = np.hypot(coef[1:kmax + 1], coef[kmax + 1:])[1:]  # orders 2..kmax
    se = np.std(res - A @ coef) * np.sqrt(2.0 / len(x) * max(corr_len, 1.0))
    j = int(np.argmax(amp))
    if not amp[j] > snr_min * se:
        return 0.0, 0
    return float(amp[j] / fit.r), j + 2


def fit_circle(x, y, *, corr_len: float = 1.0, n_iter: int = 6) -> CircleFit | None:
    """Geometric circle fit minimising sum (|p_i - c| - r)^2 with Tukey-style outlier rejection.

    Start from the algebraic fit, then Gauss-Newton; points beyond 3 robust sigmas (1.4826 MAD) are
    dropped and the fit repeated. The covariance is s^2 (J^T J)^-1 from the residual scatter s, inflated by
    sqrt(corr_len) because neighbouring edge points (closer than the blur) are not independent.
    Returns None when fewer than 8 points survive.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if len(x) < 8:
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
        new = np.abs(res_all) <= max(3.0 * sig, 0.05)
        if new.sum() < 8:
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


def fit_fourier(phi, r, order: int, *, corr_len: float = 1.0, n_iter: int = 5) -> FourierCurve | None:
    """Robust linear least-squares Fourier series of r(phi), order K, dropping > 3.5 robust sigma outliers."""
    phi = np.asarray(phi, float)
    r = np.asarray(r, float)
    k = np.arange(order + 1)
    A = np.concatenate([np.cos(np.outer(phi, k)), np.sin(np.outer(phi, k[1:]))], axis=1)
    keep = np.isfinite(r)
    if keep.sum() < 2 * order + 8:
        return None
    for _ in range(n_iter):
        c, *_ = np.linalg.lstsq(A[keep], r[keep], rcond=None)
        res = r - A @ c
        sig = 1.4826 * np.median(np.abs(res[keep]))
        new = np.isfinite(r) & (np.abs(res) <= max(3.5 * sig, 1e-3))
        if new.sum() < 2 * order + 8 or np.array_equal(new, keep):
            break
        keep = new
    c, *_ = np.linalg.lstsq(A[keep], r[keep], rcond=None)
    res = (r - A @ c)[keep]
    dof = max(keep.sum() - A.shape[1], 1)
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.pinv(A[keep].T @ A[keep]) * max(corr_len, 1.0)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    n = order + 1
    cc, ss = c[:n], np.concatenate([[0.0], c[n:]])
    sc, sss = se[:n], np.concatenate([[0.0], se[n:]])
    return FourierCurve(cc, ss, sc, sss, float(np.sqrt(s2)), float(keep.sum() / max(corr_len, 1.0)), keep)
