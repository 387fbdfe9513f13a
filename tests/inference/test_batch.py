"""Joint inversion of a batch of capsules (shellinfer.inference.batch).

Batches are drawn from the 'laws' forward model itself (simulate_batch: R_i log-uniform in 5-50 um,
true dV/V_i in the W law's window 0.53-0.76, W_i by the model's own scatter, rounded, >= 3). Short
seeded chains; each test < ~30 s on a loaded 2-core machine.
"""

import json

import numpy as np
import pytest

from shellinfer.errors import InputError
from shellinfer.forward import LawsForward
from shellinfer.inference import Observation, Problem, SamplerSettings, infer
from shellinfer.inference.batch import (
    BatchModel,
    BatchProblem,
    capsule_log_likelihoods,
    infer_batch,
    prepare,
    prior_draws,
    simulate_batch,
)

FORWARD = LawsForward()
FAST = SamplerSettings(nwalkers=16, min_steps=500, max_steps=500, chunk=500, prior_draws=1000)
CAPSULE = SamplerSettings(nwalkers=16, min_steps=200, max_steps=200, chunk=200, prior_draws=500)
TRUE_D, TRUE_NU = 0.4, 0.2


def interval(post, q=(0.05, 0.95)):
    return np.quantile(post.samples["thickness_um"], q)


def test_joint_interval_covers_truth_and_shrinks_with_more_capsules():
    obs = simulate_batch(np.random.default_rng(11), FORWARD, TRUE_D, TRUE_NU, 12)
    singles = [infer(Problem(o, FORWARD), seed=k, settings=CAPSULE) for k, o in enumerate(obs)]
    widths = {}
    for n in (1, 4, 12):
        post = infer_batch(obs[:n], FORWARD, seed=n, settings=FAST, capsule_posteriors=singles[:n])
        lo, hi = interval(post)
        assert lo <= TRUE_D <= hi, f"{n} capsules: 90 % interval [{lo:.3f}, {hi:.3f}] misses d = {TRUE_D}"
        widths[n] = np.log(hi / lo)
    assert widths[12] < widths[4] < widths[1], widths
    # sqrt(N) scaling would give 0.29; the single capsule's interval is also cut by the prior.
    assert widths[12] < 0.5 * widths[1], widths
    assert post.consistent, post.verdict


def test_two_different_thicknesses_are_flagged_inconsistent():
    rng = np.random.default_rng(5)
    thin = simulate_batch(rng, FORWARD, 0.3, TRUE_NU, 5, radius_range_um=(12.0, 50.0))
    thick = simulate_batch(rng, FORWARD, 1.2, TRUE_NU, 5, radius_range_um=(12.0, 50.0))
    post = infer_batch(thin + thick, FORWARD, seed=2, settings=FAST, capsule_settings=CAPSULE)
    c = post.consistency
    assert not post.consistent
    assert c["spread_requested"] and c["p_value"] < 1e-4, c
    assert c["outliers"], c
    assert post.verdict.startswith("NOT consistent")
    assert any("NOT consistent" in f for f in post.flags)
    # The per-capsule table keeps the two groups apart: every thin capsule's own d below every thick one's.
    med = post.capsule_table()["d_median_um"].to_numpy()
    assert med[:5].max() < med[5:].min(), med


def test_population_spread_is_reported_and_detected():
    rng = np.random.default_rng(8)
    obs = simulate_batch(rng, FORWARD, 0.3, TRUE_NU, 3, radius_range_um=(12.0, 50.0))
    obs += simulate_batch(rng, FORWARD, 1.2, TRUE_NU, 3, radius_range_um=(12.0, 50.0))
    settings = SamplerSettings(nwalkers=16, min_steps=400, max_steps=400, chunk=400, prior_draws=1000)
    post = infer_batch(obs, FORWARD, seed=4, settings=settings, capsule_settings=CAPSULE, population_spread=True)
    sigma = post.samples["sigma_ln_thickness"]
    # ln(1.2 / 0.3) = 1.39 between the groups: a spread sd near 0.7.
    assert np.quantile(sigma, 0.05) > 0.3, np.quantile(sigma, [0.05, 0.5, 0.95])
    assert post.consistency["spread_requested"]
    assert post.consistency["spread_bayes_factor_01"] < 0.1
    doc = post.to_json_dict()
    assert doc["parameters"]["sigma_ln_thickness"]["identified"]
    assert post.problem.names[-1] == "sigma_ln_thickness"


def test_capsule_without_radius_is_rejected_with_one_message():
    obs = (Observation(folds=8, dv_over_v=0.6, radius_um=20.0), Observation(folds=6, dv_over_v=0.6), Observation(folds=5))
    with pytest.raises(InputError, match=r"capsule\(s\) 1, 2 have no radius"):
        infer_batch(obs, FORWARD)


def test_one_capsule_batch_agrees_with_single_capsule_emcee():
    """The numeric marginalisation of dV/V against emcee sampling it: same d/R posterior."""
    obs = Observation(folds=8, dv_over_v=0.62, dv_over_v_sd=0.03, radius_um=20.0)
    long = SamplerSettings(nwalkers=32, min_steps=1500, max_steps=1500, chunk=1500, prior_draws=1000)
    single = infer(Problem(obs, FORWARD), seed=1, settings=long)
    batch = infer_batch([obs], FORWARD, seed=2, settings=long, capsule_posteriors=[single])
    a = np.log10(np.quantile(single.samples["d_over_r"], [0.05, 0.5, 0.95]))
    b = np.log10(np.quantile(batch.samples["thickness_um"] / obs.radius_um, [0.05, 0.5, 0.95]))
    # Tolerance: 0.015 decades (3.5 %) on the median, 0.03 on the 90 % bounds (Monte Carlo error of
    # two chains of ~2000 independent draws each is ~0.005 decades on the median).
    assert abs(a[1] - b[1]) < 0.015, (a, b)
    assert np.all(np.abs(a - b) < 0.03), (a, b)
    nu_a, nu_b = np.median(single.samples["poisson"]), np.median(batch.samples["poisson"])
    assert abs(nu_a - nu_b) < 0.1, (nu_a, nu_b)
    assert batch.verdict.startswith("one capsule")


def test_quadratures_converge():
    """Default nodes against 4x finer rules, where the log likelihood matters (within 15 of its max)."""
    obs = (
        Observation(folds=8, dv_over_v=0.62, dv_over_v_sd=0.03, radius_um=20.0, radius_sd_um=1.0),
        Observation(folds=4, dv_over_v=0.7, radius_um=10.0, radius_sd_um=2.0),
        Observation(folds=6, radius_um=15.0, radius_sd_um=1.0),  # no dV/V: the whole prior range
    )
    for spread in (False, True):
        coarse = prepare(BatchProblem(obs, FORWARD, population_spread=spread))
        fine = prepare(BatchProblem(obs, FORWARD, population_spread=spread, model=BatchModel(dv_nodes=64, dv_nodes_unobserved=128, x_nodes=64)))
        theta = prior_draws(coarse, np.random.default_rng(0), 100)
        a, b = capsule_log_likelihoods(coarse, theta), capsule_log_likelihoods(fine, theta)
        assert np.array_equal(np.isfinite(a), np.isfinite(b))
        keep = np.isfinite(b) & (b > b.max(axis=1, keepdims=True) - 15)
        err = np.abs(a[keep] - b[keep])
        assert err.max() < 0.02, (spread, err.max())


def test_radius_sd_widens_the_interval():
    obs = simulate_batch(np.random.default_rng(3), FORWARD, TRUE_D, TRUE_NU, 3)
    blurred = [Observation(folds=o.folds, dv_over_v=o.dv_over_v, dv_over_v_sd=o.dv_over_v_sd, radius_um=o.radius_um, radius_sd_um=0.3 * o.radius_um) for o in obs]
    singles = [infer(Problem(o, FORWARD), seed=k, settings=CAPSULE) for k, o in enumerate(blurred)]
    short = SamplerSettings(nwalkers=16, min_steps=300, max_steps=300, chunk=300, prior_draws=500)
    sharp = infer_batch(obs, FORWARD, seed=1, settings=short, capsule_posteriors=[infer(Problem(o, FORWARD), seed=0, settings=CAPSULE) for o in obs])
    wide = infer_batch(blurred, FORWARD, seed=1, settings=short, capsule_posteriors=singles)
    w_sharp, w_wide = np.log(np.divide(*interval(sharp)[::-1])), np.log(np.divide(*interval(wide)[::-1]))
    assert w_wide > 1.15 * w_sharp, (w_sharp, w_wide)


def test_json_summary_and_reproducibility():
    obs = simulate_batch(np.random.default_rng(1), FORWARD, TRUE_D, TRUE_NU, 2)
    obs = (obs[0], Observation(folds=obs[1].folds, dv_over_v=obs[1].dv_over_v, radius_um=obs[1].radius_um, pressure_pa=50.0, pressure_sd_pa=5.0))
    tiny = SamplerSettings(nwalkers=16, min_steps=150, max_steps=150, chunk=150, prior_draws=500)
    small = SamplerSettings(nwalkers=16, min_steps=100, max_steps=100, chunk=100, prior_draws=300)
    a = infer_batch(obs, FORWARD, seed=9, settings=tiny, capsule_settings=small, labels=["a.png", "b.png"])
    b = infer_batch(obs, FORWARD, seed=9, settings=tiny, capsule_settings=small, labels=["a.png", "b.png"])
    assert np.array_equal(a.run.chain, b.run.chain)
    doc = json.loads(json.dumps(a.to_json_dict(), allow_nan=False))
    assert set(doc) >= {"parameters", "capsules", "consistency", "diagnostics", "flags", "seed", "versions", "sampler", "priors", "model"}
    assert doc["seed"] == 9 and doc["n_capsules"] == 2
    d = doc["parameters"]["thickness_um"]
    assert set(d) == {"median", "q05", "q16", "q84", "q95", "identified", "unit"} and d["unit"] == "um"
    assert d["q05"] <= d["q16"] <= d["median"] <= d["q84"] <= d["q95"]
    assert "young_pa" in a.samples and a.problem.names == ("log10_thickness_um", "poisson", "log10_young_pa")
    assert [c["label"] for c in doc["capsules"]] == ["a.png", "b.png"]
    assert set(a.summary()["quantity"]) == {"thickness_um", "poisson", "young_pa"}
    assert len(a.capsule_table()) == 2
    with pytest.raises(InputError, match="another observation"):
        infer_batch(obs, FORWARD, settings=tiny, capsule_posteriors=b.capsule_posteriors[::-1])
