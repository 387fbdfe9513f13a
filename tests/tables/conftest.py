import pytest

from shellinfer.sweep import run_sweep
from shellinfer.tables import GridSpec, RunStore, assemble


SMALL_GRID = GridSpec(fvk_values=(1e3, 1e4, 1e5), poisson=(0.0, 0.5), seeds=2, vertices=642)


@pytest.fixture(scope="session")
def fake_table_dir(tmp_path_factory):
    """A small table assembled from the test double (10 runs): machinery only, not physics."""
    from tables_double import fake_run

    root = tmp_path_factory.mktemp("faketable")
    store = RunStore(root / "store")
    report = run_sweep(SMALL_GRID.runs(), store, run_fn=fake_run, workers=1)
    assert not report.failed
    assemble(store, SMALL_GRID.runs(), root / "table", name="sweep", allow_test_double=True)
    return root
