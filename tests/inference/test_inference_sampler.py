"""Sampler and Posterior: reproducibility, identification honesty, flags, resume, summary schema."""

import json

import numpy as np
import pytest

from shellinfer.forward import LawsForward
from shellinfer.inference import Observation, Problem, SamplerSettings, infer

FAST = SamplerSettings(nwalkers=16, min_steps=600, max_steps=1500, chunk=300, prior_draws=2000)


@pytest.fixture(scope="module")
def folds_only():
    obs = Observation(folds=9, dv_over_v=0.6, dv_over_v_sd=0.03, radius_um=40.0, radius_sd_um=2.0)
    return infer(Problem(obs, LawsForward()), seed=11, settings=FAST)


def test_same_seed_same_chain(folds_only):
    again = infer(folds_only.problem, seed=11, settings=FAST)
    assert np.array_equal(again.run.chain, folds_only.run.chain)
    other = infer(folds_only.problem, seed=12, settings=FAST)
    assert not np.array_equal(other.run.chain, folds_only.run.chain)


def test_without_pressure_young_not_identified(folds_only):
    doc = folds_only.to_json_dict()
    young = doc["parameters"]["young_pa"]
    assert young["identified"] is False and "median" not in young
    assert doc["parameters"]["poisson"]["identified"] is False  # W does not depend on nu
    assert doc["parameters"]["d_over_r"]["identified"] is True
    d = doc["parameters"]["d_over_r"]
    assert d["q05"] < d["q16"] < d["median"] < d["q84"] < d["q95"]
    # W = 0.940 (d/R)^-1/2 -> d/R ~ (0.94/9)^2 = 0.0109
    assert d["q16"] < 0.0109 < d["q84"]
    t = doc["parameters"]["thickness_um"]
    assert t["median"] == pytest.approx(40.0 * d["median"], rel=0.1)
    assert set(doc["diagnostics"]) >= {"autocorr_time", "acceptance", "converged"}
    assert doc["forward_model"]["name"] == "laws"
    json.dumps(doc, allow_nan=False)
    assert doc["checks"]["folds_predictive"]["p_value"] > 0.1
    assert 0.9 < doc["checks"]["poisson_information"]["sd_ratio"] < 1.1


def test_pressure_identifies_young():
    # truth: d/R = 0.0109, nu = 0.3, Y = 1 MPa; post-buckling plateau pressure from the law
    x, nu, young = 0.0109, 0.3, 1.0e6
    pol = LawsForward().predict(x, nu, 0.6).pressure_over_landau
    p = float(pol * young * x**2)
    obs = Observation(folds=9, dv_over_v=0.6, dv_over_v_sd=0.03, pressure_pa=p, pressure_sd_pa=0.05 * p)
    post = infer(Problem(obs, LawsForward()), seed=5, settings=FAST)
    y = post.to_json_dict()["parameters"]["young_pa"]
    assert y["identified"] is True
    assert y["q05"] < young < y["q95"]


def test_inconsistent_fold_count_is_flagged():
    post = infer(Problem(Observation(folds=45, dv_over_v=0.6, dv_over_v_sd=0.03), LawsForward()), seed=2, settings=FAST)
    assert any("inconsistent" in f for f in post.flags)
    assert post.checks["consistent"] is False


def test_state_only_axisymmetric():
    post = infer(Problem(Observation(state="axisymmetric", dv_over_v=0.3, dv_over_v_sd=0.03), LawsForward()), seed=3, settings=FAST)
    x = post.samples["d_over_r"]
    # axisymmetric at dV/V = 0.3 needs (dV/V)_2 > 0.3 -> thick-ish shells: d/R >~ 0.03 sqrt(1-nu^2)
    assert np.quantile(x, 0.05) > 0.015
    assert post.folds_replicated is None


def test_resume_continues_the_chain(folds_only, tmp_path):
    from shellinfer.inference import load_chain

    path = tmp_path / "chain.npz"
    folds_only.save_chain(path)
    prev = load_chain(path, folds_only.problem)
    more = SamplerSettings(nwalkers=16, min_steps=600, max_steps=len(prev.chain) + 300, chunk=300, prior_draws=2000, tau_factor=1e6)
    post = infer(folds_only.problem, seed=1, settings=more, previous=prev)
    assert len(post.run.chain) == len(prev.chain) + 300
    assert np.array_equal(post.run.chain[: len(prev.chain)], prev.chain)


def test_short_chain_is_not_converged_and_says_so():
    s = SamplerSettings(nwalkers=16, min_steps=50, max_steps=100, chunk=50, prior_draws=500)
    post = infer(Problem(Observation(folds=9), LawsForward()), seed=0, settings=s)
    assert post.diagnostics.converged is False
    assert any("not converged" in f for f in post.flags)
