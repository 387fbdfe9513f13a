"""The shipped lookup table against the paper (issue 4), whenever one is shipped.

These read the real solver runs in ``lookup_tables/`` (no computation): provenance, the first
buckling law, and the fold law. The fold law is known to fail (the solver's quasi-static path stays
on W = 4-5 while the paper's W grows as (d/R)^-1/2; lookup_tables/README.md): a strict xfail, so
that a table which reproduces it turns the test red until the mark is removed.
"""

import numpy as np
import pytest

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
    """(dV/V)_buck1 = sqrt(3 (1 - nu)/(1 + nu)) d/R (paper eq. Buck1 tridi), median within 20 %
    and every run within 30 % (the recorded value is the last spherical equilibrium, up to one
    step of 8 % of the theory below the true point)."""
    runs = table.runs
    ratio = runs["buckle1_dv_over_v"] / buckle1_theory(runs["d_over_r"], runs["poisson"])
    assert ratio.notna().all()
    assert 0.8 <= float(np.median(ratio)) <= 1.2
    assert ratio.between(0.7, 1.3).all(), ratio.tolist()


def test_no_second_buckling_below_the_paper_threshold(table):
    """Paper: no polygonal state below gamma_c = 4170 (its fit of buck2 diverges there)."""
    low = table.runs[table.runs["fvk"] < 3000]
    assert len(low) and low["buckle2_dv_over_v"].isna().all() and low["folds_deflated"].isna().all()


@pytest.mark.xfail(strict=True, reason="W_deflated stays at 4-5 (quasi-static path trapped on low-W "
                                       "branches; lookup_tables/README.md), paper exponent -1/2")
def test_fold_exponent(table):
    fits = fit_laws(table.runs)
    assert fits["folds_runs"] >= 3
    assert -0.65 <= fits["folds_exponent"] <= -0.35
