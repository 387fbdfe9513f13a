"""Tilted dimples (issue 21, class 4): the rim of an inverted cap seen with its axis at tau from the line of
sight is an ellipse (semi-major R sin theta, axis ratio cos tau, centre offset R cos theta sin tau);
tilt.estimate_tilt must read tau, the direction the axis leans to and theta back from the rim points,
and a W-fold rim read in the ellipse's own frame must be W-periodic again."""

import math

import numpy as np
import pytest

from shellinfer.image.fitting import fit_ellipse
from shellinfer.image.rim import N_PHI, RimFit
from shellinfer.image.tilt import estimate_tilt, rim_in_frame

R, CX, CY = 150.0, 200.0, 210.0


def _projected_rim(theta, tau, lean, folds=0, amp=0.0, noise=0.0, seed=0):
    """Image points of the rim circle (W-fold modulated) on the unit sphere, axis tilted by tau towards
    the image direction ``lean`` (rad, counter-clockwise from +x, y up), orthographic view along -z."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    rr = math.sin(theta) * (1 + amp * np.cos(folds * t))
    p = np.stack([rr * np.cos(t), rr * np.sin(t), np.full_like(t, math.cos(theta))], 1)
    # Tilt about the axis perpendicular to ``lean``: +z goes to (sin tau cos lean, sin tau sin lean, cos tau).
    u = np.array([-math.sin(lean), math.cos(lean), 0.0])
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    rot = np.eye(3) + math.sin(tau) * K + (1 - math.cos(tau)) * K @ K
    q = p @ rot.T
    x, y = CX + R * q[:, 0], CY - R * q[:, 1]
    phi = np.linspace(0, 2 * np.pi, N_PHI, endpoint=False)
    ang = np.arctan2(-(y - CY), x - CX) % (2 * np.pi)
    rad = np.hypot(x - CX, y - CY)
    o = np.argsort(ang)
    r_phi = np.interp(phi, ang[o], rad[o], period=2 * np.pi) + rng.normal(0, noise, N_PHI)
    return RimFit(True, "", 10.0, 1.0, 1.0, phi, r_phi, None, at_limit=np.zeros(N_PHI, bool))


def test_ellipse_fit_recovers_axes_and_centre():
    t = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    a, b, rot = 90.0, 60.0, 0.7
    x = 10 + a * np.cos(t) * math.cos(rot) - b * np.sin(t) * math.sin(rot)
    y = -5 + a * np.cos(t) * math.sin(rot) + b * np.sin(t) * math.cos(rot)
    x[50:160] = np.nan  # a gap does not bias the fit of an exact ellipse
    e = fit_ellipse(x, y)
    assert (e.cx, e.cy, e.a, e.b) == pytest.approx((10, -5, a, b), abs=1e-6)
    assert abs(abs(e.minor_dir @ [-math.sin(rot), math.cos(rot)]) - 1) < 1e-9


@pytest.mark.parametrize("theta,tau", [(0.7, 0.35), (1.0, 0.6), (1.25, 0.5), (1.0, 0.78)])
def test_tilt_and_opening_angle_from_the_projected_rim(theta, tau):
    lean = 2.3
    tl = estimate_tilt(_projected_rim(theta, tau, lean, noise=0.2), CX, CY, R, 0.3, 0.2)
    assert tl.used, tl.note
    assert tl.tilt_rad == pytest.approx(tau, abs=max(3 * tl.tilt_sd_rad, 0.01))
    assert abs(math.remainder(tl.azimuth_rad - lean, 2 * math.pi)) < 0.05
    assert tl.theta == pytest.approx(theta, abs=max(3 * tl.theta_sd, 0.01))
    # The offset makes deep rims measurable: theta 1.25 rad (rim 0.95 R) within a few hundredths.
    assert tl.theta_sd < 0.05


def test_face_on_rim_reports_no_used_tilt():
    tl = estimate_tilt(_projected_rim(0.9, 0.0, 0.0, noise=0.3), CX, CY, R, 0.3, 0.2)
    assert not tl.used
    assert tl.tilt_rad < 0.15


def test_off_circle_ellipse_is_not_used():
    # An ellipse centred on the capsule (no offset) cannot be a tilted rim on the sphere.
    rim = _projected_rim(0.9, 0.0, 0.0)
    phi = rim.phi
    r = 100.0 / np.sqrt(np.cos(phi) ** 2 + (np.sin(phi) / 0.8) ** 2)
    tl = estimate_tilt(RimFit(True, "", 10, 1, 1, phi, r, None, at_limit=np.zeros(len(phi), bool)), CX, CY, R, 0.3, 0.2)
    assert not tl.used and "not a tilted circle" in tl.note


@pytest.mark.parametrize("folds", [6, 7, 12])
def test_folds_periodic_in_the_frame(folds):
    tl = estimate_tilt(_projected_rim(0.8, 0.6, 1.0, folds=folds, amp=0.05), CX, CY, R, 0.3, 0.2)
    r = rim_in_frame(_projected_rim(0.8, 0.6, 1.0, folds=folds, amp=0.05), tl, CX, CY)
    ok = np.isfinite(r)
    spec = np.abs(np.fft.rfft(np.interp(np.arange(N_PHI), np.nonzero(ok)[0], r[ok], period=N_PHI)))
    spec[0] = 0
    assert int(np.argmax(spec)) == folds
    # Foreshortening sidebands (W +- 1, W +- 2) removed: below 15 % of the W-th harmonic.
    assert max(spec[folds - 2:folds].max(), spec[folds + 1:folds + 3].max()) < 0.15 * spec[folds]
