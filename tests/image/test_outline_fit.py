"""The outline's harmonic test (fitting.outline_modulation) and its use without a rim (measure).

Issue 21: small capsules seen over part of their turn (a neighbour or the border masks rays) had
2-fold outline modulations of 1e3-1e5 % of R, read `outline not round` and so `unknown`: the harmonics
were tested against a full-turn standard error, while in the gap they are not determined at all.
"""

import math

import numpy as np
import pytest

from shellinfer.image.fitting import OUTLINE_MODULATION_BOUND, fit_circle, outline_modulation
from shellinfer.image.measure import _creases_or_sphere
from shellinfer.image.rim import RimFit


def _points(ph, r, cx=300.0, cy=200.0):
    return cx + r * np.cos(ph), cy - r * np.sin(ph)


def test_partial_turn_circle_has_no_modulation():
    """A round outline seen over 240 deg: no harmonic is significant (was 103 R, 2-fold)."""
    rng = np.random.default_rng(3)
    ph = np.linspace(np.radians(-180), np.radians(60), 70)
    x, y = _points(ph, 48 + rng.normal(0, 0.4, ph.size))
    fit = fit_circle(x, y, corr_len=1.5)
    assert outline_modulation(x, y, fit, corr_len=1.5) == (0.0, 0)


def test_full_turn_k_fold_outline_is_measured():
    """A 5-fold outline of 3 % of R on a full turn keeps its order and amplitude."""
    rng = np.random.default_rng(4)
    ph = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    x, y = _points(ph, 48 * (1 + 0.03 * np.cos(5 * ph)) + rng.normal(0, 0.3, ph.size))
    amp, k = outline_modulation(x, y, fit_circle(x, y))
    assert k == 5 and amp == pytest.approx(0.03, abs=0.003)


def test_partial_turn_k_fold_outline_is_measured():
    """Over 300 deg a 4-fold outline of 4 % of R is still determined and found."""
    rng = np.random.default_rng(5)
    ph = np.linspace(np.radians(-150), np.radians(150), 150)
    x, y = _points(ph, 60 * (1 + 0.04 * np.cos(4 * ph)) + rng.normal(0, 0.3, ph.size))
    amp, k = outline_modulation(x, y, fit_circle(x, y))
    assert k == 4 and amp == pytest.approx(0.04, abs=0.006)


def test_modulation_beyond_the_bound_is_a_failed_fit():
    """A harmonic beyond OUTLINE_MODULATION_BOUND is no shell's silhouette: NaN, not a shape."""
    ph = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    a = 1.5 * OUTLINE_MODULATION_BOUND
    x, y = _points(ph, 50 * (1 + a * np.cos(3 * ph)))
    fit = fit_circle(x, y)
    fit = type(fit)(**{**fit.__dict__, "inliers": np.ones(len(x), bool)})  # all points, as measured
    amp, k = outline_modulation(x, y, fit)
    assert math.isnan(amp) and k == 0


def test_no_rim_but_k_fold_outline_is_polygonal():
    """No rim inside the band and no creases, but a 4-fold outline (>= 1 % of R): polygonal, W = 4, the
    rim censored to [search limit, R] (an axisymmetric shell keeps a round silhouette)."""
    rng = np.random.default_rng(6)
    img = rng.normal(100.0, 1.0, (200, 200))  # featureless: no crease pattern to count
    ph = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    x, y = _points(ph, 60 * (1 + 0.03 * np.cos(4 * ph)), 100.0, 100.0)
    fit = fit_circle(x, y)
    amp, k = outline_modulation(x, y, fit)
    fit = type(fit)(**{**fit.__dict__, "modulation": amp, "modulation_order": k})
    rim = RimFit(found=False, reason="no rim", score=0.0, null_score=0.0, coverage=1.0, phi=ph,
                 r_px=np.full(ph.size, np.nan), curve=None, search_limit_px=0.92 * fit.r)
    base = dict(file="x", page=0, capsule_x_px=fit.x, capsule_y_px=fit.y, capsule_radius_px=fit.r,
                capsule_radius_sd_px=0.5, near_border=False, outline_modulation=amp)
    m = _creases_or_sphere(img, fit, rim, base, 0.5, "outline not round; rim not measured", state="unknown",
                           outline_k=k)
    assert m.state == "polygonal" and m.folds == 4 and m.folds_sd == 1.0
    assert 0.92 * fit.r <= m.rim_radius_px <= fit.r and "censored" in m.error
    # Without the outline's order it stays unknown (the former reading).
    m0 = _creases_or_sphere(img, fit, rim, base, 0.5, "rim not measured", state="unknown")
    assert m0.state == "unknown"
