"""A dimple seen at an angle: the tilt of its axis from the line of sight, and the depth that tilt shows.

The rim of an inverted cap is a circle of radius R sin(theta) on the sphere, its centre R cos(theta) along
the dimple axis (Quilliet 2012 sec. 3). Seen with the axis at tau from the line of sight (orthographic
view), it projects to an ellipse with

* semi-major axis a = R sin(theta) (the diameter perpendicular to the tilt keeps its length),
* axis ratio b / a = cos(tau),
* centre offset from the capsule's centre d = R cos(theta) sin(tau), along the minor axis, towards the
  side the axis leans to.

So a tilt gives two reads of the opening angle: sin(theta) = a / R, insensitive for deep rims (a -> R),
and cos(theta) = d / (R sin tau), which is sensitive exactly there. They are combined by inverse
variance; where they disagree beyond 3 sd the curve found is not a tilted rim (the tilt is then
reported, not used).

Face-on (tau ~ 0) nothing changes: the tilt is used only where the axis ratio departs from 1 by more
than TILT_SIGMAS standard errors and tau exceeds TILT_MIN_RAD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .fitting import EllipseFit, fit_ellipse
from .rim import RimFit

# A tilt is reported as used when b / a < 1 - TILT_SIGMAS sd and tau > TILT_MIN_RAD (8.6 deg: below
# that the foreshortening is 1.1 %, within a polygonal rim's own ellipticity from unequal corners).
TILT_SIGMAS = 3.0
TILT_MIN_RAD = 0.15
# Systematic floor of the axis ratio's sd: a face-on rim's located position shifts with the lighting
# around its turn (seeded Lambert renders: b / a down to 0.954 face-on, its offset across the minor axis).
AXIS_RATIO_SYS = 0.01
# The two reads of the opening angle (width, offset) must agree within this many sd for the tilt to be used.
CONSISTENCY_SIGMAS = 3.0
# Rim points kept for the ellipse: at least this many azimuths with a measured (not limit-bound) point.
MIN_POINTS = 120


@dataclass(frozen=True)
class Tilt:
    """Tilt of the dimple axis and the opening angle it implies (angles in rad, lengths in px)."""

    tilt_rad: float
    tilt_sd_rad: float
    azimuth_rad: float  # image direction (counter-clockwise from +x, y up) the dimple axis leans to
    axis_ratio: float
    axis_ratio_sd: float
    used: bool
    ellipse: EllipseFit
    theta: float = float("nan")
    theta_sd: float = float("nan")
    note: str = ""


def rim_points(rim: RimFit, cx: float, cy: float):
    """Image points (x, y) of the measured rim: NaN where no point or where it sits at the search limit."""
    r = np.asarray(rim.r_px, float)
    if rim.at_limit is not None:
        r = np.where(rim.at_limit, np.nan, r)
    return cx + r * np.cos(rim.phi), cy - r * np.sin(rim.phi)


def _theta_from_axes(a, a_sd, R, R_sd):
    rho = a / R
    rho_sd = math.hypot(a_sd / R, rho * R_sd / R)
    if not rho < 1.0:
        return math.pi / 2, math.inf
    return math.asin(rho), rho_sd / math.sqrt(1.0 - rho * rho)


def _theta_from_offset(d, d_sd, tau, tau_sd, R, R_sd):
    st = math.sin(tau)
    c = d / (R * st)
    c_sd = math.sqrt((d_sd / (R * st)) ** 2 + (c * math.cos(tau) / st * tau_sd) ** 2 + (c * R_sd / R) ** 2)
    c = min(max(c, 0.0), 1.0)
    th = math.acos(c)
    return th, c_sd / max(math.sin(th), 1e-3)


def estimate_tilt(rim: RimFit, cx: float, cy: float, R: float, R_sd: float, centre_sd: float) -> Tilt | None:
    """Ellipse through the rim points and what it says (module docstring); None without enough points."""
    x, y = rim_points(rim, cx, cy)
    if np.isfinite(x).sum() < MIN_POINTS:
        return None
    # Neighbouring azimuths share the rim detector's smoothing (as for the rim's Fourier fit).
    corr = max(1.0, 2.0 * max(1.0, R / 256.0) / (2 * np.pi * float(np.nanmean(rim.r_px)) / len(rim.phi)))
    e = fit_ellipse(x, y, corr_len=corr)
    if e is None:
        return None
    q = e.b / e.a
    q_sd = math.hypot(math.hypot(e.b_sd / e.a, q * e.a_sd / e.a), AXIS_RATIO_SYS)
    tau = math.acos(min(q, 1.0))
    lo, hi = math.acos(min(q + q_sd, 1.0)), math.acos(max(q - q_sd, 0.0))
    tau_sd = max(0.5 * (hi - lo), 1e-6)
    used = (1.0 - q) > TILT_SIGMAS * q_sd and tau > TILT_MIN_RAD
    off = np.array([e.cx - cx, e.cy - cy])
    d = float(off @ e.minor_dir)
    direction = e.minor_dir * (1.0 if d >= 0 else -1.0)
    azimuth = math.atan2(-direction[1], direction[0]) % (2 * math.pi)  # y up
    if not used:
        return Tilt(tau, tau_sd, azimuth, q, q_sd, False, e)
    d = abs(d)
    u = np.array([e.minor_dir[0], e.minor_dir[1]])
    var_c = float(u @ e.cov[:2, :2] @ u)
    d_sd = math.sqrt(var_c + 2.0 * centre_sd ** 2)
    th_a, sd_a = _theta_from_axes(e.a, e.a_sd, R, R_sd)
    th_o, sd_o = _theta_from_offset(d, d_sd, tau, tau_sd, R, R_sd)
    w_a, w_o = (1 / sd_a ** 2 if sd_a > 0 else 0.0), (1 / sd_o ** 2 if sd_o > 0 else 0.0)
    th = (w_a * th_a + w_o * th_o) / (w_a + w_o)
    th_sd = 1.0 / math.sqrt(w_a + w_o)
    if abs(th_a - th_o) > CONSISTENCY_SIGMAS * math.hypot(sd_a, sd_o):
        # Not the projection of a circle on the sphere (e.g. the path left the rim for fold ridges where
        # the far side of the rim runs beyond the searched band): the tilt is reported, not used.
        note = (f"rim ellipse (axis ratio {q:.2f}) not a tilted circle on the sphere: opening angle "
                f"{math.degrees(th_a):.0f} deg from its width, {math.degrees(th_o):.0f} deg from its offset; tilt not used")
        return Tilt(tau, tau_sd, azimuth, q, q_sd, False, e, note=note)
    return Tilt(tau, tau_sd, azimuth, q, q_sd, True, e, th, th_sd)


def rim_in_frame(rim: RimFit, tilt: Tilt, cx: float, cy: float) -> np.ndarray:
    """The rim in the dimple's own frame, on the rim's azimuth grid: radius a rho(t) (px), NaN where
    no point. The affine map of the ellipse undoes the foreshortening, so W corners recur every 2 pi / W
    in t as they do about the axis on the shell (the modulation's small out-of-plane part aside)."""
    x, y = rim_points(rim, cx, cy)
    ok = np.isfinite(x)
    t, rho = tilt.ellipse.to_frame(x[ok], y[ok])
    n = len(rim.phi)
    k = np.mod(np.round(np.mod(t, 2 * np.pi) / (2 * np.pi) * n).astype(int), n)
    s = np.bincount(k, weights=rho, minlength=n)
    c = np.bincount(k, minlength=n)
    return np.where(c > 0, s / np.maximum(c, 1), np.nan) * tilt.ellipse.a
