"""Harmonic confusion (issue 21, class 3): a clear W-fold rim must read W for W = 3..15, also when the rim
points leave short gaps (a faint or shadowed stretch, rejected outliers). An order-48 Fourier series
through such a gap diverged (a spike to the outline on the overlay) and its broadband spectrum hid the
fold harmonics: seven- and ten-fold rims read axisymmetric, six-fold ones W = 3."""

from pathlib import Path

import numpy as np
import pytest

from shellinfer.image.fitting import fit_fourier
from shellinfer.image.folds import count_folds
from shellinfer.image.rim import FOURIER_ORDER, N_PHI, RimFit, fourier_order

DATA = Path(__file__).resolve().parent / "data"
R0 = 90.0
IMG = np.full((260, 260), 100.0, np.float32)  # no streak cue: the rim alone must give W


def _rim(folds, amp, seed, gaps=((40, 8), (300, 6), (520, 5)), sharp=2.0, noise=0.3, outliers=6):
    """Rim points r(phi) with W corners (profile ((1 + cos W phi) / 2)^sharp), noise, gaps (start, width
    in azimuth bins of 0.5 deg) and a few outliers."""
    rng = np.random.default_rng(seed)
    phi = np.linspace(0, 2 * np.pi, N_PHI, endpoint=False)
    m = ((1 + np.cos(folds * (phi - rng.uniform(0, 2 * np.pi)))) / 2) ** sharp
    r = R0 * (1 + amp * (m - m.mean())) + rng.normal(0, noise, N_PHI)
    for start, width in gaps:
        r[start:start + width] = np.nan
    bad = rng.choice(N_PHI, outliers, replace=False)
    r[bad] += rng.choice([-1, 1], outliers) * 12.0
    order = min(FOURIER_ORDER, fourier_order(r))
    curve = fit_fourier(phi, r, order, corr_len=1.5)
    return RimFit(True, "", 10.0, 1.0, 1.0, phi, r, curve, 130.0, 130.0, R0, 0.5)


@pytest.mark.parametrize("folds", [3, 4, 5, 6, 7, 8, 10, 12, 15])
def test_clear_rims_read_their_fold_count(folds):
    for seed in range(3):
        fc = count_folds(IMG, 130.0, 130.0, _rim(folds, 0.05, seed))
        assert fc.state == "polygonal" and fc.folds == folds, (seed, fc)


def test_rejected_points_do_not_make_the_curve_diverge():
    """Rim points of a ten-fold Lambert render (tests/image/data/rim_points_w10_lambert.npz, as the path
    search gave them: 720 azimuths, W = 10, rim ~98 px): the robust fit rejects 165 of them, leaving gaps
    after the order (48) was chosen; unpenalised, the series then swung from 26 to 160 px and the rim
    read axisymmetric."""
    z = np.load(DATA / "rim_points_w10_lambert.npz")
    phi, r = z["phi"], z["r"].astype(float)
    curve = fit_fourier(phi, r, int(z["order"]), corr_len=float(z["corr_len"]))
    dense = curve(np.linspace(0, 2 * np.pi, 2000))
    assert 85 < dense.min() and dense.max() < 112
    rim = RimFit(True, "", 10.0, 1.0, 1.0, phi, np.where(curve.inliers, r, np.nan), curve, 200.0, 200.0,
                 float(curve.coef_cos[0]), 0.5)
    fc = count_folds(np.full((400, 400), 100.0, np.float32), 200.0, 200.0, rim)
    assert fc.state == "polygonal" and fc.folds == 10, fc
