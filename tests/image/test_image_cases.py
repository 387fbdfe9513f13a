"""Issue 21's examiner cases (tests/data/image_cases, rendered by the examiner's own ray caster, truth.json)
through the rim and fold stage, given the true outline (the capsule stage, outline.py, is tested by
test_outline.py; here its errors would hide this stage's). Classes 2-4: deep rims (0.95-0.98 R), six- and
seven-fold rims, a 30 deg tilt. Known failures are strict xfails with what the module reports."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import shellinfer.image.measure as measure
from shellinfer.image.fitting import CircleFit
from shellinfer.image.outline import Candidate

CASES = Path(__file__).resolve().parents[1] / "data" / "image_cases"
TRUTH = {c["file"]: c for c in json.loads((CASES / "truth.json").read_text())["cases"]}
XFAIL = {
    "sixfold_reflected.png": "axisymmetric: the path follows the lit crest on one side and the shadow edge on the other "
                             "(rim at the search limit on 14 % of azimuths); the six corners are not in the found curve",
    "deep_w6_rim095.png": "spherical: rim at 0.97 R, beyond the 0.92 R search band, and no comb of creases in the annulus",
    "deep_w4_rim098_reflected.png": "spherical: rim at 0.98 R, beyond the search band, no comb of creases",
    "tilted30_w5_reflected.png": "spherical: the far side of the tilted rim runs into the outline band and the near side "
                                 "into the shadow; no closed path about the capsule centre",
}


def _measure_with_true_outline(name, monkeypatch):
    caps = TRUTH[name]["capsules"]
    monkeypatch.setattr(measure, "find_candidates", lambda img, **kw: (
        [Candidate(c["cx"], c["cy"], c["radius_px"], i, False) for i, c in enumerate(caps)], None, None))
    monkeypatch.setattr(measure, "refine_outline", lambda img, cand, others, **kw: CircleFit(
        cand.x, cand.y, cand.r, 0.1, 0.1, 0.2, 1.0, np.ones(8, bool)))
    (m,) = measure.measure_image(CASES / name)
    return caps[0], m


@pytest.mark.parametrize("name", sorted(TRUTH))
def test_examiner_case_state_and_folds(name, monkeypatch, request):
    t, m = _measure_with_true_outline(name, monkeypatch)
    info = (name, m.state, m.folds, m.dv_over_v, m.error[:80])
    if name in XFAIL:
        request.applymarker(pytest.mark.xfail(reason=XFAIL[name], strict=True))
    assert m.state == t["state"], info
    if t["state"] == "polygonal":
        assert abs(m.folds - t["W"]) <= 1, info
        assert m.folds_sd > 0 or m.folds == t["W"], info
    if math.isfinite(m.dv_over_v) and "censored" not in m.error:
        assert abs(m.dv_over_v - t["dv_over_v"]) <= max(3 * m.dv_over_v_sd, 0.03), info
