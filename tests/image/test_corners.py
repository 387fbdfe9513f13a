"""Polygonal rims read axisymmetric (issue 21, the largest loss on the development corpus): rim points that
follow a plain W-fold rim on most azimuths but jump to a neighbouring feature on a few stretches spread the
rim spectrum, so no harmonic stands out of its local floor, and the spectral count alone called the rim
axisymmetric. Its corners are still plain: the count decides by the visible corners (the W-fold convexity
limit, Quilliet 2012 sec. 4.1, as the mesh observer does; folds.rim_corners).

The three rims are the located points (`RimFit.r_px`, outliers removed) of development-corpus capsules read
axisymmetric before (benchmarks/image_corpus, images dev_0086 capsule 0, dev_0056 capsule 0, dev_0045
capsule 1; truth W = 6, 6, 4; face-on fluorescence; docs/image_validation.md)."""

from pathlib import Path

import numpy as np
import pytest

from shellinfer.image.fitting import fit_fourier
from shellinfer.image.folds import count_folds
from shellinfer.image.rim import RimFit
from test_harmonics import _rim

DATA = Path(__file__).resolve().parent / "data"
FLAT = np.full((400, 400), 100.0, np.float32)  # no streak cue: the rim alone must give W


def _stored_rim(name):
    z = np.load(DATA / f"rim_points_{name}.npz")
    phi, r = z["phi"].astype(float), z["r"].astype(float)
    curve = fit_fourier(phi, r, int(z["order"]), corr_len=float(z["corr_len"]))
    rim = RimFit(True, "", 10.0, 1.0, 1.0, phi, r, curve, 200.0, 200.0, float(curve.coef_cos[0]), 0.5,
                 clipped_fraction=float(z["clipped"]))
    return rim, float(z["noise_px"]), int(z["W"])


@pytest.mark.parametrize("name", ["dev_0086_0", "dev_0056_0", "dev_0045_1"])
def test_rim_with_mislocated_stretches_reads_its_corners(name):
    rim, noise_px, w = _stored_rim(name)
    fc = count_folds(FLAT, 200.0, 200.0, rim, noise_px=noise_px)
    assert fc.state == "polygonal" and abs(fc.folds - w) <= 1, fc
    assert fc.folds_sd > 0 and 0 < fc.confidence <= 1, fc


@pytest.mark.parametrize("seed", range(4))
def test_round_noisy_rim_with_gaps_stays_axisymmetric(seed):
    """The same decision on a round rim (noise 0.3 px, three gaps, six outliers of 12 px): no corners."""
    fc = count_folds(FLAT, 200.0, 200.0, _rim(6, 0.0, seed), noise_px=0.5)
    assert fc.state == "axisymmetric", fc


def test_censored_rim_is_not_counted_by_its_corners():
    """A rim at the outer search limit on more than CLIPPED_MIN of azimuths: its corners beyond the limit
    are not located, so the corner count is not used (the spectrum alone decides, as before)."""
    rim, noise_px, _ = _stored_rim("dev_0086_0")
    clipped = RimFit(**{**rim.__dict__, "clipped_fraction": 0.2})
    fc = count_folds(FLAT, 200.0, 200.0, clipped, noise_px=noise_px)
    assert not fc.by_corners, fc
