"""Deep depressions (issue 3): a rim beyond the searched band (about 0.92 R, opening angle ~67 deg) is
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
        or (m.state == "spherical" and "not excluded" in m.error)
    assert honest, (m.state, m.dv_over_v, m.rim_clipped_fraction, m.error)
    assert m.error, "a deep depression must carry a note"
    if m.state in ("axisymmetric", "polygonal") and abs(m.dv_over_v - dv_true) > 2 * m.dv_over_v_sd:
        assert "censored" in m.error
