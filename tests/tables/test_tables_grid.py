import math

import numpy as np
import pytest

from shellinfer.errors import InputError
from shellinfer.tables import GridSpec, RunSpec, d_over_r_from_fvk, edge_over_sqrt_dr, fvk_from_d_over_r, mesh_edge_over_r, mesh_for


def test_default_grid_spans_the_paper_range():
    grid = GridSpec()
    fvk = grid.fvk_grid()
    assert len(fvk) >= 10 and fvk[0] == pytest.approx(8e2) and fvk[-1] >= 5e5
    assert np.all(np.diff(np.log(fvk)) > 0)
    assert set(grid.poisson) >= {-0.8, -0.5, 0.0, 0.3, 0.5}
    runs = grid.runs()
    assert len({r.run_id for r in runs}) == len(runs)  # ids are unique keys
    # Several seeds where W scatters (second buckling exists), one below.
    for r in runs:
        n = sum(1 for s in runs if (s.fvk, s.poisson) == (r.fvk, r.poisson))
        assert n == (3 if r.fvk >= 4170 else 1)


def test_every_default_mesh_resolves_sqrt_dr():
    for r in GridSpec().runs():
        assert r.vertices >= 10242
        assert edge_over_sqrt_dr(r.vertices, r.fvk, r.poisson) <= 0.4
        # and is the coarsest icosphere that does (so the sweep costs no more than needed)
        coarser = (r.vertices - 2) // 4 + 2
        if coarser >= 10242:
            assert edge_over_sqrt_dr(coarser, r.fvk, r.poisson) > 0.4


def test_mesh_edge_matches_icosphere():
    # 10,242 vertices: an edge of about 0.0376 R (area-equivalent); trimesh's mean edge within 10 %.
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.icosphere(subdivisions=5)
    assert len(mesh.vertices) == 10242
    assert mesh.edges_unique_length.mean() == pytest.approx(mesh_edge_over_r(10242), rel=0.1)


def test_fvk_d_over_r_round_trip():
    fvk = np.geomspace(800, 5e5, 7)
    nu = np.array([-0.8, -0.5, 0, 0.3, 0.5, 0.1, -0.2])
    d = d_over_r_from_fvk(fvk, nu)
    assert np.allclose(fvk_from_d_over_r(d, nu), fvk)
    # Paper example: gamma = 9.33e3, nu = 0.5 -> d/R = 0.031
    assert float(d_over_r_from_fvk(9.33e3, 0.5)) == pytest.approx(0.031, abs=5e-4)
    assert RunSpec(9.33e3, 0.5, 0, 10242).d_over_r == pytest.approx(math.sqrt(9 / 9.33e3))


@pytest.mark.parametrize("kwargs", [dict(poisson=(0.7,)), dict(fvk_min=0), dict(seeds=0), dict(dv_max=1.2),
                                    dict(fvk_min=10, fvk_max=1)])
def test_bad_grid_is_an_input_error(kwargs):
    with pytest.raises(InputError):
        GridSpec(**kwargs)


def test_mesh_for_very_thin_shell():
    assert mesh_for(5e5, 0.5) == 40962
    with pytest.raises(InputError):
        mesh_for(1e12, 0.0)
