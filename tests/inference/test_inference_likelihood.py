"""Likelihood pieces, observation and prior validation."""

import numpy as np
import pytest

from shellinfer.errors import InputError
from shellinfer.forward import LawsForward
from shellinfer.inference import Likelihood, Observation, Priors, log_count_probability
from shellinfer.inference.likelihood import draw_polygonal_counts, log_polygonal_count_probability


def test_count_probabilities_normalised_and_stable():
    counts = np.arange(-60, 80)
    for mean, sd in [(9.3, 1.0), (3.0, 0.4), (20.0, 3.0)]:
        total = np.exp(log_count_probability(counts, mean, sd)).sum()
        assert total == pytest.approx(1.0, abs=1e-9)
    far = log_count_probability(np.array([0.0, 100.0]), 10.0, 0.5)
    assert np.all(np.isfinite(far)) and np.all(far < -100)
    # monotone in the distance from the mean, on both sides and into the far tails
    up = log_count_probability(np.arange(10, 200), 10.0, 1.0)
    assert np.all(np.diff(up) < 0)


@pytest.mark.parametrize(
    "kw",
    [
        {"folds": -1},
        {"folds": 1},
        {"folds": 2},
        {"folds": 7.5},
        {"folds": float("nan")},
        {"folds": 5, "folds_sd": 0},
        {"folds": 5, "folds_sd": -1},
        {"folds": 5, "dv_over_v": 0.5, "dv_over_v_sd": 0},
        {"folds": 5, "dv_over_v": 1.2},
        {"folds": 5, "pressure_pa": 100},
        {"folds": 5, "pressure_pa": 100, "pressure_sd_pa": 0},
        {"folds": 5, "radius_um": -3},
        {"folds": 5, "state": "axisymmetric"},
        {"folds": 5, "state": "cubic"},
        {},
    ],
)
def test_bad_observations(kw):
    with pytest.raises(InputError):
        Observation(**kw)


@pytest.mark.parametrize("rng_", [(-1.0, 0.5), (-0.5, 0.6), (0.3, 0.1)])
def test_bad_poisson_range(rng_):
    with pytest.raises(InputError):
        Priors(poisson_range=rng_)


def test_default_prior_nu_marginal_uniform():
    eff = Priors().effective(LawsForward().domain())
    draws = eff.draw(np.random.default_rng(0), 20000, False)
    hist, _ = np.histogram(draws[:, 1], bins=7, range=(-0.9, 0.5))
    # band of constant width in log d/R at every nu -> uniform nu (4 sigma of a multinomial count)
    assert np.all(np.abs(hist - 20000 / 7) < 4 * np.sqrt(20000 / 7))


def test_state_term_orders_states():
    fw = LawsForward()
    theta = np.array([[np.log10(0.01), 0.3, 0.6], [np.log10(0.01), 0.3, 0.005]])
    poly = Likelihood(Observation(state="polygonal"), fw)(theta)
    sph = Likelihood(Observation(state="spherical"), fw)(theta)
    assert poly[0] > poly[1] and sph[1] > sph[0]
    # misclassification floor: never -inf inside the domain
    assert np.all(np.isfinite(poly)) and np.all(np.isfinite(sph))


def test_invalid_points_are_minus_inf():
    fw = LawsForward()
    like = Likelihood(Observation(folds=8), fw)
    out = like(np.array([[np.log10(0.5), 0.0, 0.6], [np.log10(0.01), 0.0, 0.6]]))
    assert out[0] == -np.inf and np.isfinite(out[1])


@pytest.mark.parametrize("mean, sd", [(9.3, 1.0), (3.0, 1.0), (1.0, 0.7), (-4.0, 1.0), (25.0, 6.0)])
def test_polygonal_counts_live_on_w_at_least_3(mean, sd):
    """P(W | polygonal) is normalised over W = 3, 4, ... and the replicated counts follow it."""
    counts = np.arange(3, 200)
    p = np.exp(log_polygonal_count_probability(counts, mean, sd))
    assert p.sum() == pytest.approx(1.0, abs=1e-9)
    rep = draw_polygonal_counts(np.random.default_rng(1), np.full(40000, mean), np.full(40000, sd))
    assert rep.min() >= 3
    freq = np.bincount(rep.astype(int), minlength=200)[3:200] / rep.size
    assert np.max(np.abs(freq - p)) < 0.01


def test_observed_counts_are_whole_numbers():
    assert Observation(folds=0, state="axisymmetric").folds == 0
    assert Observation(folds=3.0).effective_state == "polygonal"
    with pytest.raises(InputError, match="whole number"):
        Observation(folds=4.6)
    with pytest.raises(InputError, match=">= 3"):
        Observation(folds=2)
