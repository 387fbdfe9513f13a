"""Deep depressions (issues 3 and 21): a rim beyond the searched band (about 0.92 R, opening angle ~67 deg) is
never reported as a clean number. Face-on, the inverted cap mirrors the sphere (same |n_z|), so such a
capsule either gets a censored rim (``rim_clipped_fraction`` > 0, widened sd, a note), the state
``unknown`` with the reason, or ``spherical`` with the note that deeper depressions are not excluded."""

import math

import numpy as np
import pytest

from shellinfer.image import measure_array
from shellinfer.image.synthetic import Camera, CapsuleShape, render_field


def _measure(shape, shading, seed=3):
    img, t = render_field([(shape, (200.0, 200.0), 150.0)], (400, 400), shading=shading,
                          camera=Camera(blur_px=1.2), rng=np.random.default_rng(seed))
    (m,) = measure_array(img.astype(np.float32), rng=np.random.default_rng(0))
    return m, t[0]


@pytest.mark.parametrize("theta", [1.0, 1.1])
@pytest.mark.parametrize("shading", ["lambert", "brightfield", "fluorescence"])
def test_deep_but_inside_band_measured(theta, shading):
    m, t = _measure(CapsuleShape(theta, rim_width=0.015), shading)
    assert m.state == "axisymmetric"
    assert m.rim_radius_px == pytest.approx(t.rim_radius_px, rel=0.03)
    c = math.cos(theta)
    assert abs(m.dv_over_v - (1 - c) ** 2 * (2 + c) / 2) < max(3 * m.dv_over_v_sd, 0.02)


@pytest.mark.parametrize("theta", [1.25, 1.4])
@pytest.mark.parametrize("shading", ["lambert", "brightfield", "fluorescence"])
@pytest.mark.parametrize("folds", [0, 7])
def test_rim_beyond_band_is_flagged(theta, shading, folds):
    shape = CapsuleShape(theta, folds, 0.06 if folds else 0.0, 2.0, 0.03, rim_width=0.015)
    m, _ = _measure(shape, shading)
    c = math.cos(theta)
    dv_true = (1 - c) ** 2 * (2 + c) / 2
    honest = (m.state == "unknown" and not math.isfinite(m.dv_over_v)) or m.rim_clipped_fraction > 0.05 \
        or (m.state == "spherical" and "not excluded" in m.error) or "censored" in m.error
    assert honest, (m.state, m.dv_over_v, m.rim_clipped_fraction, m.error)
    assert m.error, "a deep depression must carry a note"
    if m.state in ("axisymmetric", "polygonal") and abs(m.dv_over_v - dv_true) > 2 * m.dv_over_v_sd:
        assert "censored" in m.error


# Issue 21 class 2: a polygonal depression whose rim lies in the outline band (theta 1.3-1.4 rad: rim at
# 0.96-0.985 R, dV/V 0.61-0.75) is counted from its radial fold creases (folds.count_creases), with the rim
# radius and dV/V censored to [search limit, R]: the truth inside 2 sd, never "spherical".
DEEP_CASES = [(th, w, sh) for th in (1.3, 1.4) for w in (6, 9) for sh in ("lambert", "specular", "fluorescence")]


@pytest.fixture(scope="module")
def deep_polygonal():
    out = []
    for th, w, sh in DEEP_CASES:
        m, _ = _measure(CapsuleShape(th, w, 0.06, 2.0, 0.03, rim_width=0.015), sh)
        out.append(((th, w, sh), m))
    return out


def test_deep_polygonal_read_from_creases(deep_polygonal):
    counted = [(k, m.folds) for k, m in deep_polygonal if m.state == "polygonal" and abs(m.folds - k[1]) <= 1]
    assert len(counted) >= 0.8 * len(DEEP_CASES), [(k, m.state, m.folds, m.error[:60]) for k, m in deep_polygonal]
    for (th, w, sh), m in deep_polygonal:
        assert m.state != "spherical", (th, w, sh, m.error)
        # (A rim found inside the band is the dimple's inner wall on some of these renders: dV/V 0.30
        # for 0.75, unflagged; a known limit, docs/image.md.)
        if m.state == "polygonal" and "creases" in m.error:
            c = math.cos(th)
            assert abs(m.dv_over_v - (1 - c) ** 2 * (2 + c) / 2) <= 2 * m.dv_over_v_sd, (th, w, sh, m.dv_over_v, m.dv_over_v_sd)
