import json
import shutil

import numpy as np
import pandas as pd
import pytest

from shellinfer.errors import InputError, TableError
from shellinfer.tables import OUTPUT_KEYS, RunStore, assemble, check_query, load_table, shipped_tables_dir
from shellinfer.tables.grid import d_over_r_from_fvk
from conftest import SMALL_GRID


@pytest.fixture(scope="module")
def table(fake_table_dir):
    return load_table(fake_table_dir / "table", allow_test_double=True)


def test_manifest_describes_grid_units_and_hashes(fake_table_dir, table):
    m = json.loads((fake_table_dir / "table" / "sweep.manifest.json").read_text())
    assert m["test_double"] and m["complete"] and m["coverage"]["runs"] == 10
    assert m["grid"]["fvk"] == [1e3, 1e4, 1e5] and m["grid"]["poisson"] == [0.0, 0.5]
    cols = m["files"]["trajectories"]["columns"]
    assert cols["pressure_over_landau"]["unit"] == "1" and cols["rim_angle_rad"]["unit"] == "rad"
    assert all(len(f["sha256"]) == 64 for f in m["files"].values())
    assert table.version == m["version"] and table.coverage["fvk_max"] == 1e5
    assert "test-double-1" in table.describe()


def test_interpolation_reproduces_grid_nodes(table):
    g = table.grid[table.grid["covered"]]
    out = table.interpolate_fvk(g["fvk"], g["poisson"], g["dv_over_v"])
    assert set(out) == set(OUTPUT_KEYS) and out["in_range"].all()
    for key in ("pressure_over_landau", "p_polygonal", "p_spherical", "folds_mean", "rim_angle_rad"):
        assert np.allclose(out[key], g[key], equal_nan=True), key
    # the same points by d/R
    out2 = table.interpolate(g["d_over_r"], g["poisson"], g["dv_over_v"])
    assert np.allclose(out2["pressure_over_landau"], out["pressure_over_landau"])


def test_interpolation_is_linear_between_nodes(table):
    g = table.grid.set_index(["fvk", "poisson", "dv_over_v"])
    p = lambda f, nu, v: g.loc[(f, nu, v), "pressure_over_landau"]
    mid = table.interpolate_fvk(1e4, 0.5, 0.655)["pressure_over_landau"]
    assert mid == pytest.approx(0.5 * (p(1e4, 0.5, 0.65) + p(1e4, 0.5, 0.66)))
    geo = table.interpolate_fvk(np.sqrt(1e4 * 1e5), 0.25, 0.7)["pressure_over_landau"]
    corners = [p(f, nu, 0.7) for f in (1e4, 1e5) for nu in (0.0, 0.5)]
    assert geo == pytest.approx(np.mean(corners))  # log fvk midpoint, nu midpoint
    probs = table.interpolate_fvk(3e4, 0.2, np.linspace(0, 0.8, 9))
    total = probs["p_spherical"] + probs["p_axisymmetric"] + probs["p_polygonal"] + probs["p_multi"]
    assert np.allclose(total, 1.0)


def test_outside_coverage_is_nan_and_flagged(table):
    fvk = np.array([5e2, 2e5, 1e4, 1e4, 1e4, np.nan])
    nu = np.array([0.2, 0.2, -0.3, 0.2, 0.2, 0.2])
    dv = np.array([0.3, 0.3, 0.3, 0.95, 0.3, 0.3])
    out = table.interpolate_fvk(fvk, nu, dv)
    assert out["in_range"].tolist() == [False, False, False, False, True, False]
    for key in OUTPUT_KEYS[:-1]:
        assert np.isnan(out[key][~out["in_range"]]).all(), key
    with pytest.raises(InputError, match="outside the table's coverage"):
        check_query(table, d_over_r_from_fvk(5e2, 0.2), 0.2, 0.3)


def test_vectorised_broadcasting(table):
    d = np.linspace(0.01, 0.1, 50)[:, None]
    out = table.interpolate(d, 0.3, np.linspace(0.0, 0.8, 40)[None, :])
    assert out["folds_mean"].shape == (50, 40) and out["in_range"].dtype == bool
    assert out["in_range"].any() and not out["in_range"].all()
    # W is conditional on a polygonal dimple: NaN where no neighbouring node has one, defined where one has
    assert np.isnan(out["folds_mean"][out["in_range"] & (out["p_polygonal"] == 0)]).all()
    assert np.isfinite(out["folds_mean"][out["in_range"] & (out["p_polygonal"] > 0)]).all()


def _copy(fake_table_dir, tmp_path):
    dst = tmp_path / "t"
    shutil.copytree(fake_table_dir / "table", dst)
    return dst


def test_tampered_file_is_rejected(fake_table_dir, tmp_path):
    dst = _copy(fake_table_dir, tmp_path)
    grid = pd.read_parquet(dst / "sweep.grid.parquet")
    grid.loc[0, "pressure_over_landau"] += 1.0
    grid.to_parquet(dst / "sweep.grid.parquet", index=False)
    with pytest.raises(TableError, match="checksum"):
        load_table(dst, allow_test_double=True)


def test_schema_mismatch_is_rejected(fake_table_dir, tmp_path):
    from shellinfer.tables.store import sha256_file

    dst = _copy(fake_table_dir, tmp_path)
    grid = pd.read_parquet(dst / "sweep.grid.parquet").drop(columns=["folds_sd"])
    grid.to_parquet(dst / "sweep.grid.parquet", index=False)
    m = json.loads((dst / "sweep.manifest.json").read_text())
    m["files"]["grid"]["sha256"] = sha256_file(dst / "sweep.grid.parquet")  # consistent hash, wrong schema
    (dst / "sweep.manifest.json").write_text(json.dumps(m))
    with pytest.raises(TableError, match="missing columns"):
        load_table(dst, allow_test_double=True)
    m["format_version"] = 99
    (dst / "sweep.manifest.json").write_text(json.dumps(m))
    with pytest.raises(TableError, match="format"):
        load_table(dst, allow_test_double=True)


def test_test_double_tables_are_never_taken_for_solver_tables(fake_table_dir, tmp_path):
    with pytest.raises(TableError, match="test-double"):
        load_table(fake_table_dir / "table")
    with pytest.raises(TableError, match="real solver output"):
        assemble(RunStore(fake_table_dir / "store"), SMALL_GRID.runs(), tmp_path)


def test_partial_sweep_gives_a_partial_table(fake_table_dir, tmp_path):
    store = RunStore(fake_table_dir / "store")
    specs = SMALL_GRID.runs() + [SMALL_GRID.runs()[0].__class__(3e5, 0.0, 0, 642)]
    manifest = json.loads(assemble(store, specs, tmp_path, allow_test_double=True).read_text())
    assert not manifest["complete"] and len(manifest["runs_missing"]) == 1


def test_shipped_table_loads_or_says_none_is_shipped():
    if (shipped_tables_dir() / "sweep.manifest.json").exists():
        table = load_table()
        assert table.manifest["test_double"] is False and table.coverage["runs"] >= 1
    else:
        with pytest.raises(TableError, match="no lookup table shipped yet"):
            load_table()
    with pytest.raises(TableError, match="no table manifest"):
        load_table("/nonexistent/sweep.manifest.json")


def test_single_point_table(tmp_path):
    """A one-run table (a trial sweep) answers only at its own (fvk, nu) and says so elsewhere."""
    from shellinfer.sweep import run_sweep
    from shellinfer.tables import RunSpec
    from shellinfer.tables.laws import write_laws
    from tables_double import fake_run

    spec = RunSpec(2e4, 0.3, 0, 642, 0.5)
    store = RunStore(tmp_path / "s")
    run_sweep([spec], store, run_fn=fake_run, workers=1)
    table = load_table(assemble(store, [spec], tmp_path / "t", allow_test_double=True), allow_test_double=True)
    out = table.interpolate_fvk([2e4, 2e4, 2.1e4, 2e4], [0.3, 0.31, 0.3, 0.3], [0.2, 0.2, 0.2, 0.55])
    assert out["in_range"].tolist() == [True, False, False, False]
    laws = json.loads(write_laws(table, tmp_path / "laws").read_text())
    assert laws["folds_exponent"] is None and laws["coverage"]["runs"] == 1
