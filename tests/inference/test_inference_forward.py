"""The published-laws forward model reproduces the paper's laws and example points (Quilliet 2012,
eqs. (7)-(12), secs. 3-5)."""

import numpy as np
import pytest

from shellinfer.errors import InputError, TableError
from shellinfer.forward import (
    ForwardModel,
    LawsForward,
    buckle1_volume,
    buckle2_volume,
    d_over_r_from,
    folds_deflated,
    make_forward,
    pressure_prebuckling_over_landau,
)

LAWS = LawsForward()


def test_protocol_and_default():
    assert isinstance(LAWS, ForwardModel)
    assert make_forward().name == "resolved"  # the refined model's W (issue 23), not the paper's law
    assert "Eur. Phys. J. E 35, 48 (2012)" in LAWS.describe()


def test_paper_example_points():
    # gamma = 9.33e3, nu = 0.5 -> d/R = 0.031 buckles at dV/V ~ 0.03 (Quilliet 2012, fig. 5)
    x = d_over_r_from(9.33e3, 0.5)
    assert x == pytest.approx(0.031, rel=0.01)
    assert buckle1_volume(x, 0.5) == pytest.approx(0.031, rel=0.05)
    # gamma = 4666, nu = -0.8 (d/R = 0.0304): spherical well below 0.16, buckled above 0.17
    x = d_over_r_from(4666, -0.8)
    p = LAWS.predict(x, -0.8, np.array([0.12, 0.20]))
    assert p.p_spherical[0] > 0.9 and p.p_spherical[1] < 0.1
    # gamma = 6.06e4, nu = 0.5 (d/R = 0.0122): W of order 8-9 when deeply deflated
    assert 8.0 <= folds_deflated(d_over_r_from(6.06e4, 0.5)) <= 9.0


def test_second_buckling_threshold_gamma_4170():
    # 8470 gamma^-1.085 = 1 at gamma = 4170: (dV/V)_2 = 571 ((d/R)/sqrt(1-nu^2))^2.17 reaches 1 there
    for nu in (-0.5, 0.0, 0.5):
        assert buckle2_volume(d_over_r_from(4170, nu), nu) == pytest.approx(1.0, rel=0.01)
    # well below gamma_c no polygonal state, well above it polygonal when deeply deflated
    p = LAWS.predict(d_over_r_from(np.array([1500.0, 5e4]), 0.3), 0.3, 0.7)
    assert p.p_polygonal[0] < 1e-3 and p.p_polygonal[1] > 0.99


def test_hutchinson_continuity():
    # the linear pre-buckling pressure reaches 2/sqrt(3(1-nu^2)) DeltaP_Landau at the buckling volume
    for nu in (-0.8, 0.0, 0.5):
        x = 0.02
        v1 = buckle1_volume(x, nu)
        assert pressure_prebuckling_over_landau(x, nu, v1) == pytest.approx(2 / np.sqrt(3 * (1 - nu**2)), rel=1e-12)


def test_post_buckling_master_curve():
    x, nu = 0.03, 0.3
    p = LAWS.predict(x, nu, 0.6)
    assert p.pressure_over_landau == pytest.approx(0.75 * x**0.5 * (1 - nu**2) ** -0.773, rel=1e-6)
    assert p.pressure_rel_sd == pytest.approx(LAWS.plateau_rel_sd, rel=1e-3)
    # thinner than 0.014: the law only gives the minimum -> wider stated sd
    assert LAWS.predict(0.008, nu, 0.6).pressure_rel_sd == pytest.approx(LAWS.thin_rel_sd, rel=1e-3)


def test_vectorised_probabilities_and_validity():
    rng = np.random.default_rng(3)
    x = 10 ** rng.uniform(-3, -0.5, 500)
    nu = rng.uniform(-0.99, 0.6, 500)
    v = rng.uniform(-0.1, 1.0, 500)
    p = LAWS.predict(x, nu, v)
    assert p.folds_mean.shape == (500,)
    total = p.p_spherical + p.p_axisymmetric + p.p_polygonal
    assert np.allclose(total, 1.0)
    fvk = 12 * (1 - nu**2) / x**2
    expect = (fvk >= 800) & (fvk <= 4.7e5) & (nu >= -0.95) & (nu <= 0.5) & (v >= 0) & (v <= 0.9)
    assert np.array_equal(p.valid, expect)
    assert np.all(np.isfinite(p.pressure_over_landau)) and np.all(p.folds_sd >= 1.0)


def test_folds_scatter_widened_outside_fitted_range():
    p = LAWS.predict(0.01, 0.3, np.array([0.6, 0.3, 0.85]))
    assert p.folds_sd[0] == pytest.approx(1.0)
    assert p.folds_sd[1] > 2.0 and p.folds_sd[2] > 1.0


def test_unknown_and_missing_tables():
    with pytest.raises(InputError):
        make_forward("spline")
    try:
        from shellinfer.tables import load_table

        load_table()
    except Exception:
        with pytest.raises(TableError):
            make_forward("tables")
    else:  # a table has shipped
        assert make_forward("tables").name == "tables"


def test_tables_forward_adapter_with_a_table_double():
    """TablesForward turns a Table's interpolate() dict into a ForwardPrediction (double built from the laws)."""
    from shellinfer.forward import TablesForward

    class LawTable:
        version = "double/1"
        coverage = {"fvk_min": 1e3, "fvk_max": 1e5, "poisson": [-0.5, 0.0, 0.5], "dv_over_v_max": 0.8}

        def interpolate(self, d_over_r, poisson, dv_over_v):
            p = LAWS.predict(d_over_r, poisson, dv_over_v)
            inside = p.valid & (12 * (1 - np.asarray(poisson) ** 2) / np.asarray(d_over_r) ** 2 <= 1e5)
            nan = np.where(inside, 1.0, np.nan)
            return {
                "folds_mean": np.where(p.p_polygonal > 0, p.folds_mean, np.nan) * nan,
                "folds_sd": 0.2 * nan,
                "pressure_over_landau": p.pressure_over_landau * nan,
                "p_spherical": 0.9 * p.p_spherical * nan,
                "p_axisymmetric": 0.9 * p.p_axisymmetric * nan,
                "p_polygonal": 0.9 * p.p_polygonal * nan,
                "p_multi": 0.1 * nan,
                "rim_angle_rad": nan,
                "in_range": inside,
            }

    fw = TablesForward(LawTable())
    assert isinstance(fw, ForwardModel)
    assert fw.domain().poisson_min == -0.5 and fw.domain().fvk_max == 1e5
    p = fw.predict(np.array([0.012, 0.002]), 0.3, 0.6)
    assert p.valid.tolist() == [True, False]
    assert p.p_spherical[0] + p.p_axisymmetric[0] + p.p_polygonal[0] == pytest.approx(1.0)
    assert p.folds_sd[0] == 0.5  # floored
    assert np.isfinite(p.folds_mean).all()


def test_resolved_forward_w_is_the_same_at_every_thickness():
    """'resolved' (laws.RESOLVED_FOLDS: W 4 on refined meshes at gamma 1.49e4, 6.06e4 and 2e5): W's mean and
    sd do not depend on (d/R, nu, DeltaV/V), so W carries no thickness information (not even through the
    sampled DeltaV/V: no window to widen the scatter outside); buckling and pressure are the laws'."""
    from shellinfer.forward import RESOLVED_FOLDS_MEAN, ResolvedForward

    model = make_forward("resolved")
    assert isinstance(model, ResolvedForward) and isinstance(model, ForwardModel) and model.name == "resolved"
    x = np.geomspace(0.006, 0.05, 9)[:, None, None]
    nu = np.array([-0.5, 0.0, 0.3, 0.5])[None, :, None]
    dv = np.array([0.1, 0.3, 0.6, 0.85])[None, None, :]
    p, laws = model.predict(x, nu, dv), LAWS.predict(x, nu, dv)
    assert p.valid.all() and RESOLVED_FOLDS_MEAN == 4.0
    assert np.all(p.folds_mean == RESOLVED_FOLDS_MEAN) and np.all(p.folds_sd == model.folds_scatter)
    assert np.ptp(laws.folds_mean) > 5 and np.ptp(laws.folds_sd) > 1  # the law's W and scatter do move
    for name in ("p_spherical", "p_axisymmetric", "p_polygonal", "pressure_over_landau", "pressure_rel_sd", "valid"):
        np.testing.assert_array_equal(getattr(p, name), getattr(laws, name))
    assert model.folds_window is None and LAWS.folds_window == LAWS.folds_range
    assert "carries no information on d/R" in model.describe()
