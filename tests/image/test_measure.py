"""Accuracy on seeded synthetic micrographs (issue 3): W within +-1 on >= 90 % of polygonal cases,
axisymmetric and spherical named so, capsule and rim radii within a few percent."""

import math

import numpy as np
import pytest
from cases import single_case

from shellinfer.image import dv_over_v_cap, measure_array
from shellinfer.image.synthetic import Camera, CapsuleShape, capsule_mesh, render_field

N_CASES = 20


def _main(img):
    ms = measure_array(img.astype(np.float32), rng=np.random.default_rng(0))
    return max(ms, key=lambda m: m.capsule_radius_px)


@pytest.fixture(scope="module")
def polygonal_results():
    out = []
    for s in range(N_CASES):
        img, truth, shading = single_case(2000 + s, "polygonal")
        out.append((truth, _main(img), shading))
    return out


def test_fold_count_within_one_on_90_percent(polygonal_results):
    hits = [m.state == "polygonal" and abs(m.folds - t.folds) <= 1 for t, m, _ in polygonal_results]
    detail = [(t.folds, m.folds, m.state, sh) for t, m, sh in polygonal_results]
    assert np.mean(hits) >= 0.9, detail


def test_radii_within_few_percent(polygonal_results):
    for t, m, sh in polygonal_results:
        assert abs(m.capsule_radius_px - t.radius_px) < 0.03 * t.radius_px, (sh, t, m)
        assert abs(m.capsule_x_px - t.x_px) < 0.03 * t.radius_px
    rim_ok = [abs(m.rim_radius_px - t.rim_radius_px) < 0.04 * t.rim_radius_px for t, m, _ in polygonal_results]
    assert np.mean(rim_ok) >= 0.9


def test_fold_angles_match_corners(polygonal_results):
    good = 0
    for t, m, _ in polygonal_results:
        if m.folds != t.folds:
            continue
        tc = np.array(t.corner_angles_rad)
        d = [np.min(np.abs(np.angle(np.exp(1j * (a - tc))))) for a in m.fold_angles_rad]
        good += max(d) < 0.25 * 2 * np.pi / t.folds
    assert good >= 0.8 * N_CASES * 0.9


# Issue 3 target: >= 90 % of round capsules named so. Measured on 20-case seed sets 3000, 5000, 7000
# (docs/image.md); the test runs set 3000 (20 cases per state).
@pytest.mark.parametrize("state", ["axisymmetric", "spherical"])
def test_round_states_named_so(state):
    res = [_main(single_case(3000 + s, state)[0]) for s in range(N_CASES)]
    named = [m.state == state for m in res]
    assert np.mean(named) >= 0.9, [m.state for m in res]
    if state == "spherical":
        assert all(m.dv_over_v == 0.0 for m in res if m.state == "spherical")


def test_axisymmetric_rim_radius_and_dv():
    found = 0
    for s in range(6):
        img, t, sh = single_case(4000 + s, "axisymmetric")
        m = _main(img)
        if not np.isfinite(m.rim_radius_px):
            continue  # a missed rim is counted by test_round_states_named_so
        found += 1
        assert abs(m.rim_radius_px - t.rim_radius_px) < 0.03 * t.rim_radius_px, (sh, t, m)
        th_true = math.asin(t.rim_radius_px / t.radius_px)
        dv_true = (1 - math.cos(th_true)) ** 2 * (2 + math.cos(th_true)) / 2
        assert abs(m.dv_over_v - dv_true) < max(4 * m.dv_over_v_sd, 0.02)
    assert found >= 4


def test_several_capsules_and_border():
    rng = np.random.default_rng(11)
    caps = [(CapsuleShape(0.8, 6, 0.09, 2.0, 0.04, orientation=0.3), (130.0, 130.0), 95.0),
            (CapsuleShape(0.7), (390.0, 120.0), 80.0),
            (CapsuleShape(), (300.0, 330.0), 60.0),
            (CapsuleShape(0.8, 9, 0.08), (520.0, 360.0), 70.0)]  # cut by the right border
    img, truths = render_field(caps, (420, 560), shading="brightfield", camera=Camera(blur_px=1.2), rng=rng)
    ms = measure_array(img.astype(np.float32))
    assert len(ms) == 4
    for t in truths:
        m = min(ms, key=lambda m: math.hypot(m.capsule_x_px - t.x_px, m.capsule_y_px - t.y_px))
        assert abs(m.capsule_radius_px - t.radius_px) < 0.03 * t.radius_px
        if t.x_px + t.radius_px > 560:
            assert m.near_border
        else:
            assert not m.near_border and m.state == t.state
            if t.state == "polygonal":
                assert abs(m.folds - t.folds) <= 1


def test_dv_over_v_formula_and_derivative():
    th, dv, sd = dv_over_v_cap(50.0, 100.0, 1.0, 0.0)
    assert th == pytest.approx(math.pi / 6)
    c = math.cos(th)
    assert dv == pytest.approx((1 - c) ** 2 * (2 + c) / 2)
    eps = 1e-6
    num = (dv_over_v_cap(50.0 + eps * 100, 100.0)[1] - dv_over_v_cap(50.0 - eps * 100, 100.0)[1]) / (2 * eps)
    assert sd == pytest.approx(num * 0.01, rel=1e-5)


def test_mesh_is_closed_and_rim_where_stated():
    trimesh = pytest.importorskip("trimesh")
    shp = CapsuleShape(0.7, 5, 0.1, 2.0, 0.05)
    v, f = capsule_mesh(shp, n_rings=120)
    mesh = trimesh.Trimesh(v, f, process=True)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    # The inverted cap removes about twice the cap volume: V < 4/3 pi.
    th = 0.7
    expect = 4 / 3 * math.pi * (1 - (1 - math.cos(th)) ** 2 * (2 + math.cos(th)) / 2)
    assert abs(mesh.volume - expect) < 0.08 * expect
