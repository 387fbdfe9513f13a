"""Calibration: data simulated from the forward model with known truth drawn from the prior are
inverted; the 90 % intervals must contain the truth about 90 % of the time.

The simulation uses exactly the likelihood's generative model (state with misclassification rate,
W = round(N(W_model, sd_model)) given W >= 3, dV/V ~ N(true, 0.03)). Default test: 36 seeded inversions with
short chains, tolerance: at least 28/36 per parameter (P < 1 % for a calibrated method) and not all
intervals covering in both parameters (overly wide intervals); slow study: 200 inversions.
"""

import numpy as np
import pytest

from shellinfer.forward import LawsForward
from shellinfer.inference.likelihood import draw_polygonal_counts
from shellinfer.inference import LikelihoodSettings, Observation, Priors, Problem, SamplerSettings, infer

DV_SD = 0.03


def simulate(rng, forward, eff, with_pressure=False):
    """One synthetic capsule: (truth theta, Observation)."""
    eps = LikelihoodSettings().state_error
    while True:
        theta = eff.draw(rng, 1, with_pressure)[0]
        x, nu, dv = 10 ** theta[0], theta[1], theta[2]
        p = forward.predict(x, nu, dv)
        probs = (1 - eps) * np.array([p.p_spherical, p.p_axisymmetric, p.p_polygonal]).ravel() + eps / 3
        state = ("spherical", "axisymmetric", "polygonal")[rng.choice(3, p=probs / probs.sum())]
        dv_obs = rng.normal(dv, DV_SD)
        folds = None
        if state == "polygonal":
            folds = float(draw_polygonal_counts(rng, float(p.folds_mean), float(p.folds_sd)))
        if not (0 <= dv_obs < 1):
            continue  # condition on data an image could give; posterior coverage holds for any data
        kw = {}
        if with_pressure:
            young = 10 ** theta[3]
            mean = float(p.pressure_over_landau) * young * x**2
            sd = 0.1 * mean
            rel = np.sqrt(float(p.pressure_rel_sd) ** 2 + LikelihoodSettings().pressure_model_rel_sd**2)
            pres = rng.normal(mean, np.sqrt(sd**2 + (mean * rel) ** 2))
            if pres <= 0:
                continue
            kw = {"pressure_pa": pres, "pressure_sd_pa": sd}
        return theta, Observation(folds=folds, dv_over_v=dv_obs, dv_over_v_sd=DV_SD, state=state, **kw)


def coverage_study(n, seed, settings, with_pressure=False):
    forward = LawsForward()
    eff = Priors().effective(forward.domain())
    rng = np.random.default_rng(seed)
    hits = []
    for k in range(n):
        theta, obs = simulate(rng, forward, eff, with_pressure and k % 2 == 0)
        post = infer(Problem(obs, forward), seed=seed * 1000 + k, settings=settings)
        s = post.samples
        vals = [np.log10(s["d_over_r"]), s["poisson"]] + ([np.log10(s["young_pa"])] if len(theta) == 4 else [])
        row = [np.quantile(v, 0.05) <= t <= np.quantile(v, 0.95) for v, t in zip(vals, theta[[0, 1, 3][: len(vals)]])]
        hits.append(row[:2])
    return np.array(hits)


def test_calibration_90_percent_intervals():
    settings = SamplerSettings(nwalkers=16, min_steps=600, max_steps=600, chunk=600, prior_draws=1000)
    hits = coverage_study(36, seed=7, settings=settings)
    per_param = hits.sum(axis=0)
    assert np.all(per_param >= 28), f"coverage {per_param} / 36"
    assert hits.sum() < 72, "every interval covered: intervals too wide"


@pytest.mark.slow
def test_calibration_large_study():
    settings = SamplerSettings(nwalkers=24, min_steps=1000, max_steps=3000, chunk=500, prior_draws=2000)
    hits = coverage_study(200, seed=99, settings=settings, with_pressure=True)
    cov = hits.mean(axis=0)
    # 200 trials: binomial sd 0.021 -> +-3 sd
    assert np.all(np.abs(cov - 0.9) < 0.064), f"coverage {cov}"
