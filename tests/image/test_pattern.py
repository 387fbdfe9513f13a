"""W from the fold pattern band by band (shellinfer/image/pattern.py), where no rim path is traced.

Analytic renders, made here: a faint W-cornered rim line, the facets of a dimple under oblique light,
and the patterns that must not be counted (a sphere lit with a terminator, a tilted round rim).
"""

import math

import cv2
import numpy as np
import pytest
from shellinfer.image import measure_array
from shellinfer.image.pattern import count_pattern, side_bands, stands_out

N, R = 300, 110.0


def _grid():
    yy, xx = np.mgrid[0:N, 0:N].astype(float)
    c = N / 2 + 0.3
    rho = np.hypot(xx - c, yy - c) / R
    phi = np.arctan2(-(yy - c), xx - c)
    return rho, phi, c


def _finish(img, seed, noise):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(img, (0, 0), 1.2) + rng.normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.float32)


def _fluorescent_disc(rho):
    """A shell in fluorescence: projected wall density ~ 1 / n_z, bright limb, dark field."""
    inside = rho < 1
    nz = np.sqrt(np.clip(1 - rho ** 2, 2e-3, 1))
    return np.where(inside, 40.0 + 12.0 / nz, 10.0), inside


def _polygon_rim(folds, rho0, contrast, seed, phase=0.3, noise=6.0):
    rho, phi, _ = _grid()
    img, inside = _fluorescent_disc(rho)
    rim = rho0 * (1 + 0.07 * np.cos(folds * (phi - phase)))
    img = img + contrast * inside * np.exp(-0.5 * ((rho - rim) / 0.012) ** 2)
    return _finish(img, seed, noise)


def _lit_sphere(light_az, seed):
    """Lambert shading with ambient, light 60 deg off the line of sight: a terminator crosses the disc."""
    rho, phi, _ = _grid()
    inside = rho < 1
    nz = np.sqrt(np.clip(1 - rho ** 2, 0, 1))
    lx, lz = math.sin(math.radians(60)), math.cos(math.radians(60))
    ndotl = rho * np.cos(phi - light_az) * lx + nz * lz
    img = np.where(inside, 15.0 + 200.0 * np.clip(ndotl, 0, None), 5.0)
    return _finish(img, seed, 4.0)


def _tilted_round_rim(seed):
    """A round rim seen off-centre (a tilted axisymmetric dimple): an ellipse offset from the centre."""
    rho, phi, c = _grid()
    img, inside = _fluorescent_disc(rho)
    yy, xx = np.mgrid[0:N, 0:N].astype(float)
    u, v = (xx - c) / R - 0.18, (yy - c) / R
    e = np.hypot(u / 0.62, v / 0.70)
    img = img + 25.0 * inside * np.exp(-0.5 * ((e - 1.0) / 0.02) ** 2)
    return _finish(img, seed, 5.0)


def _faceted_dimple(folds, light_az, seed):
    """W facets inside a rim at 0.75 R, each facet lit by cos(its azimuth - light azimuth): the shading
    of an inverted pyramid under oblique light, whose power sits at the side bands W +- 1."""
    rho, phi, _ = _grid()
    inside = rho < 1
    facet = (np.floor((phi % (2 * np.pi)) / (2 * np.pi / folds)) + 0.5) * 2 * np.pi / folds
    img = np.where(inside, 120.0, 8.0)
    dimple = inside & (rho < 0.75)
    img = np.where(dimple, 120.0 + 70.0 * np.cos(facet - light_az), img)
    return _finish(img, seed, 5.0)


@pytest.mark.parametrize("folds", [4, 6, 9, 12])
def test_faint_rim_counted_from_its_pattern(folds):
    # A rim line at 2 noise sd with 7 % corners: the pattern of the annuli it crosses gives W.
    img = _polygon_rim(folds, 0.7, 12.0, seed=folds)
    pc = count_pattern(img, N / 2 + 0.3, N / 2 + 0.3, R)
    assert pc is not None and pc.folds == folds, pc
    # The annuli carrying W straddle the rim (0.7 R, corners at 0.75 R) and end at the rim's corners.
    assert pc.inner_r <= 0.7 <= pc.outer_r + pc.band_width and pc.outer_r <= 0.9 + 1e-9, pc


@pytest.mark.parametrize("light_az", np.linspace(0, 2 * np.pi, 6, endpoint=False))
def test_lit_sphere_has_no_pattern(light_az):
    # A terminator's jump in azimuth fills the odd harmonics as 1/k^2, lobe after lobe: no W.
    img = _lit_sphere(light_az, seed=int(10 * light_az))
    assert count_pattern(img, N / 2 + 0.3, N / 2 + 0.3, R) is None


@pytest.mark.parametrize("seed", range(3))
def test_tilted_round_rim_has_no_pattern(seed):
    # The off-centre ring crosses each annulus on part of the turn: a square wave in azimuth, no W.
    assert count_pattern(_tilted_round_rim(seed), N / 2 + 0.3, N / 2 + 0.3, R) is None


@pytest.mark.parametrize("folds", [6, 8])
def test_facets_under_oblique_light_counted_from_side_bands(folds):
    img = _faceted_dimple(folds, 0.9, seed=folds)
    pc = count_pattern(img, N / 2 + 0.3, N / 2 + 0.3, R)
    assert pc is not None and pc.folds == folds, pc


def test_comb_and_side_band_rules():
    # stands_out: a tooth over +-1, +-2 and the 1/k^2 tail; side_bands: a dip between two teeth.
    B = np.ones(60)
    B[1] = 1e3
    B[7] = 50.0
    assert stands_out(B, 7) and not stands_out(B, 6)
    B[1] = 1e5  # the first harmonic's tail at 7 (1e5 / 49) now exceeds the tooth
    assert not stands_out(B, 7)
    S = np.ones(60)
    S[1], S[7], S[9] = 10.0, 40.0, 30.0
    assert side_bands(S, 8) and not stands_out(S, 8)
    S[8] = 25.0  # no dip at W
    assert not side_bands(S, 8)


def test_measure_reads_the_faint_rim_polygonal():
    # Through measure: the rim path does not stand out of its null at this contrast on most seeds, and the
    # capsule is polygonal with the pattern's W rather than spherical; the rim radius is a censored range
    # that holds the true one.
    counted = 0
    for seed in range(4):
        (m,) = measure_array(_polygon_rim(6, 0.7, 9.0, seed=100 + seed, noise=6.0))
        assert m.state in ("polygonal", "spherical"), (m.state, m.error)
        if m.state == "polygonal":
            counted += abs(m.folds - 6) <= 1
            assert abs(m.rim_radius_px - 0.7 * R) <= 2 * m.rim_radius_sd_px + 0.05 * R, (m.rim_radius_px, m.error)
    assert counted >= 3


def test_rim_count_far_from_the_pattern_takes_the_pattern():
    # A rim path read as 3 corners on a 9-fold rim (an oval or a jumpy path does this): the pattern's 9,
    # with the disagreement in the sd; a count one fold off stands.
    from shellinfer.image.folds import FoldCount
    from shellinfer.image.measure import _fold_pattern, _pattern_check
    from shellinfer.image.rim import RimFit

    img = _polygon_rim(9, 0.7, 12.0, seed=9)
    fit = type("Fit", (), dict(x=N / 2 + 0.3, y=N / 2 + 0.3, r=R))()
    rim = RimFit(True, "", 0.0, 0.0, 1.0, np.zeros(0), np.zeros(0), None, search_limit_px=0.92 * R)
    pc = _fold_pattern(img, fit, rim)
    wrong = FoldCount("polygonal", 3, 0.3, 0.9, (), 20.0, 3, 3, None)
    folds, sd, conf, state, angles, note = _pattern_check(wrong, pc)
    assert (folds, state) == (9, "polygonal") and sd >= 3.0 and len(angles) == 9 and "pattern" in note
    near = FoldCount("polygonal", 8, 0.3, 0.9, (), 20.0, 8, 8, None)
    assert _pattern_check(near, pc) is None
    double = FoldCount("polygonal", 18, 0.3, 0.9, (), 20.0, 18, 18, None)  # the pattern is its sub-harmonic
    assert _pattern_check(double, pc) is None
    round_rim = FoldCount("axisymmetric", None, float("nan"), 0.9, (), 0.0, None, None, None)
    assert _pattern_check(round_rim, pc) is None


def test_disc_cut_by_the_frame_is_not_scored():
    # The annuli that leave the frame are not scored (a gap in azimuth is a jump): a capsule whose
    # outer annuli are cut keeps only the inner ones, and with too few of them there is no count.
    img = _polygon_rim(6, 0.7, 20.0, seed=6)
    c = N / 2 + 0.3
    assert count_pattern(img, c, c, R).folds == 6
    cut = img[:, : int(c + 0.55 * R)]  # the frame ends at 0.55 R right of the centre
    pc = count_pattern(cut, c, c, R)
    assert pc is None or pc.outer_r <= 0.55 + 1e-9, pc


def test_pattern_read_before_a_k_fold_outline():
    # A 3-fold silhouette (2.5 % of R), a round rim line at 0.6 R and eight radial creases inside it: the
    # rim is round, and W comes from the creases' pattern, not from the outline's k = 3.
    rho, phi, _ = _grid()
    edge = 1 + 0.025 * np.cos(3 * phi)
    inside = rho < edge
    nz = np.sqrt(np.clip(1 - (rho / edge) ** 2, 2e-3, 1))
    img = np.where(inside, 40.0 + 12.0 / nz, 10.0)
    img = img + 30.0 * inside * np.exp(-0.5 * ((rho - 0.6) / 0.012) ** 2)
    streak = np.exp(-0.5 * (np.angle(np.exp(1j * 8 * (phi - 0.2))) / 0.25) ** 2)
    img = _finish(img + 14.0 * inside * (rho > 0.2) * (rho < 0.58) * streak, 3, 5.0)
    (m,) = measure_array(img)
    assert m.outline_modulation >= 0.01 and (m.state, m.folds) == ("polygonal", 8), (m.state, m.folds, m.error)
    assert m.folds_sd >= 1.0 and "pattern" in m.error
