"""End to end with the real forward solver: one coarse run through store, assembly, load and laws."""

import pytest

from shellinfer.sweep import run_sweep
from shellinfer.tables import RunSpec, RunStore, assemble, load_table
from shellinfer.tables.laws import write_laws

pytestmark = pytest.mark.slow


def test_one_real_run_becomes_a_table(tmp_path):
    solver = pytest.importorskip("shellinfer.solver")
    if not hasattr(solver, "simulate"):
        pytest.skip("shellinfer.solver.simulate not available yet")
    spec = RunSpec(1e4, 0.3, 0, 2562, 0.3)  # coarse mesh, shallow deflation: machinery check, not physics
    store = RunStore(tmp_path / "store")
    report = run_sweep([spec], store, workers=1)
    assert report.computed == (spec.run_id,), report.failed
    stored = store.read(spec)
    assert stored.record["solver_version"] and stored.record["mesh"]["vertices"] == 2562
    assert stored.trajectory["dv_over_v"].max() > 0.1
    manifest = assemble(store, [spec], tmp_path / "table")
    table = load_table(manifest)
    assert not table.manifest["test_double"]
    out = table.interpolate_fvk(1e4, 0.3, 0.05)
    assert out["in_range"] and out["pressure_over_landau"] > 0
    assert (tmp_path / "laws" / "laws.json").exists() or write_laws(table, tmp_path / "laws").exists()
