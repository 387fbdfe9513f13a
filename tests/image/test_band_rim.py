"""A deep rim in the outline band (issue 21, failure class 2; docs/image.md step 5, docs/image_validation.md
session 20).

dev_0107 capsule 1 (development corpus, fluorescence, procedural W = 10, dV/V 0.57, face-on): the rim lies at
0.955 R, its corners run out towards the silhouette and its sides sag between them, a ring of ten scallops
plain to the eye just inside the bright limb. The main search ends at 0.92 R, so no rim was found there and the
capsule read `spherical`. rim.find_band_rim searches the band out to the outline with each radius' azimuthal
median removed (the round outline's own edge is the same on every azimuth) and folds.band_corners counts the
path's corners. dev_0144 capsule 0: a round rim censored at the main limit gives way to a polygonal rim in the
band. dev_0056 capsule 1 (fluorescence, a sphere) is the guard: its band holds no coherent path.

The crops are the corpus images around the capsule, stored with the truth centre, radius (crop pixels), W,
dV/V and rim radius (units of R).
"""

from pathlib import Path

import numpy as np

from shellinfer.image.measure import measure_array

DATA = Path(__file__).resolve().parent / "data"


def _crop(name):
    z = np.load(DATA / f"crop_{name}.npz")
    return z["image"], tuple(float(v) for v in z["centre_radius"]), int(z["W"]), float(z["rim_radius"])


def _nearest(img, cx, cy):
    ms = measure_array(img, rng=np.random.default_rng(0))
    return min(ms, key=lambda m: np.hypot(m.capsule_x_px - cx, m.capsule_y_px - cy))


def test_scalloped_rim_in_the_outline_band_is_counted():
    img, (cx, cy, R), w, rim_radius = _crop("dev_0107_1")
    m = _nearest(img, cx, cy)
    assert abs(m.capsule_radius_px - R) <= 0.03 * R, m.capsule_radius_px
    assert m.state == "polygonal" and abs(m.folds - w) <= 1, (m.state, m.folds, m.error)
    # The censored rim radius holds the true one (0.955 R) within its sd.
    assert abs(m.rim_radius_px - rim_radius * R) <= max(m.rim_radius_sd_px, 0.01 * R), (m.rim_radius_px, m.rim_radius_sd_px)
    assert len(m.fold_tips_px) == m.folds


def test_censored_round_rim_gives_way_to_the_band_rim():
    # dev_0144 capsule 0 (fluorescence, procedural W = 7, rim 0.942 R, tilt 12 deg): the main search found a
    # round feature at its 0.92 R limit on 10 % of azimuths and read it axisymmetric; the crest lies beyond.
    img, (cx, cy, R), w, _ = _crop("dev_0144_0")
    m = _nearest(img, cx, cy)
    assert m.state == "polygonal" and abs(m.folds - w) <= 1, (m.state, m.folds, m.error)
    assert "outline band" in m.error


def test_sphere_has_no_rim_in_the_outline_band():
    from shellinfer.image.rim import find_band_rim

    img, (cx, cy, R), _, _ = _crop("dev_0056_1")
    m = _nearest(img, cx, cy)
    band = find_band_rim(img, m.capsule_x_px, m.capsule_y_px, m.capsule_radius_px, rng=np.random.default_rng(0),
                         edge_px=1.5)
    assert not band.found, band.reason
    assert m.state == "spherical", (m.state, m.folds, m.error)
