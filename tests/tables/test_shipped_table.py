"""The shipped lookup table against the paper (issue 4), whenever one is shipped.

These read the real solver runs in ``lookup_tables/`` (no computation): provenance, the first
buckling law, and the fold law: the table's W stays at 4-5 while the paper's grows as (d/R)^-1/2
(lookup_tables/README.md), as the solver's fold count on locally refined meshes does (issue 23,
docs/resolved_w.md): the test states that result.
"""

import numpy as np
import pytest

from shellinfer.laws import RESOLVED_FOLDS_EXPONENT_TOLERANCE
from shellinfer.tables import load_table, shipped_tables_dir
from shellinfer.tables.grid import d_over_r_from_fvk
from shellinfer.tables.laws import buckle1_theory, fit_laws

pytestmark = pytest.mark.skipif(not (shipped_tables_dir() / "sweep.manifest.json").exists(),
                                reason="no lookup table shipped")


@pytest.fixture(scope="module")
def table():
    return load_table()


def test_provenance(table):
    runs = table.runs
    assert table.manifest["test_double"] is False
    assert len(runs) >= 5
    # Every run records its solver version, mesh and seed, and the mesh resolves sqrt(dR).
    assert set(table.manifest["solver_versions"]) and all(runs["solver_version"].notna())
    assert np.allclose(runs["d_over_r"], d_over_r_from_fvk(runs["fvk"], runs["poisson"]))
    assert (runs["vertices"] >= 10242).all()


def test_first_buckling_volume_within_20_percent(table):
    """(dV/V)_buck1 = sqrt(3 (1 - nu)/(1 + nu)) d/R (Quilliet 2012, eq. (8)), median within 20 %
    and every run within 30 % (the recorded value is the last spherical equilibrium, up to one
    step of 8 % of the theory below the true point)."""
    runs = table.runs
    ratio = runs["buckle1_dv_over_v"] / buckle1_theory(runs["d_over_r"], runs["poisson"])
    assert ratio.notna().all()
    assert 0.8 <= float(np.median(ratio)) <= 1.2
    assert ratio.between(0.7, 1.3).all(), ratio.tolist()


def test_no_second_buckling_below_the_paper_threshold(table):
    """Paper: no polygonal state below gamma_c = 4170 (its fit of buck2 diverges there). The table
    agrees up to dV/V 0.6 at every nu; deeper, a W = 4 undulation grows gradually as the rim nears
    the equator (fold SNR 2 at 0.6 -> 13 at 0.73 for nu 0) and is called polygonal from dV/V 0.636
    (nu -0.8), 0.654 (-0.5), 0.727 (0), 0.798 (0.3) at fvk 2579 and 0.80 at fvk 1436, nu -0.8
    (lookup_tables/README.md): a departure in deep states, stated, not the paper's second buckling."""
    low = table.runs[table.runs["fvk"] < 3000]
    b2 = low["buckle2_dv_over_v"]
    assert len(low) and (b2.isna() | (b2 > 0.6)).all(), b2.tolist()
    assert low.loc[low["fvk"] < 2000, "folds_deflated"].isna().all()


def test_fold_exponent_is_the_refined_models_not_the_papers(table):
    """The table's W_deflated(d/R) against the solver's own fold count on locally refined meshes (issue
    23, laws.RESOLVED_FOLDS: W 4 at d/R 0.025, 0.012 and 0.0067): flat within half a fold over that span
    (fitted exponent -0.017 on the shipped runs), not the paper's (d/R)^-1/2; `tables laws` reports both
    checks."""
    from shellinfer.tables.laws import _checks

    fits = fit_laws(table.runs)
    assert fits["folds_runs"] >= 3
    assert abs(fits["folds_exponent"]) <= RESOLVED_FOLDS_EXPONENT_TOLERANCE
    checks = _checks(fits)
    assert checks["folds_exponent_refined"]["pass"] and not checks["folds_exponent"]["pass"]


def test_infer_with_the_shipped_table(table, tmp_path):
    """`infer --forward tables` on the shipped table: the posterior lies inside the table's covered
    d/R range, the summary names the table version it used, and the table predicts the observed
    W = 4 at the posterior median. (The table's W is ~4 over most of its range, so d/R is only
    weakly constrained: its median moves with the coverage, 0.053 with 33 runs, 0.034 with 36.)"""
    import json

    from shellinfer.cli import main

    if len(set(table.coverage["poisson"])) < 2:
        pytest.skip("the table has one Poisson ratio: the nu prior cannot lie inside it")
    out = tmp_path / "inf"
    rc = main(["infer", "--forward", "tables", "--folds", "4", "--dv-over-v", "0.6", "--radius-um", "20",
               "--poisson-range", str(min(table.coverage["poisson"])), str(max(table.coverage["poisson"])),
               "--seed", "1", "--walkers", "16", "--max-steps", "1500", "--no-report", "--out", str(out)])
    assert rc == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["forward_model"]["name"] == "tables" and doc["forward_model"]["version"] == table.version
    d = doc["parameters"]["d_over_r"]
    runs = table.runs
    lo, hi = float(runs["d_over_r"].min()), float(runs["d_over_r"].max())
    assert lo <= d["q05"] <= d["median"] <= d["q95"] <= hi
    # nu is not identified by W and dV/V (no median reported): check across its prior range.
    nus = np.linspace(min(table.coverage["poisson"]), max(table.coverage["poisson"]), 5)
    pred = table.interpolate(d["median"], nus, 0.6)
    assert pred["in_range"].sum() >= 3
    assert abs(float(np.nanmean(pred["folds_mean"][pred["in_range"]])) - 4.0) <= 1.0
