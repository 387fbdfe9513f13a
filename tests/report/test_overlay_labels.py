"""The overlay's labels: readable at 1:1, no '+-0.0', legend and scale bar (shellinfer.image.overlay)."""

import dataclasses

import numpy as np
import pytest

from shellinfer.image import CapsuleMeasurement, write_overlay
from shellinfer.image.overlay import MIN_TEXT_PX, font_for, label_lines, scale_bar_um, text_height_px


def _capsule(**kw):
    base = dict(file="cap.png", capsule_x_px=100.0, capsule_y_px=100.0, capsule_radius_px=60.0, rim_x_px=100.0,
                rim_y_px=100.0, rim_radius_px=45.0, dv_over_v=0.2756, dv_over_v_sd=0.0488, folds=9, folds_sd=0.0,
                state="polygonal", fold_angles_rad=tuple(np.linspace(0.3, 6.0, 9)))
    base.update(kw)
    return CapsuleMeasurement(**base)


@pytest.mark.parametrize("sd, expected", [(0.0, "W = 9"), (float("nan"), "W = 9"), (0.04, "W = 9"), (0.7, "W = 9 \u00b1 0.7")])
def test_fold_label_never_prints_a_zero_sd(sd, expected):
    text = " ".join(label_lines(_capsule(folds_sd=sd)))
    assert "+-" not in text and "\u00b1 0.0 " not in text + " "
    assert text.startswith(f"polygonal, {expected}") and (text.count("\u00b1") == (2 if sd == 0.7 else 1))
    assert "\u0394V/V = 0.28 \u00b1 0.05" in text


def test_error_label():
    assert label_lines(_capsule(status="error", error="outline fit failed")) == ("error: outline fit failed",)


def test_text_is_at_least_the_minimum_height_and_grows_with_the_image():
    small, large = text_height_px((400, 400)), text_height_px((4000, 3000))
    assert small >= MIN_TEXT_PX and large > 2 * small
    for h in (small, large):
        box = font_for(h).getbbox("W = 9")
        assert box[3] - box[1] >= 0.95 * h  # drawn cap height, not only the requested one


def test_scale_bar_is_a_round_length():
    assert scale_bar_um(400, 0.25) == 20.0
    assert scale_bar_um(1000, 0.1) == 20.0
    assert scale_bar_um(512, 1.0) == 100.0


def test_write_overlay_keeps_the_image_size(tmp_path):
    import cv2

    img = np.zeros((200, 240), np.float32)
    cv2.circle(img, (100, 100), 60, 1.0, -1)
    m = _capsule()
    for kw in ({}, {"pixel_size_um": 0.25}):  # the old signature still works
        out = write_overlay(img, [m, dataclasses.replace(m, page=1)], tmp_path / "o.png", **kw)
        drawn = cv2.imread(str(out))
        assert drawn.shape[:2] == img.shape
        assert np.any(drawn[:, :, 2] > 200)  # red fold ticks / numbers were drawn
