"""The rim-corner counter (solver/rim_corners.py) on sampled closed curves whose corner count is known:
regular and irregular polygons W = 3..15, off-centre, foreshortened into an oval, notched at the
corners, noisy; circles and ovals (no corners); and too coarse a sampling, where the count must say
it is uncertain."""

import numpy as np
import pytest

from shellinfer.solver.rim_corners import count_rim_corners


def _polygon(W, n=240, rot=0.3, noise=0.0, rng=None, centre=(0.0, 0.0), corners=None, squash=1.0):
    """Polar samples (phi, r) about the origin of a polygon with W corners on the unit circle
    (``corners``: their azimuths; default regular), optionally squashed along y (foreshortening)
    and moved off-centre, with relative radial noise."""
    if corners is None:
        corners = rot + 2 * np.pi * np.arange(W) / W
    c = np.column_stack([np.cos(corners), np.sin(corners)])
    t = np.linspace(0, 1, n // W, endpoint=False)
    pts = np.concatenate([c[k] + t[:, None] * (c[(k + 1) % W] - c[k]) for k in range(W)])
    if rng is not None:
        pts *= 1 + noise * rng.standard_normal((len(pts), 1))
    pts[:, 1] *= squash
    pts += np.asarray(centre)
    return np.arctan2(pts[:, 1], pts[:, 0]), np.hypot(pts[:, 0], pts[:, 1])


@pytest.mark.parametrize("W", range(3, 16))
def test_regular_polygons_off_centre_with_noise(W):
    rng = np.random.default_rng(W)
    rc = count_rim_corners(*_polygon(W, n=360, noise=0.001, rng=rng, centre=(0.15, -0.1)))
    assert rc.folds == W and rc.p_polygonal > 0.99 and rc.folds_sd < 0.5
    assert len(rc.corner_azimuths) == W
    assert sum(rc.count_probabilities) == pytest.approx(1.0)


def test_corner_azimuths_are_the_corners():
    rc = count_rim_corners(*_polygon(5, rot=0.4))
    want = np.sort(np.angle(np.exp(1j * (0.4 + 2 * np.pi * np.arange(5) / 5))))
    assert np.allclose(np.sort(rc.corner_azimuths), want, atol=2 * np.pi / 192 + 1e-9)


def test_irregular_polygon():
    corners = np.array([0.0, 0.9, 1.6, 2.9, 3.6, 4.4, 5.5])  # sides 0.6-1.3 rad
    rc = count_rim_corners(*_polygon(7, corners=corners))
    assert rc.folds == 7


@pytest.mark.parametrize("W", [3, 6, 9])
def test_foreshortened_polygon(W):
    """Squashed by cos 45 deg (a rim seen 45 deg off its axis): the oval hides the flank corners
    from a radius count unless its m = 2 mode is removed first."""
    rc = count_rim_corners(*_polygon(W, squash=np.cos(np.radians(45))))
    assert rc.folds == W


def test_notched_corners_count_once():
    """A fold meeting the rim cuts a narrow notch into the outline at the corner itself."""
    phi, r = _polygon(6, n=600, rot=0.0)
    near = np.abs(np.angle(np.exp(1j * (phi[:, None] - 2 * np.pi * np.arange(6) / 6)))).min(1)
    r = np.where(near < 0.012, r * 0.97, r)
    assert count_rim_corners(phi, r).folds == 6


@pytest.mark.parametrize("shape", ["circle", "oval", "ellipse", "one bump"])
def test_no_polygon(shape):
    rng = np.random.default_rng(2)
    phi = np.sort(rng.uniform(-np.pi, np.pi, 200))
    r = {"circle": np.ones_like(phi), "oval": 1 + 0.15 * np.cos(2 * phi),
         "ellipse": 1 / np.hypot(np.cos(phi), np.sin(phi) / 0.75),
         "one bump": 1 + 0.1 * np.exp(-(phi / 0.3) ** 2)}[shape]
    rc = count_rim_corners(phi, r * (1 + 0.003 * rng.standard_normal(len(phi))))
    assert rc.folds == 0 and rc.p_polygonal < 0.5


def test_faint_mixed_modes_are_no_polygon():
    """A finely sampled rim with modes m = 2, 3, 5 of 0.6-0.8 % (the 10,242-vertex benchmark's rim at
    dV/V 0.235, round to the eye): three maxima stand 2-3 % out, many noise sd, but far below the
    sharpness of a triangle; not polygonal, and sure of it."""
    rng = np.random.default_rng(4)
    phi = np.sort(rng.uniform(-np.pi, np.pi, 150))
    r = 1 + 0.008 * np.cos(2 * phi + 0.3) + 0.006 * np.cos(3 * phi - 1.0) + 0.007 * np.cos(5 * phi + 2.0)
    rc = count_rim_corners(phi, r * (1 + 0.001 * rng.standard_normal(len(phi))), noise_floor=0.004)
    assert rc.folds_candidate >= 3  # there are corners to count ...
    assert rc.folds == 0 and rc.p_polygonal < 0.05  # ... but no polygon to see


@pytest.mark.parametrize("W", [3, 5, 9])
def test_sine_rim_is_a_polygon_from_a_quarter_of_the_convexity_limit(W):
    """r = 1 + a cos(W phi): not polygonal at a (W^2 - 1) = 0.12, polygonal W at 0.5 (the rim loses
    convexity at 1, Quilliet 2012 sec. 4.1); the visible threshold is VISIBLE_FRACTION = 0.25 of it."""
    phi = np.linspace(-np.pi, np.pi, 240, endpoint=False)
    faint = count_rim_corners(phi, 1 + 0.12 / (W**2 - 1) * np.cos(W * phi), noise_floor=0.001)
    clear = count_rim_corners(phi, 1 + 0.5 / (W**2 - 1) * np.cos(W * phi), noise_floor=0.001)
    assert faint.folds == 0 and faint.p_polygonal < 0.1
    assert clear.folds == W and clear.p_polygonal > 0.9


def test_too_coarse_a_rim_says_so():
    """12 corners sampled 48 times (4 samples per side) with 0.5 % noise: the count is not
    trustworthy, and the sd must say so (not '+-0.0')."""
    rng = np.random.default_rng(0)
    rc = count_rim_corners(*_polygon(12, n=48, noise=0.005, rng=rng))
    assert rc.folds != 12 or rc.folds_sd > 0.3
    assert rc.folds_sd > 0.3 or rc.p_polygonal < 0.9


def test_noise_floor_raises_the_threshold():
    phi, r = _polygon(8, n=240)
    assert count_rim_corners(phi, r).folds == 8
    # A rim known to be uncertain by 5 % of its radius cannot show 8 corners of 7.6 % excursion.
    assert count_rim_corners(phi, r, noise_floor=0.05).folds == 0


@pytest.mark.parametrize("phi,r", [(np.zeros(5), np.ones(5)), (np.zeros(10), -np.ones(10)),
                                   (np.full(10, np.nan), np.ones(10))])
def test_bad_samples_are_refused(phi, r):
    with pytest.raises(ValueError):
        count_rim_corners(phi, r)
