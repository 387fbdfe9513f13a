"""Capsule detection and outline (issue 21, failure class 1): large capsules, reflected light on a dark
field from several directions, several capsules of mixed sizes, a phase halo, a capsule cut by the border.

The examiner's cases (tests/data/image_cases, rendered by ray casting through 3D meshes with code that
shares nothing with the detector) where they fit; otherwise a small analytic render written here: a sphere
of radius R seen face-on, with an inverted cap (normals mirrored inside the rim), shaded by its normal.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from shellinfer.image.io import read_pages
from shellinfer.image.outline import find_candidates, refine_outline

CASES = Path(__file__).resolve().parents[1] / "data" / "image_cases"
RADIUS_TOL = 0.03  # the face-on criterion


def _outlines(img):
    img = np.asarray(img, np.float32)
    cands, _, _ = find_candidates(img)
    return [f for c in cands if (f := refine_outline(img, c, [o for o in cands if o is not c])) is not None]


def _match(fits, x, y, r):
    near = [f for f in fits if np.hypot(f.x - x, f.y - y) < 0.2 * r]
    return near[0] if near else None


def _case(name):
    for c in json.loads((CASES / "truth.json").read_text())["cases"]:
        if c["file"] == name:
            return read_pages(CASES / name)[0], c["capsules"]
    raise KeyError(name)


@pytest.mark.parametrize("name", ["large_brightfield_w5.png", "large_reflected_w8.png",
                                  "darkfield_reflected_w5.png", "darkfield_reflected_axisym.png"])
def test_examiner_cases_found_with_radius_within_3_percent(name):
    img, truth = _case(name)
    fits = _outlines(img)
    assert len(fits) == len(truth)
    for t in truth:
        f = _match(fits, t["cx"], t["cy"], t["radius_px"])
        assert f is not None, (name, t)
        assert abs(f.r - t["radius_px"]) < RADIUS_TOL * t["radius_px"], (name, f.r, t["radius_px"])
        assert np.hypot(f.x - t["cx"], f.y - t["cy"]) < RADIUS_TOL * t["radius_px"]


def _render(shape_hw, capsules, mode, rng, light=(0.0, 0.0, 1.0), halo=0.0, blur=1.2, noise=0.01):
    """Analytic face-on capsules [(x, y, R, theta)]: 'dark' (matte shell under the light on a dark field)
    or 'phase' (dark capsule on a grey field, a bright halo ring of amplitude ``halo`` at 1.08 R)."""
    H, W = shape_hw
    ss = 2
    yy, xx = np.mgrid[0:H * ss, 0:W * ss]
    xx, yy = (xx + 0.5) / ss - 0.5, (yy + 0.5) / ss - 0.5
    img = np.full((H * ss, W * ss), 0.04 if mode == "dark" else 0.5)
    lx, ly, lz = np.asarray(light, float) / np.linalg.norm(light)
    for cx, cy, R, th in capsules:
        u, v = (xx - cx) / R, -(yy - cy) / R
        rho2 = u * u + v * v
        inside = rho2 < 1
        nz = np.sqrt(np.clip(1 - rho2, 0, 1))
        flip = np.where(rho2 < np.sin(th) ** 2, -1.0, 1.0)  # the inverted cap mirrors the normal
        val = 0.03 + 0.8 * np.clip(flip * (u * lx + v * ly) + nz * lz, 0, None) if mode == "dark" else 0.35 + 0.1 * nz
        img = np.where(inside, val, img)
    img = img.reshape(H, ss, W, ss).mean(axis=(1, 3))
    if halo:
        y1, x1 = np.mgrid[0:H, 0:W]
        for cx, cy, R, _ in capsules:
            img = img + halo * np.exp(-0.5 * ((np.hypot(x1 - cx, y1 - cy) - 1.08 * R) / (0.03 * R)) ** 2)
    img = cv2.GaussianBlur(img, (0, 0), blur) + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img * 255), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("azimuth_deg", [0, 100, 200, 290])
def test_dark_field_reflected_light_from_several_directions(azimuth_deg):
    rng = np.random.default_rng(azimuth_deg)
    a, el = np.radians(azimuth_deg), np.radians(35)
    light = (np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.sin(el))
    caps = [(200.0, 190.0, 120.0, 0.6)]
    fits = _outlines(_render((400, 420), caps, "dark", rng, light=light))
    f = _match(fits, *caps[0][:3])
    assert f is not None and len(fits) == 1
    assert abs(f.r - 120.0) < RADIUS_TOL * 120.0


def test_large_capsule_filling_most_of_the_frame():
    rng = np.random.default_rng(3)
    caps = [(250.0, 248.0, 0.4 * 500, 0.8)]  # radius 40 % of the frame width (fills 80 % of it)
    fits = _outlines(_render((500, 500), caps, "dark", rng, light=(0.3, 0.2, 0.9)))
    f = _match(fits, *caps[0][:3])
    assert f is not None and abs(f.r - caps[0][2]) < RADIUS_TOL * caps[0][2]


SEVERAL = [(110.0, 110.0, 45.0, 0.5), (330.0, 150.0, 110.0, 0.7), (120.0, 330.0, 70.0, 0.0),
           (470.0, 360.0, 60.0, 0.9)]


@pytest.fixture(scope="module")
def several_fits():
    rng = np.random.default_rng(5)
    return _outlines(_render((460, 560), SEVERAL, "dark", rng, light=(-0.4, 0.5, 0.75)))


def test_several_capsules_of_mixed_sizes_all_found(several_fits):
    assert len(several_fits) == len(SEVERAL)
    for cx, cy, R, _ in SEVERAL:
        f = _match(several_fits, cx, cy, R)
        assert f is not None, (cx, cy, R)
        if R >= 60:
            assert abs(f.r - R) < RADIUS_TOL * R


@pytest.mark.xfail(strict=True, reason="a 45-px capsule lit from one side: -4 % (its shadowed half gives no "
                   "edge and the lit arc's shading edges pull the fit inwards; docs/image.md 'Capsules')")
def test_small_capsule_under_oblique_light_radius_within_3_percent(several_fits):
    cx, cy, R, _ = SEVERAL[0]
    f = _match(several_fits, cx, cy, R)
    assert abs(f.r - R) < RADIUS_TOL * R


def test_phase_halo_is_not_taken_for_the_outline():
    rng = np.random.default_rng(8)
    caps = [(200.0, 180.0, 100.0, 0.0)]
    fits = _outlines(_render((360, 420), caps, "phase", rng, halo=0.25))
    f = _match(fits, *caps[0][:3])
    assert f is not None and len(fits) == 1
    assert abs(f.r - 100.0) < RADIUS_TOL * 100.0  # the halo's outer flank is at ~1.11 R


def test_capsule_cut_by_the_border_is_found():
    rng = np.random.default_rng(11)
    caps = [(380.0, 200.0, 110.0, 0.6)]  # 70 px of it beyond the right border
    fits = _outlines(_render((400, 420), caps, "dark", rng, light=(-0.5, 0.1, 0.85)))
    f = _match(fits, *caps[0][:3])
    assert f is not None
    assert abs(f.r - 110.0) < RADIUS_TOL * 110.0
