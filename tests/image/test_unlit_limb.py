"""A development-corpus failure of session 19 (issue 21; docs/image_validation.md, session 19):

The unlit limb (reflected light on a dark background): where one side of a capsule is unlit its limb has
the background's intensity, and the outermost edge on those rays is the dimple's, 15-25 % of R inside.
The plain circle fit then compromised between the two edges (dev_0036 capsule 0: R 90 px for 97, centre
10 px off) and its step-shaped residual read as a 3-fold outline, which gave W = 3 for a hexagonal rim.
fitting.fit_silhouette drops that inner arc.

The crop is the corpus image (benchmarks/image_corpus, development part) around the capsule, stored with
the truth centre, radius (crop pixels) and W.
"""

from pathlib import Path

import numpy as np
import pytest

from shellinfer.image.fitting import fit_circle, fit_silhouette
from shellinfer.image.measure import measure_array

DATA = Path(__file__).resolve().parent / "data"


def _arc_points(r_of_phi, n=600, cx=300.0, cy=200.0, noise=0.5, seed=1):
    rng = np.random.default_rng(seed)
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = r_of_phi(phi) + rng.normal(0, noise, n)
    return cx + r * np.cos(phi), cy - r * np.sin(phi), phi


def _inner_arc_case(unlit, seed):
    # A fraction `unlit` of the rays sees an inner edge at 0.8 R about the same centre, the rest the
    # limb (R 100).
    arc = 2 * np.pi * unlit
    x, y, phi = _arc_points(lambda p: np.where(p < arc, 80.0, 100.0), seed=seed)
    plain = fit_circle(x, y)
    assert abs(plain.r - 100.0) > 5.0 or np.hypot(plain.x - 300, plain.y - 200) > 5.0  # the failure
    fit = fit_silhouette(x, y, phi)
    assert abs(fit.r - 100.0) < 0.5 and np.hypot(fit.x - 300.0, fit.y - 200.0) < 0.5, fit
    assert not fit.inliers[phi < arc].any()


@pytest.mark.parametrize("seed", range(6))
def test_inner_arc_is_dropped_from_the_silhouette(seed):
    _inner_arc_case(0.4, seed)


@pytest.mark.xfail(strict=True, reason="half the rays on the inner arc: circles through it hold as many "
                   "points as the limb's and one of them is chosen (then refused: the plain fit is kept). "
                   "Ranking first by the fewest points far outside fixes this case but moved the radius "
                   "outward (halos) on 6 development capsules (radius within 3 % 148 -> 146 of 169), so it "
                   "was not kept (docs/image_validation.md, session 20).")
def test_inner_arc_over_half_the_rays_is_dropped():
    _inner_arc_case(0.5, 0)


def test_polygonal_outline_is_left_to_the_plain_fit():
    # A 6-fold silhouette of 3 % of R (deep polygonal states, docs/image.md) has no inner arc.
    x, y, phi = _arc_points(lambda p: 100.0 * (1 + 0.03 * np.cos(6 * p)))
    plain, fit = fit_circle(x, y), fit_silhouette(x, y, phi)
    assert (fit.x, fit.y, fit.r) == (plain.x, plain.y, plain.r)


def test_silhouette_outside_the_searched_annulus_is_refused():
    x, y, phi = _arc_points(lambda p: np.where(p < np.pi, 80.0, 100.0))
    plain = fit_circle(x, y)
    fit = fit_silhouette(x, y, phi, searched=(300.0, 200.0, 60.0, 95.0))  # rays did not reach R 100
    assert (fit.x, fit.y, fit.r) == (plain.x, plain.y, plain.r)


def _nearest(name):
    z = np.load(DATA / f"crop_{name}.npz")
    cx, cy, R = z["centre_radius"]
    ms = measure_array(z["image"], file=name, rng=np.random.default_rng(0))
    m = min(ms, key=lambda m: np.hypot(m.capsule_x_px - cx, m.capsule_y_px - cy))
    return m, (cx, cy, R), int(z["W"])


def test_unlit_limb_capsule_keeps_its_radius_and_rim_count():
    m, (cx, cy, R), w = _nearest("dev_0036_0")
    assert abs(m.capsule_radius_px - R) <= 0.03 * R, m.capsule_radius_px
    assert m.state == "polygonal" and abs(m.folds - w) <= 1, (m.state, m.folds, m.error)

