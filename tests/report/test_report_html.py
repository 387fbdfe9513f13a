"""The HTML report: results first, curated inputs, ordered quantiles, caveats exactly when they apply."""

import dataclasses
import re

import numpy as np
import pytest

from shellinfer.forward import make_forward
from shellinfer.inference import Observation, Problem, SamplerSettings, infer
from shellinfer.report import method_paragraph, render_report
from shellinfer.report.html import QUANTILE_HEADERS, caveats, data_rows
from shellinfer.report.predictive import folds_check

FAST = SamplerSettings(nwalkers=16, min_steps=300, max_steps=300, chunk=300, prior_draws=2000)

#: A measurement row as `shellinfer analyse` passes it: CapsuleMeasurement.to_row + image + pixel size.
MEASUREMENT = {
    "image": "/some/absolute/folder/cap_7.png", "pixel_size_um": 0.25, "file": "/some/absolute/folder/cap_7.png",
    "page": 0, "status": "ok", "error": "", "capsule_x_px": 199.99, "capsule_y_px": 200.05,
    "capsule_radius_px": 80.0, "capsule_radius_sd_px": 0.5, "near_border": False, "rim_x_px": 200.0,
    "rim_y_px": 200.0, "rim_radius_px": 60.0, "rim_radius_sd_px": 0.5, "rim_angle_rad": 0.848,
    "dv_over_v": 0.6, "dv_over_v_sd": 0.04, "folds": 9, "folds_sd": 0.0, "folds_confidence": 1.0,
    "state": "polygonal", "fold_angles_rad": "0.6436;1.3439;2.0399", "rim_modulation": 0.0335,
    "rim_clipped_fraction": 0.0, "outline_modulation": 0.0, "capsule_radius_um": 20.0, "capsule_radius_sd_um": 0.125,
}

RAW_KEYS = ("effective_state", "dv_over_v_sd_used", "fold_angles_rad", "capsule_x_px", "rim_angle_rad", "p_value", "folds_sd")


def _post(**obs):
    return infer(Problem(Observation(**obs), make_forward("laws")), seed=1, settings=FAST)


@pytest.fixture(scope="module")
def typed():
    """W and dV/V typed in: state implied by W, R without sd, dV/V sd defaulted, no pressure."""
    post = _post(folds=9, dv_over_v=0.6, radius_um=20)
    return post, render_report(post, title="typed")


@pytest.fixture(scope="module")
def careful():
    """Everything given, dV/V outside the W law's window (0.53-0.76), with a pressure."""
    post = _post(folds=9, dv_over_v=0.3, dv_over_v_sd=0.03, state="polygonal", radius_um=20, radius_sd_um=1,
                 pressure_pa=50, pressure_sd_pa=5)
    return post, render_report(post, title="careful")


@pytest.fixture(scope="module")
def measured():
    post = _post(folds=9, dv_over_v=0.6, dv_over_v_sd=0.04, state="polygonal", radius_um=20.0, radius_sd_um=0.125)
    return post, render_report(post, title="analyse: cap_7.png", measurement=MEASUREMENT, overlay_png_b64="AAAA")


def _results(html):
    start = html.index("id='results'")
    return html[start:html.index("</div>", start)]


def test_results_box_comes_before_any_table(typed, careful, measured):
    for _, html in (typed, careful, measured):
        assert html.index("id='results'") < html.index("<table")
        assert html.index("id='results'") < html.index("Data used") < html.index("Posterior")
        box = _results(html)
        assert "shell thickness d" in box and "relative thickness d/R" in box and "68 % interval" in box


def test_headline_is_rounded_to_its_interval(typed):
    post, html = typed
    q16, med, q84 = np.quantile(post.samples["thickness_um"], [0.16, 0.5, 0.84])
    decimals = 1 - int(np.floor(np.log10(q84 - q16)))  # two significant digits of the 68 % width
    assert decimals >= 2 and f"<b>{med:.{decimals}f}</b>" in _results(html)
    assert not re.search(r"\d\.\d{5,}", html.split("<div class=\"fig\">")[0])  # no 0.27561055695527686


def test_young_modulus_in_the_results_only_with_a_pressure(typed, careful):
    assert "Young modulus Y3D</td>" not in _results(typed[1])
    assert "Young modulus Y3D</td>" in _results(careful[1]) and "Pa" in _results(careful[1])


def test_quantile_columns_in_increasing_order(typed):
    headers = re.findall(r"<th[^>]*>([^<]*)</th>", typed[1])
    i = headers.index(QUANTILE_HEADERS[0])
    assert headers[i:i + 5] == ["5 %", "16 %", "50 %", "84 %", "95 %"]
    assert ">1<" not in typed[1]  # no unit "1" for dimensionless quantities


def test_no_raw_keys_paths_or_dicts(measured, typed):
    for _, html in (measured, typed):
        text = html.replace(html[html.index("<style>"):html.index("</style>")], "")
        for key in RAW_KEYS:
            assert key not in text, key
        assert "/some/absolute" not in text and "{'" not in text and "None" not in text
    assert "cap_7.png" in measured[1] and "measurement overlay" in measured[1]


def test_caveats_apply_exactly_when_they_should(typed, careful):
    t, c = " ".join(caveats(typed[0])), " ".join(caveats(careful[0]))
    assert "assumed polygonal" in t and "assumed polygonal" not in c
    assert "treated as exact" in t and "treated as exact" not in c
    assert "extrapolated" in c and "extrapolated" not in t
    assert "Young modulus" in t and "No pressure" not in c
    assert "sd was given for" in t and "sd was given for" not in c
    for caveat in ("assumed polygonal", "treated as exact", "does not reproduce"):
        assert caveat in _results(typed[1])
    assert "extrapolated" in _results(careful[1])


def test_model_status_caveat_only_when_the_fold_law_is_used(typed):
    post = typed[0]
    assert any("does not reproduce" in c for c in caveats(post))
    state_only = dataclasses.replace(post, flags=(), problem=dataclasses.replace(
        post.problem, observation=Observation(state="axisymmetric", dv_over_v=0.3, dv_over_v_sd=0.03)))
    assert not any("does not reproduce" in c for c in caveats(state_only))
    assert not any("assumed" in c for c in caveats(state_only))


def test_model_status_gives_the_resolved_fold_count_against_the_law():
    """The caveat quotes the solver's W on refined meshes beside the paper's law at the same shells,
    the law's value computed, not written in (gamma 6.06e4, nu 0.5: 0.94 / sqrt(0.0122) = 8.5), and
    says which state is not converged in the mesh (energy change above 1 % a level)."""
    from shellinfer.report.html import MODEL_STATUS

    assert ("W = 4 at \u03b3 = 6.06\u00a0\u00d7\u00a010\u2074, \u03bd = 0.5, \u0394V/V = 0.6 (the law: 8.5; energy "
            "+1.55 % under the last refinement: not yet converged)") in MODEL_STATUS
    assert "(the law: 6.0; energy +0.35 % under the last refinement)" in MODEL_STATUS
    assert "(the law: 11.5; energy +2.76 % under the last refinement: not yet converged)" in MODEL_STATUS


def test_measured_data_are_said_to_be_measured(measured):
    post, html = measured
    rows = {q: n for q, _, n in data_rows(post.problem.observation, MEASUREMENT)}
    assert rows["fold count W"].startswith("measured") and rows["shape state"] == "measured"
    text = method_paragraph(post, MEASUREMENT)
    assert "measured on the micrograph cap_7.png" in text and "image module" in text
    assert "measured on the micrograph" not in method_paragraph(post)


def test_method_paragraph_states_the_assumptions(typed, careful):
    t, c = method_paragraph(typed[0]), method_paragraph(careful[0])
    assert "assumed from W" in t and "treated as exact" in t and "sd assumed" in t
    assert "extrapolated" in c and "extrapolated" not in t
    assert "not identified" in t and "Y3D" in c


def test_predictive_check_reports_the_count_probability():
    at_mode = folds_check(np.array([8, 9, 9, 9, 10] * 20), 9)
    assert at_mode.p_observed == pytest.approx(0.6) and at_mode.verdict.startswith("consistent")
    far = folds_check(np.array([20, 21, 22, 19] * 50), 9)
    assert far.p_observed == 0 and far.verdict.startswith("not reproduced") and "low" in far.verdict
    assert folds_check(None, 9) is None


def test_predictive_table_in_the_report(typed):
    html = typed[1]
    assert "P(W_rep = 9)" in html and "90% predictive interval" in html and "verdict" in html
    assert "p = 1.00" not in html


def test_tables_forward_carries_its_own_fold_caveat(typed):
    """With the shipped tables the fold caveat is the tables' (unresolved tips), not the paper law's;
    and the report names the table's file, not where it lies on this machine."""
    post = typed[0]
    tables = make_forward("tables")
    on_tables = dataclasses.replace(post, problem=dataclasses.replace(post.problem, forward=tables))
    texts = " ".join(caveats(on_tables))
    assert "s-cone tips" in texts and "does not reproduce" not in texts
    assert str(tables.table.path) not in tables.describe()
