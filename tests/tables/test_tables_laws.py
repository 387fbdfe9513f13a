import json

import numpy as np
import pandas as pd
import pytest

from shellinfer.tables import load_table
from shellinfer.tables.laws import buckle1_theory, fit_laws, hutchinson_over_landau, write_laws


def _synthetic_runs(n=40, seed=0):
    """Per-run observables obeying the paper's laws with multiplicative noise (fit check, not physics)."""
    rng = np.random.default_rng(seed)
    fvk = np.geomspace(5e3, 5e5, n)
    nu = rng.choice([-0.8, -0.5, 0.0, 0.3, 0.5], n)
    d = np.sqrt(12 * (1 - nu**2) / fvk)
    noise = lambda s: np.exp(s * rng.standard_normal(n))
    return pd.DataFrame({
        "fvk": fvk, "poisson": nu, "d_over_r": d,
        "folds_deflated": 0.94 * d**-0.5 * noise(0.05),
        "buckle1_dv_over_v": buckle1_theory(d, nu) * noise(0.03),
        "buckle1_pressure_over_landau": hutchinson_over_landau(nu) * noise(0.03),
        "buckle2_dv_over_v": 8470 * fvk**-1.085 * noise(0.1),
        "axisymmetric_before_polygonal": np.ones(n, bool),
        "pressure_min_over_landau": 0.75 * d**0.5 * (1 - nu**2) ** -0.773 * noise(0.02),
    })


def test_fits_recover_known_laws():
    fits = fit_laws(_synthetic_runs())
    assert fits["folds_exponent"] == pytest.approx(-0.5, abs=0.03)
    assert fits["folds_prefactor_fixed_exponent"] == pytest.approx(0.94, rel=0.03)
    assert fits["buckle1_ratio_median"] == pytest.approx(1.0, abs=0.02)
    assert fits["buckle1_pressure_ratio_median"] == pytest.approx(1.0, abs=0.02)
    assert fits["buckle2_exponent"] == pytest.approx(-1.085, abs=0.05)
    assert np.log(fits["buckle2_prefactor"]) == pytest.approx(np.log(8470), abs=0.6)
    assert fits["pressure_min_nu_exponent"] == pytest.approx(0.773, abs=0.05)
    assert fits["pressure_min_exponent"] == pytest.approx(2.5, abs=0.05)


def test_buckle2_below_the_paper_threshold_is_counted_not_fitted():
    """Wrinkles below gamma_c = 4170 (the paper has none; the table finds deep W = 4 states there)
    must not bend the fit of the paper's law, which holds above it."""
    runs = _synthetic_runs()
    low = runs.iloc[:5].copy()
    low["fvk"] = [800.0, 1436.0, 2579.0, 2579.0, 3000.0]
    low["buckle2_dv_over_v"] = [0.8, 0.8, 0.64, 0.73, 0.7]
    fits = fit_laws(pd.concat([runs, low], ignore_index=True))
    ref = fit_laws(runs)
    assert fits["buckle2_runs_below_threshold"] == 5 and ref["buckle2_runs_below_threshold"] == 0
    assert fits["buckle2_runs"] == ref["buckle2_runs"]
    assert fits["buckle2_exponent"] == pytest.approx(ref["buckle2_exponent"], abs=1e-12)


def test_fits_fail_soft_without_data():
    runs = _synthetic_runs(3)
    runs["folds_deflated"] = np.nan
    runs["axisymmetric_before_polygonal"] = False
    fits = fit_laws(runs)
    assert fits["folds_exponent"] is None and fits["buckle2_exponent"] is None and fits["folds_runs"] == 0


def test_laws_json_and_figures(fake_table_dir, tmp_path):
    table = load_table(fake_table_dir / "table", allow_test_double=True)
    path = write_laws(table, tmp_path)
    laws = json.loads(path.read_text())
    for key in ("coverage", "folds_exponent", "folds_prefactor_fixed_exponent", "buckle1_ratio_median",
                "buckle2_prefactor", "buckle2_exponent"):
        assert key in laws
    assert laws["coverage"] == {**laws["coverage"], "fvk_min": 1e3, "fvk_max": 1e5, "poisson": [0.0, 0.5], "runs": 10}
    assert laws["table"]["source"].startswith("TEST DOUBLE")
    for name in laws["figures"].values():
        assert (tmp_path / name).stat().st_size > 1000
    assert set(laws["figures"]) == {"folds", "buckle1", "buckle1_pressure", "buckle2", "pressure_min"}


def test_fold_fit_counts_how_far_the_mesh_resolved_each_window():
    runs = _synthetic_runs(12)
    runs["folded_from_dv_over_v"] = [np.inf] * 3 + [0.6] * 2 + [0.4] * 2 + [np.nan] * 5
    runs.loc[5:6, "folds_deflated"] = np.nan  # cut before the window: no W_deflated
    fits = fit_laws(runs)
    assert (fits["folds_runs_fold_free"], fits["folds_runs_cut_in_window"], fits["folds_runs_unrecorded"]) == (3, 2, 5)
    assert fits["folds_runs"] == 10
    assert fit_laws(_synthetic_runs(12))["folds_runs_unrecorded"] == 12  # no column: nothing recorded
