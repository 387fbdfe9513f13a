"""Joint inversion of a batch of capsules that share one wall: thickness d (um), nu and Y3D.

Capsules from one synthesis have the same wall thickness d and material (nu, Y3D), while each
capsule i has its own radius R_i and volume change DeltaV/V_i. Its relative thickness is d/R_i, and
its fold count follows W_i ~ 0.940 (d/R_i)^-1/2 (Quilliet 2012, sec. 4.2, fig. 9 and eq. (12)), so
N capsules of different radii constrain d about sqrt(N) times better than one.

Model (docs/batch.md). Sampled: theta = (log10 d/um, nu[, log10 Y3D/Pa][, sigma]). Capsule i's
likelihood is its single-capsule likelihood (``Likelihood``: state, W, DeltaV/V, pressure) with its
latents integrated out numerically, so that emcee samples 2-4 dimensions whatever the batch size:

    L_i(theta) = int int L(d/R_i = e^y, nu, v, Y | data_i) N(y; ln d - ln R_i, tau_i^2) p(v) dy dv,
    tau_i^2 = sigma^2 + (sd_R_i / R_i)^2,

- v = the true DeltaV/V_i, uniform prior p(v) as for one capsule, integrated by Gauss-Legendre on
  the observed value +- 4 sd, clipped to the prior range (the whole range when DeltaV/V is unknown);
- y = ln(d_i / R_i): R_i is log-normal around the measured radius (log-sd sd_R/R), and with
  ``population_spread`` each capsule's own ln d_i ~ N(ln d, sigma^2), sigma half-normal. Both are
  one Gaussian in y, integrated by adaptive Gauss-Legendre quadrature over the product of that
  Gaussian with a Gaussian fit of the capsule's own likelihood in y (fitted once from the data),
  cut to the forward model's d/R range.
  Without a radius sd and without a spread, tau_i = 0 and d/R_i = d/R_i exactly (one node).

The quadrature nodes depend on the data only (and smoothly on theta), so the marginal likelihood is a
smooth function of theta and the sampler sees no grid noise.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field, replace
from types import SimpleNamespace

import numpy as np
import pandas as pd
from scipy.special import erf, logsumexp, ndtr, ndtri
from scipy.stats import chi2 as chi2_dist

from ..errors import InputError
from ..forward import ForwardModel, ForwardPrediction
from .likelihood import Likelihood, LikelihoodSettings, draw_polygonal_counts, log_polygonal_count_probability
from .observation import Observation
from .posterior import IDENTIFIED_KL, QUANTILES, Diagnostics, Posterior, _diagnostics, _versions, infer, kl_from_samples
from .priors import EffectivePriors, Priors
from .sampler import ChainRun, Problem, SamplerSettings, autocorr_time

log = logging.getLogger(__name__)

LN10 = math.log(10.0)
LOG_2PI = math.log(2.0 * math.pi)
#: Family-wise level of the consistency test (per capsule: ALPHA / N, Bonferroni).
ALPHA = 0.01
#: A capsule whose observed state has a mean predictive probability below this is an outlier.
STATE_PROBABILITY_MIN = 0.05
#: Savage-Dickey interval: sigma < SPREAD_NULL_SIGMA counts as "one common d" (a 5 % spread in d).
SPREAD_NULL_SIGMA = 0.05
#: Bayes factor BF01 (one d against a spread) below which the data ask for a population spread.
SPREAD_BAYES_FACTOR = 0.1
#: Half-width of the DeltaV/V quadrature window, in sd of the observed value.
DV_HALF_WIDTH_SD = 4.0
#: Grid placing the y nodes: points in log d/R, values of nu.
PROFILE_POINTS = 96
PROFILE_POISSON = 5
#: Half-width of the y quadrature window, in sd of its proposal.
Y_HALF_WIDTH_SD = 6.0
#: Smallest tau_i used by the adaptive quadrature (sigma -> 0 with an exact radius).
TAU_FLOOR = 1e-6
#: Posterior draws used by the per-capsule predictive checks.
PREDICTIVE_DRAWS = 2000
#: Prior candidates for the walker start; forward-model points evaluated at once (bounds memory).
INITIAL_CANDIDATES = 1024
EVAL_POINTS = 200_000
#: Fraction of the posterior in the outer 5 % of the d range that counts as "piled at the edge".
EDGE_FRACTION = 0.2

UNITS = {"thickness_um": "um", "poisson": "1", "young_pa": "Pa", "sigma_ln_thickness": "1"}
LABELS = {"thickness_um": "thickness d", "poisson": "nu", "young_pa": "Y3D", "sigma_ln_thickness": "sigma (sd of ln d)"}
NO_YOUNG = "no capsule has a pressure: at imposed volume Y3D does not change the shape"


@dataclass(frozen=True)
class BatchModel:
    """Knobs of the batch model.

    spread_prior_scale, spread_max: half-normal prior of sigma (sd of ln d_i, i.e. the relative
    spread of d), truncated at spread_max; used with ``population_spread``.
    dv_nodes: Gauss-Legendre nodes in DeltaV/V_true (observed +- 4 sd); dv_nodes_unobserved: nodes
    over the whole prior range when a capsule has no DeltaV/V. x_nodes: Gauss-Legendre nodes in
    ln(d/R_i) when a radius sd or a spread is present. d_range_um: log-uniform prior range of d
    (None: where every capsule's d/R_i lies in the forward model's range, see :func:`thickness_range_um`).
    """

    spread_prior_scale: float = 0.5
    spread_max: float = 2.0
    dv_nodes: int = 16
    dv_nodes_unobserved: int = 48
    x_nodes: int = 16
    d_range_um: tuple | None = None

    def __post_init__(self):
        if not (0 < self.spread_prior_scale and 0 < self.spread_max):
            raise InputError("the spread prior's scale and maximum must be positive")
        if min(self.dv_nodes, self.dv_nodes_unobserved, self.x_nodes) < 2:
            raise InputError("the quadratures need at least 2 nodes each")
        if self.d_range_um is not None and not (0 < self.d_range_um[0] < self.d_range_um[1]):
            raise InputError(f"thickness range must satisfy 0 < A < B um, got {list(self.d_range_um)}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class BatchProblem:
    """Everything that defines the joint posterior."""

    observations: tuple
    forward: ForwardModel
    priors: Priors = Priors()
    likelihood_settings: LikelihoodSettings = LikelihoodSettings()
    model: BatchModel = BatchModel()
    population_spread: bool = False

    def __post_init__(self):
        if not self.observations:
            raise InputError("a batch needs at least one capsule")
        bad = [i for i, o in enumerate(self.observations) if not isinstance(o, Observation)]
        if bad:
            raise InputError(f"batch entries {bad} are not Observations")
        missing = [i for i, o in enumerate(self.observations) if o.radius_um is None]
        if missing:
            raise InputError(
                f"capsule(s) {', '.join(map(str, missing))} have no radius: a joint thickness d needs each "
                "capsule's radius R (radius_um, --radius-um or measured from the image)"
            )

    @property
    def with_young(self) -> bool:
        return any(o.has_pressure for o in self.observations)

    @property
    def names(self) -> tuple:
        names = ("log10_thickness_um", "poisson") + (("log10_young_pa",) if self.with_young else ())
        return names + (("sigma_ln_thickness",) if self.population_spread else ())


# ---- the quadratures, fixed by the data ------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Quadrature:
    """Per-capsule nodes (rows: capsules). dv, dv_log_weight: DeltaV/V nodes and log weights, the
    uniform prior density included (padding nodes have weight 0); profile_mean, profile_sd: Gaussian
    fit of the capsule's own likelihood in y = ln(d/R_i), used only to place the y nodes;
    gl_t, gl_log_weight: Gauss-Legendre nodes on [-1, 1] and log(h / 2) for the y integral (one
    node: no y integral)."""

    log_radius: np.ndarray
    log_radius_sd: np.ndarray
    dv: np.ndarray
    dv_log_weight: np.ndarray
    profile_mean: np.ndarray
    profile_sd: np.ndarray
    gl_t: np.ndarray
    gl_log_weight: np.ndarray


@dataclass(frozen=True, eq=False)
class PreparedBatch:
    problem: BatchProblem
    eff: EffectivePriors
    box: np.ndarray  # (ndim, 2) bounds of the sampled coordinates
    quad: Quadrature
    likelihoods: tuple


def thickness_range_um(observations, eff: EffectivePriors, spread: bool) -> tuple:
    """Default prior range of d (um): every capsule's d/R_i inside the d/R range (one common d:
    the intersection over capsules), or any capsule's (with a spread: the union)."""
    radii = np.array([o.radius_um for o in observations])
    x_lo, x_hi = 10.0 ** np.array(eff.log10_d_over_r)
    if spread:
        return float(radii.min() * x_lo), float(radii.max() * x_hi)
    lo, hi = float(radii.max() * x_lo), float(radii.min() * x_hi)
    if lo >= hi:
        raise InputError(
            f"the capsules' radii ({radii.min():.3g} to {radii.max():.3g} um) span more than the forward model's "
            f"d/R range ({x_lo:.3g} to {x_hi:.3g}) allows for one thickness d; split the batch or use population_spread"
        )
    return lo, hi


def _d_range(problem: BatchProblem, eff: EffectivePriors) -> tuple:
    lo, hi = thickness_range_um(problem.observations, eff, problem.population_spread)
    user = problem.model.d_range_um
    if user is not None:
        lo, hi = max(lo, user[0]), min(hi, user[1])
        if lo >= hi:
            raise InputError(f"the thickness range {list(user)} um lies outside what the capsules' radii allow")
    return lo, hi


def _dv_quadrature(k: int, obs: Observation, eff: EffectivePriors, model: BatchModel):
    """Gauss-Legendre nodes of the true DeltaV/V and log weights times the prior density 1/(hi - lo)."""
    lo, hi = eff.dv_over_v
    if obs.dv_over_v is None:
        a, b, n = lo, hi, model.dv_nodes_unobserved
    else:
        half = DV_HALF_WIDTH_SD * obs.dv_sd_used
        a, b, n = max(lo, obs.dv_over_v - half), min(hi, obs.dv_over_v + half), model.dv_nodes
    if a >= b:
        raise InputError(f"capsule {k}: dV/V = {obs.dv_over_v:g} lies outside the prior range [{lo:g}, {hi:g}]")
    t, h = np.polynomial.legendre.leggauss(n)
    return a + 0.5 * (b - a) * (t + 1.0), np.log(0.5 * (b - a) * h / (hi - lo))


def _profile(k, obs, forward, eff, settings, dv, dv_logw):
    """Mean and sd of y = ln(d/R) under the capsule's own likelihood (pressure left out, nu and the
    true DeltaV/V summed over): only where to put the y nodes, not part of the model."""
    like = Likelihood(replace(obs, pressure_pa=None, pressure_sd_pa=None), forward, settings)
    lx = np.linspace(*eff.log10_d_over_r, PROFILE_POINTS)
    nu = np.linspace(*eff.poisson, PROFILE_POISSON)
    g = np.stack(np.meshgrid(lx, nu, dv, indexing="ij"), axis=-1).reshape(-1, 3)
    ll = like(g).reshape(len(lx), len(nu), len(dv)) + dv_logw
    prof = logsumexp(ll, axis=(1, 2))
    if not np.any(np.isfinite(prof)):
        raise InputError(f"capsule {k}: its data cannot be produced by the forward model anywhere in its range")
    w = np.exp(prof - prof.max())
    y = lx * LN10
    mean = float(np.sum(w * y) / w.sum())
    sd = float(np.sqrt(np.sum(w * (y - mean) ** 2) / w.sum()))
    return mean, max(sd, 2.0 * (y[1] - y[0]))


def _pad(rows, fill_log=-np.inf):
    n = max(len(r[0]) for r in rows)
    nodes = np.array([np.pad(a, (0, n - len(a)), constant_values=a[0]) for a, _ in rows])
    logw = np.array([np.pad(w, (0, n - len(w)), constant_values=fill_log) for _, w in rows])
    return nodes, logw


def prepare(problem: BatchProblem) -> PreparedBatch:
    """Priors, quadrature nodes and per-capsule likelihoods, computed once per batch."""
    eff = problem.priors.effective(problem.forward.domain())
    obs = problem.observations
    dvq = [_dv_quadrature(k, o, eff, problem.model) for k, o in enumerate(obs)]
    dv, dv_logw = _pad(dvq)
    prof = np.array([_profile(k, o, problem.forward, eff, problem.likelihood_settings, *q) for k, (o, q) in enumerate(zip(obs, dvq))])
    r_sd = np.array([(o.radius_sd_um or 0.0) / o.radius_um for o in obs])
    if problem.population_spread or np.any(r_sd > 0):
        t, h = np.polynomial.legendre.leggauss(problem.model.x_nodes)
    else:
        t, h = np.zeros(1), np.full(1, 2.0)
    quad = Quadrature(np.log([o.radius_um for o in obs]), r_sd, dv, dv_logw, prof[:, 0], prof[:, 1], t, np.log(h / 2.0))
    d_lo, d_hi = _d_range(problem, eff)
    rows = [(math.log10(d_lo), math.log10(d_hi)), eff.poisson]
    rows += [eff.log10_young_pa] if problem.with_young else []
    rows += [(0.0, problem.model.spread_max)] if problem.population_spread else []
    likes = tuple(Likelihood(o, problem.forward, problem.likelihood_settings) for o in obs)
    return PreparedBatch(problem, eff, np.array(rows, dtype=float), quad, likes)


# ---- the joint log posterior -------------------------------------------------------------------


def log_prior(prep: PreparedBatch, theta: np.ndarray) -> np.ndarray:
    """Uniform in (log10 d, nu, log10 Y3D) over the box, half-normal in sigma; without a spread
    also every capsule's measured-radius d/R_i inside the forward model's domain."""
    p = prep.problem
    inside = np.all((theta >= prep.box[:, 0]) & (theta <= prep.box[:, 1]), axis=1)
    if p.population_spread:
        return np.where(inside, -0.5 * (theta[:, -1] / p.model.spread_prior_scale) ** 2, -np.inf)
    x = 10.0 ** theta[None, :, 0] / np.exp(prep.quad.log_radius)[:, None]
    lx_lo, lx_hi = prep.eff.log10_d_over_r
    ok = prep.eff.domain.contains(x, theta[None, :, 1]) & (np.log10(x) >= lx_lo) & (np.log10(x) <= lx_hi)
    return np.where(inside & np.all(ok, axis=0), 0.0, -np.inf)


def _y_bounds(prep: PreparedBatch, poisson: np.ndarray):
    """ln(d/R) limits at each nu: the forward model's domain intersected with the d/R prior box."""
    lo, hi = prep.eff.domain.d_over_r_bounds(poisson)
    box_lo, box_hi = np.array(prep.eff.log10_d_over_r) * LN10
    return np.maximum(np.log(lo), box_lo), np.minimum(np.log(hi), box_hi)


def _y_nodes(prep: PreparedBatch, theta: np.ndarray):
    """Nodes y = ln(d_i/R_i), shape (N, n, n_x), and log weights of int_a^b f(y) N(y; mu, tau^2) dy,
    [a, b] the forward model's d/R range at this nu.

    Adaptive Gauss-Legendre: the window is the product of N(mu, tau^2) with the capsule's likelihood
    fit N(m, s^2), i.e. N(c, w^2), cut at c +- Y_HALF_WIDTH_SD w and to [a, b]; nodes
    y = c + w z with z Gauss-Legendre in that window, weights w dz N(y; mu, tau). The nodes move
    smoothly with theta and none falls outside the domain, so the integral stays smooth when the
    domain cuts the Gaussian (a Gauss-Hermite rule would jump there)."""
    q, p = prep.quad, prep.problem
    mu = theta[None, :, 0] * LN10 - q.log_radius[:, None]
    if q.gl_t.size == 1:
        return mu[..., None], np.zeros(mu.shape + (1,))
    sigma2 = theta[:, -1] ** 2 if p.population_spread else np.zeros(len(theta))
    tau = np.maximum(np.sqrt(sigma2[None, :] + q.log_radius_sd[:, None] ** 2), TAU_FLOOR)
    m, s = q.profile_mean[:, None], q.profile_sd[:, None]
    w = 1.0 / np.sqrt(1.0 / s**2 + 1.0 / tau**2)
    c = w**2 * (m / s**2 + mu / tau**2)
    a, b = _y_bounds(prep, theta[:, 1])
    za = np.clip((a - c) / w, -Y_HALF_WIDTH_SD, Y_HALF_WIDTH_SD)
    zb = np.clip((b - c) / w, -Y_HALF_WIDTH_SD, Y_HALF_WIDTH_SD)
    z = za[..., None] + (zb - za)[..., None] * (q.gl_t + 1.0) / 2.0
    y = c[..., None] + w[..., None] * z
    with np.errstate(divide="ignore"):
        width = np.log(np.maximum(zb - za, 0.0) * w / tau) - 0.5 * LOG_2PI
    logw = width[..., None] + q.gl_log_weight - 0.5 * ((y - mu[..., None]) / tau[..., None]) ** 2
    return y, logw


def _slice(pred: ForwardPrediction, i: int) -> ForwardPrediction:
    return ForwardPrediction(**{k: np.ravel(getattr(pred, k)[i]) for k in pred.__dataclass_fields__})


def capsule_log_likelihoods(prep: PreparedBatch, theta: np.ndarray) -> np.ndarray:
    """log L_i(theta) for every capsule, shape (N, n): the single-capsule likelihood integrated over
    y = ln(d_i/R_i) and the true DeltaV/V_i (one forward-model call for all capsules and nodes)."""
    q, p = prep.quad, prep.problem
    y, logw_y = _y_nodes(prep, theta)
    x, nu, v = np.broadcast_arrays(np.exp(y)[..., None], theta[None, :, 1, None, None], q.dv[:, None, None, :])
    pred = p.forward.predict(x, nu, v)
    logy = np.broadcast_to(theta[:, 2, None, None], x.shape[1:]).ravel() if p.with_young else np.zeros(x[0].size)
    ll = np.empty(x.shape)
    for i, like in enumerate(prep.likelihoods):
        th = np.column_stack([np.log10(x[i]).ravel(), nu[i].ravel(), v[i].ravel(), logy])
        ll[i] = like(th, _slice(pred, i)).reshape(x.shape[1:])
    return _logsumexp(ll + logw_y[..., None] + q.dv_log_weight[:, None, None, :], axis=(2, 3))


def _logsumexp(a: np.ndarray, axis) -> np.ndarray:
    """log sum exp over ``axis`` (plain numpy: scipy's costs ~1 ms a call here); -inf if all are -inf."""
    top = np.max(a, axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.sum(np.exp(a - top), axis=axis)) + np.squeeze(top, axis=axis)


def log_posterior(prep: PreparedBatch, theta: np.ndarray) -> np.ndarray:
    """Unnormalised joint log posterior for theta (n, ndim); the likelihood is evaluated only inside
    the prior's support."""
    theta = np.atleast_2d(theta)
    lp = log_prior(prep, theta)
    ok = np.isfinite(lp)
    if ok.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            lp[ok] = lp[ok] + capsule_log_likelihoods(prep, theta[ok]).sum(axis=0)
    return lp


def _chunked(prep: PreparedBatch, theta: np.ndarray) -> np.ndarray:
    """log_posterior over many candidates, in chunks of at most EVAL_POINTS forward-model points."""
    q = prep.quad
    step = max(1, EVAL_POINTS // (q.dv.size * q.gl_t.size))
    return np.concatenate([log_posterior(prep, theta[i : i + step]) for i in range(0, len(theta), step)])


# ---- sampling ---------------------------------------------------------------------------------


def prior_draws(prep: PreparedBatch, rng: np.random.Generator, n: int) -> np.ndarray:
    """n prior draws of theta (rejection from the box; sigma half-normal by inversion)."""
    box, p = prep.box, prep.problem
    out = np.empty((0, len(box)))
    for _ in range(100):
        cand = rng.uniform(box[:, 0], box[:, 1], size=(max(2 * n, 256), len(box)))
        if p.population_spread:
            scale, top = p.model.spread_prior_scale, p.model.spread_max
            u = rng.uniform(0.5, ndtr(top / scale), len(cand))
            cand[:, -1] = scale * ndtri(u)
        out = np.vstack([out, cand[np.isfinite(log_prior(prep, cand))]])
        if len(out) >= n:
            return out[:n]
    raise InputError("the thickness prior range and the forward model's domain barely overlap; widen the ranges")


def _place_young(prep: PreparedBatch, cand: np.ndarray, rng) -> None:
    """Put log10 Y3D where the first capsule with a pressure puts it, given each candidate's d and nu."""
    k, obs = next((k, o) for k, o in enumerate(prep.problem.observations) if o.has_pressure)
    x = 10.0 ** cand[:, 0] / math.exp(prep.quad.log_radius[k])
    v = obs.dv_over_v if obs.dv_over_v is not None else float(np.mean(prep.quad.dv[k]))
    pred = prep.problem.forward.predict(x, cand[:, 1], v)
    with np.errstate(divide="ignore", invalid="ignore"):
        logy = np.log10(obs.pressure_pa / (pred.pressure_over_landau * x**2)) + rng.normal(0, 0.05, len(cand))
    lo, hi = prep.box[2]
    cand[:, 2] = np.clip(np.nan_to_num(logy, nan=0.5 * (lo + hi)), lo, hi)


def _initial_positions(prep: PreparedBatch, rng, nwalkers: int) -> np.ndarray:
    """Prior candidates, then one Gaussian refinement around the best, importance-resampled by
    posterior / proposal density. Only the start; the chain forgets it."""
    cand = prior_draws(prep, rng, INITIAL_CANDIDATES)
    if prep.problem.with_young:
        _place_young(prep, cand, rng)
    lp = _chunked(prep, cand)
    finite = np.isfinite(lp)
    if finite.sum() < nwalkers:
        raise InputError("fewer admissible starting points than walkers: the capsules lie outside the forward model's range")
    top = cand[np.argsort(np.where(finite, lp, -np.inf))[-4 * nwalkers :]]
    mean, cov = top.mean(axis=0), np.cov(top.T) + np.diag((1e-6 * np.ptp(prep.box, axis=1)) ** 2)
    prop = rng.multivariate_normal(mean, cov, INITIAL_CANDIDATES)
    lp2 = _chunked(prep, prop)
    finite2 = np.isfinite(lp2)
    if finite2.sum() < nwalkers:
        return top[-nwalkers:]
    diff = prop - mean
    logq = -0.5 * np.sum(diff @ np.linalg.inv(cov) * diff, axis=1)
    logw = np.where(finite2, lp2 - logq, -np.inf)
    w = np.where(finite2, np.exp(logw - logw[finite2].max()) + 1e-12, 0.0)
    return prop[rng.choice(len(prop), size=nwalkers, replace=False, p=w / w.sum())]


def run_batch_chain(prep: PreparedBatch, settings: SamplerSettings, rng: np.random.Generator) -> ChainRun:
    """emcee with the moves and the chunked stopping rule of :func:`shellinfer.inference.run_chain`:
    chunks until the run is >= tau_factor autocorrelation times (and >= min_steps), at most max_steps."""
    import emcee

    t0 = time.perf_counter()
    start = _initial_positions(prep, rng, settings.nwalkers)
    ndim = start.shape[1]
    moves = [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(settings.nwalkers, ndim, lambda th: log_posterior(prep, th), vectorize=True, moves=moves)
    sampler.random_state = np.random.RandomState(int(rng.integers(2**31 - 1))).get_state()
    state, steps, tau = start, 0, np.full(ndim, np.inf)
    while steps < settings.max_steps and not (
        steps >= settings.min_steps and np.all(np.isfinite(tau)) and steps >= settings.tau_factor * tau.max()
    ):
        n = min(settings.chunk, settings.max_steps - steps)
        state = sampler.run_mcmc(state, n, progress=False)
        steps += n
        tau = autocorr_time(sampler.get_chain())
    chain = sampler.get_chain()
    return ChainRun(chain, sampler.get_log_prob(), sampler.acceptance_fraction, autocorr_time(chain), time.perf_counter() - t0)


# ---- the result -------------------------------------------------------------------------------


def _quantiles(a) -> dict:
    q = np.quantile(a, [QUANTILES[k] for k in ("median", "q05", "q16", "q84", "q95")])
    return dict(zip(("median", "q05", "q16", "q84", "q95"), map(float, q)))


@dataclass(frozen=True, eq=False)
class CapsuleFit:
    """One capsule beside the joint fit.

    thickness_um: quantiles of d from the capsule's own (single-capsule) posterior, None if not
    identified; d_over_r_joint: quantiles of d/R_i under the joint posterior; z_score: (median ln d_i
    - joint median ln d) / half its own 68 % width; folds_p_value: two-sided mixed predictive p of W
    under the joint posterior (see :func:`_predictive`); outlier: p or state probability below its
    threshold."""

    index: int
    label: str
    observation: Observation
    thickness_um: dict | None
    d_over_r_joint: dict
    z_score: float | None
    folds_p_value: float | None
    folds_probability: float | None
    state_probability: float
    valid_fraction: float
    outlier: bool
    flags: tuple

    def to_dict(self) -> dict:
        o = self.observation
        return {
            "index": self.index,
            "label": self.label,
            "folds": o.folds,
            "state": o.effective_state,
            "dv_over_v": o.dv_over_v,
            "dv_over_v_sd_used": o.dv_sd_used,
            "radius_um": o.radius_um,
            "radius_sd_um": o.radius_sd_um,
            "pressure_pa": o.pressure_pa,
            "thickness_um": dict(self.thickness_um, identified=True, unit="um") if self.thickness_um else {"identified": False},
            "d_over_r_joint": self.d_over_r_joint,
            "z_score": self.z_score,
            "folds_predictive_p": self.folds_p_value,
            "folds_probability": self.folds_probability,
            "state_probability": self.state_probability,
            "valid_fraction": self.valid_fraction,
            "outlier": self.outlier,
            "flags": list(self.flags),
        }


@dataclass(frozen=True, eq=False)
class BatchPosterior:
    """A finished joint inversion. ``samples``: thickness_um, poisson[, young_pa][, sigma_ln_thickness];
    ``capsules``: one :class:`CapsuleFit` per capsule; ``capsule_posteriors``: their single-capsule
    :class:`Posterior`; ``consistency``: the one-d test (see :func:`consistency`)."""

    problem: BatchProblem
    run: ChainRun
    samples: dict
    prior_samples: dict
    identified: dict
    reasons: dict
    capsules: tuple
    capsule_posteriors: tuple
    consistency: dict
    diagnostics: Diagnostics
    flags: tuple
    seed: int
    sampler_settings: SamplerSettings
    capsule_sampler_settings: SamplerSettings
    d_range_um: tuple
    versions: dict = field(default_factory=dict)

    @property
    def consistent(self) -> bool:
        return bool(self.consistency["consistent"])

    @property
    def verdict(self) -> str:
        return self.consistency["verdict"]

    def parameter_json(self, name: str) -> dict:
        if not self.identified.get(name, False):
            return {"identified": False, "reason": self.reasons.get(name, "not constrained by the data")}
        return dict(_quantiles(self.samples[name]), identified=True, unit=UNITS[name])

    def summary(self) -> pd.DataFrame:
        """One row per joint parameter: median and 68 % / 90 % bounds, unit, identified."""
        rows = []
        for name in UNITS:
            if name not in self.samples and name not in self.reasons:
                continue
            doc = self.parameter_json(name)
            row = {"quantity": name, "label": LABELS[name], "unit": UNITS[name], "identified": doc["identified"]}
            row.update({k: doc.get(k, np.nan) for k in QUANTILES})
            if not doc["identified"]:
                row["reason"] = doc["reason"]
            rows.append(row)
        return pd.DataFrame(rows)

    def capsule_table(self) -> pd.DataFrame:
        """One row per capsule: W, DeltaV/V, R, its own d (median, 68 %, 90 %), z, predictive p, outlier."""
        rows = []
        for c in self.capsules:
            o, t = c.observation, c.thickness_um or {}
            rows.append({
                "label": c.label, "folds": o.folds, "dv_over_v": o.dv_over_v, "radius_um": o.radius_um,
                "radius_sd_um": o.radius_sd_um, "d_median_um": t.get("median", np.nan), "d_q05_um": t.get("q05", np.nan),
                "d_q16_um": t.get("q16", np.nan), "d_q84_um": t.get("q84", np.nan), "d_q95_um": t.get("q95", np.nan),
                "d_over_r_joint": c.d_over_r_joint["median"], "z_score": c.z_score, "folds_p_value": c.folds_p_value,
                "state_probability": c.state_probability, "outlier": c.outlier,
            })  # fmt: skip
        return pd.DataFrame(rows)

    def to_json_dict(self) -> dict:
        """The batch summary document (schema in docs/batch.md)."""
        p = self.problem
        params = ["thickness_um", "poisson", "young_pa"] + (["sigma_ln_thickness"] if p.population_spread else [])
        return {
            "n_capsules": len(p.observations),
            "parameters": {n: self.parameter_json(n) for n in params},
            "capsules": [c.to_dict() for c in self.capsules],
            "consistency": self.consistency,
            "model": dict(p.model.to_dict(), population_spread=p.population_spread, marginalisation=MARGINALISATION),
            "diagnostics": self.diagnostics.to_dict(),
            "flags": list(self.flags),
            "forward_model": {"name": p.forward.name, "version": p.forward.version, "description": p.forward.describe()},
            "priors": {
                "requested": p.priors.to_dict(),
                "effective": p.priors.effective(p.forward.domain()).to_dict(),
                "thickness_um": list(self.d_range_um),
                "thickness": "log-uniform",
                "sigma_ln_thickness": (
                    f"half-normal, scale {p.model.spread_prior_scale:g}, truncated at {p.model.spread_max:g}" if p.population_spread else None
                ),
            },
            "likelihood": asdict(p.likelihood_settings),
            "sampler": self.sampler_settings.to_dict(),
            "capsule_sampler": self.capsule_sampler_settings.to_dict(),
            "seed": self.seed,
            "versions": self.versions,
        }


MARGINALISATION = (
    "per capsule, the true dV/V by Gauss-Legendre over the observed value +- 4 sd (clipped to the prior range) "
    "and ln(d/R_i) (log-normal radius, population spread) by adaptive Gauss-Legendre; nothing per capsule is sampled"
)


# ---- checks -----------------------------------------------------------------------------------


def _predictive(prep: PreparedBatch, theta: np.ndarray, rng) -> list:
    """Mixed predictive check per capsule (Marshall & Spiegelhalter 2003): theta from the joint
    posterior, the capsule's latents from their distribution given theta and its dV/V only (not its
    W), then W replicated. Returns per capsule (p-value, mean P(W_obs), mean state probability,
    fraction of draws inside the forward model's domain)."""
    q, p = prep.quad, prep.problem
    eps = p.likelihood_settings.state_error
    sigma = theta[:, -1] if p.population_spread else 0.0
    out = []
    for i, (obs, like) in enumerate(zip(p.observations, prep.likelihoods)):
        tau = np.sqrt(sigma**2 + q.log_radius_sd[i] ** 2)
        x = np.exp(theta[:, 0] * LN10 - q.log_radius[i] + tau * rng.standard_normal(len(theta)))
        lo, hi = q.dv[i].min(), q.dv[i].max()
        v = rng.uniform(lo, hi, len(theta)) if obs.dv_over_v is None else np.clip(rng.normal(obs.dv_over_v, obs.dv_sd_used, len(theta)), lo, hi)
        pred = p.forward.predict(x, theta[:, 1], v)
        valid = pred.valid
        p_state = np.where(valid, (1 - eps) * like.state_probability(pred) + eps / 3, 0.0)
        p_val = prob = None
        if obs.uses_folds and valid.any():
            sd = like.folds_total_sd(pred)[valid]
            mean = pred.folds_mean[valid]
            rep = draw_polygonal_counts(rng, mean, sd)
            p_val = float(min(1.0, 2.0 * min(np.mean(rep >= obs.folds), np.mean(rep <= obs.folds))))
            prob = float(np.mean(np.exp(log_polygonal_count_probability(obs.folds, mean, sd))) * valid.mean())
        elif obs.uses_folds:
            p_val, prob = 0.0, 0.0
        out.append((p_val, prob, float(p_state.mean()), float(valid.mean())))
    return out


def _own_log_thickness(post: Posterior):
    """(median, half 68 % width) of ln d from a single-capsule posterior, None if d is not identified."""
    if not post.identified.get("thickness_um", False):
        return None
    lq = np.log(np.quantile(post.samples["thickness_um"], [0.16, 0.5, 0.84]))
    return float(lq[1]), float(max(0.5 * (lq[2] - lq[0]), 1e-9))


def spread_bayes_factor(sigma_samples: np.ndarray, model: BatchModel) -> tuple:
    """Savage-Dickey ratio over [0, SPREAD_NULL_SIGMA]: BF01 = P_post(sigma < s0) / P_prior(sigma < s0),
    the evidence for one common d against a spread. Returns (BF01, is_upper_bound)."""
    c = model.spread_prior_scale * math.sqrt(2.0)
    prior_mass = erf(SPREAD_NULL_SIGMA / c) / erf(model.spread_max / c)
    hits = int(np.sum(sigma_samples < SPREAD_NULL_SIGMA))
    if hits == 0:
        return 1.0 / (len(sigma_samples) * prior_mass), True
    return hits / len(sigma_samples) / prior_mass, False


def z_scores(own: list, joint_log_thickness: float) -> list:
    """(median ln d_i - joint median ln d) / (half the capsule's own 68 % width); None where d_i is
    not identified."""
    return [None if o is None else (o[0] - joint_log_thickness) / o[1] for o in own]


def consistency(own: list, z: list, predictive: list, labels: tuple, sigma_samples=None, model: BatchModel = BatchModel()) -> dict:
    """Is the batch consistent with one thickness d?

    - chi2 of the capsules' own ln d medians about their weighted mean, each weighted by its own 68 %
      half-width, against chi2(N - 1) (an overall test: spread of medians against their widths);
    - outliers, at level ALPHA / N each (Bonferroni): a capsule whose W has a mixed predictive
      p < ALPHA / N under the joint posterior, or whose own d lies |z| > Phi^-1(1 - ALPHA / 2N) of the
      joint d, or whose observed state has mean probability < STATE_PROBABILITY_MIN;
    - with a population spread: the Savage-Dickey Bayes factor of sigma ~ 0 against the spread.
    The data ask for a spread when chi2's p < ALPHA or BF01 < SPREAD_BAYES_FACTOR."""
    n = len(labels)
    pairs = [o for o in own if o is not None]
    z_crit = float(-ndtri(ALPHA / (2 * n)))
    doc = {"alpha": ALPHA, "n_compared": len(pairs), "z_critical": z_crit}
    if len(pairs) >= 2:
        m = np.array([o[0] for o in pairs])
        s = np.array([o[1] for o in pairs])
        mbar = np.sum(m / s**2) / np.sum(1.0 / s**2)
        chi2 = float(np.sum(((m - mbar) / s) ** 2))
        doc.update(chi2=chi2, dof=len(pairs) - 1, p_value=float(chi2_dist.sf(chi2, len(pairs) - 1)))
    else:
        doc.update(chi2=None, dof=0, p_value=None)

    def outlier(k):
        pv, _, ps, _ = predictive[k]
        return (pv is not None and pv < ALPHA / n) or (n > 1 and z[k] is not None and abs(z[k]) > z_crit) or ps < STATE_PROBABILITY_MIN

    doc["outliers"] = [labels[k] for k in range(n) if outlier(k)]
    asked = doc["p_value"] is not None and doc["p_value"] < ALPHA
    if sigma_samples is not None:
        bf, bound = spread_bayes_factor(sigma_samples, model)
        doc.update(spread_bayes_factor_01=bf, spread_bayes_factor_is_upper_bound=bound)
        asked = asked or bf < SPREAD_BAYES_FACTOR
    doc["spread_requested"] = bool(asked)
    doc["consistent"] = bool(not asked and not doc["outliers"])
    doc["verdict"] = _verdict(doc, n)
    return doc


def _verdict(doc: dict, n: int) -> str:
    if n == 1:
        return "one capsule: nothing to compare; the joint d is that capsule's d"
    parts = []
    if doc["p_value"] is not None:
        parts.append(f"the capsules' own d scatter by chi2 = {doc['chi2']:.1f} for {doc['dof']} dof (p = {doc['p_value']:.2g})")
    if "spread_bayes_factor_01" in doc:
        rel = "<" if doc["spread_bayes_factor_is_upper_bound"] else "="
        parts.append(f"Bayes factor one-d : spread {rel} {doc['spread_bayes_factor_01']:.2g}")
    detail = "; ".join(parts)
    if doc["consistent"]:
        return f"consistent with one thickness d: {detail}; no capsule is an outlier"
    words = "NOT consistent with one thickness d: " + detail
    if doc["outliers"]:
        words += f"; outliers (own d, W or state improbable under the joint fit): {', '.join(map(str, doc['outliers']))}"
    if doc["spread_requested"]:
        words += "; the data ask for a population spread of d (population_spread=True) or for splitting the batch"
    return words


# ---- assembling -------------------------------------------------------------------------------


def _named(prep: PreparedBatch, theta: np.ndarray) -> dict:
    p = prep.problem
    out = {"thickness_um": 10.0 ** theta[:, 0], "poisson": theta[:, 1]}
    if p.with_young:
        out["young_pa"] = 10.0 ** theta[:, 2]
    if p.population_spread:
        out["sigma_ln_thickness"] = theta[:, -1]
    return out


def _identification(samples: dict, prior: dict):
    identified, reasons, kls = {}, {}, {}
    for name in samples:
        coord = np.log10 if name in ("thickness_um", "young_pa") else (lambda a: a)
        kls[name] = kl_from_samples(coord(samples[name]), coord(prior[name]))
        identified[name] = kls[name] > IDENTIFIED_KL
        if not identified[name]:
            reasons[name] = f"posterior indistinguishable from the prior (KL = {kls[name]:.3f} nats < {IDENTIFIED_KL})"
    if "young_pa" not in samples:
        identified["young_pa"], reasons["young_pa"] = False, NO_YOUNG
    return identified, reasons, kls


def _edge_flags(samples: dict, d_range: tuple) -> list:
    lo, hi = np.log10(d_range)
    ld = np.log10(samples["thickness_um"])
    band = 0.05 * (hi - lo)
    flags = []
    if np.mean(ld < lo + band) > EDGE_FRACTION:
        flags.append(f"the posterior of d piles up at the lower end of its range ({d_range[0]:.3g} um): the forward model's d/R range for the largest capsule")
    if np.mean(ld > hi - band) > EDGE_FRACTION:
        flags.append(f"the posterior of d piles up at the upper end of its range ({d_range[1]:.3g} um): the forward model's d/R range for the smallest capsule")
    return flags


def _capsule_fits(prep, samples, singles, own, z, predictive, labels, outliers) -> tuple:
    fits = []
    for k, (obs, post, pr) in enumerate(zip(prep.problem.observations, singles, predictive)):
        t = _quantiles(post.samples["thickness_um"]) if own[k] else None
        fits.append(CapsuleFit(
            index=k, label=labels[k], observation=obs, thickness_um=t,
            d_over_r_joint=_quantiles(samples["thickness_um"] / obs.radius_um),
            z_score=z[k],
            folds_p_value=pr[0], folds_probability=pr[1], state_probability=pr[2], valid_fraction=pr[3],
            outlier=labels[k] in outliers, flags=tuple(post.flags),
        ))  # fmt: skip
    return tuple(fits)


def _assemble(prep, run, prior_theta, singles, labels, rng, seed, settings, capsule_settings) -> BatchPosterior:
    p = prep.problem
    diag = _diagnostics(SimpleNamespace(names=p.names), run, settings)
    theta = run.chain[diag.burn :: diag.thin].reshape(-1, run.chain.shape[2])
    samples, prior = _named(prep, theta), _named(prep, prior_theta)
    identified, reasons, _ = _identification(samples, prior)
    flags = []
    if not diag.converged:
        flags.append(
            f"chain not converged: run = {diag.run_over_tau:.0f} autocorrelation times (need >= {settings.tau_factor:g}), "
            f"acceptance {diag.acceptance:.2f}; treat the intervals as rough, or rerun with more steps"
        )
    d_range = tuple(10.0 ** prep.box[0])
    flags += _edge_flags(samples, d_range)
    pick = theta[rng.choice(len(theta), size=min(PREDICTIVE_DRAWS, len(theta)), replace=False)]
    predictive = _predictive(prep, pick, rng)
    own = [_own_log_thickness(s) for s in singles]
    z = z_scores(own, float(np.median(np.log(samples["thickness_um"]))))
    cons = consistency(own, z, predictive, labels, samples.get("sigma_ln_thickness"), p.model)
    if not cons["consistent"]:
        flags.append(cons["verdict"])
    for f in flags:
        log.warning(f)
    return BatchPosterior(
        problem=p, run=run, samples=samples, prior_samples=prior, identified=identified, reasons=reasons,
        capsules=_capsule_fits(prep, samples, singles, own, z, predictive, labels, set(cons["outliers"])),
        capsule_posteriors=tuple(singles), consistency=cons, diagnostics=diag, flags=tuple(flags), seed=seed,
        sampler_settings=settings, capsule_sampler_settings=capsule_settings, d_range_um=d_range, versions=_versions(),
    )  # fmt: skip


def _check_singles(singles, observations) -> tuple:
    singles = tuple(singles)
    if len(singles) != len(observations):
        raise InputError(f"{len(singles)} capsule posteriors were given for {len(observations)} capsules")
    for k, (s, o) in enumerate(zip(singles, observations)):
        if s.problem.observation != o:
            raise InputError(f"capsule posterior {k} was computed for another observation than capsule {k}")
    return singles


def infer_batch(
    observations,
    forward: ForwardModel,
    priors: Priors = Priors(),
    *,
    seed: int = 0,
    settings: SamplerSettings = SamplerSettings(),
    population_spread: bool = False,
    model: BatchModel = BatchModel(),
    likelihood_settings: LikelihoodSettings = LikelihoodSettings(),
    capsule_posteriors=None,
    capsule_settings: SamplerSettings | None = None,
    labels=None,
) -> BatchPosterior:
    """Joint posterior of d (um), nu[, Y3D][, sigma] from a batch of capsules, beside each capsule's own fit.

    observations: Observations, each with radius_um (radius_sd_um optional). capsule_posteriors: the
    capsules' single-capsule :class:`Posterior` in the same order (None: run here with
    ``capsule_settings``, default ``settings``). labels: names for the capsule table (default "0",
    "1", ...). One ``numpy.random.default_rng(seed)`` draws, in order, the prior sample, the capsule
    seeds, the walker start, emcee's seed and the predictive draws: same inputs, same result."""
    problem = BatchProblem(tuple(observations), forward, priors, likelihood_settings, model, population_spread)
    n = len(problem.observations)
    labels = tuple(str(x) for x in (labels if labels is not None else range(n)))
    if len(labels) != n:
        raise InputError(f"{len(labels)} labels were given for {n} capsules")
    capsule_settings = capsule_settings or settings
    rng = np.random.default_rng(seed)
    prep = prepare(problem)
    prior_theta = prior_draws(prep, rng, settings.prior_draws)
    seeds = rng.integers(2**31 - 1, size=n)
    if capsule_posteriors is None:
        singles = tuple(
            infer(Problem(o, forward, priors, likelihood_settings), seed=int(s), settings=capsule_settings)
            for o, s in zip(problem.observations, seeds)
        )
    else:
        singles = _check_singles(capsule_posteriors, problem.observations)
    run = run_batch_chain(prep, settings, rng)
    return _assemble(prep, run, prior_theta, singles, labels, rng, seed, settings, capsule_settings)


# ---- simulated batches (tests, calibration) ----------------------------------------------------


def simulate_batch(
    rng: np.random.Generator,
    forward: ForwardModel,
    thickness_um: float,
    poisson: float,
    n: int,
    *,
    radius_range_um: tuple = (5.0, 50.0),
    dv_range: tuple = (0.53, 0.76),
    dv_sd: float = 0.03,
    radius_rel_sd: float | None = None,
    likelihood_settings: LikelihoodSettings = LikelihoodSettings(),
) -> tuple:
    """n polygonal capsules drawn from the likelihood's own generative model at (d, nu): R_i
    log-uniform, true DeltaV/V_i uniform on ``dv_range`` (the W law's window for 'laws'), state with the
    misclassification rate (kept when polygonal), W_i = rounded N(W_model, sd_model) given W >= 3,
    observed DeltaV/V ~ N(true, dv_sd), and with ``radius_rel_sd`` a measured radius R_i exp(N(0, r))."""
    eps = likelihood_settings.state_error
    out = []
    for _ in range(1000 * n):
        if len(out) == n:
            return tuple(out)
        radius = math.exp(rng.uniform(*np.log(radius_range_um)))
        v = rng.uniform(*dv_range)
        pred = forward.predict(thickness_um / radius, poisson, v)
        probs = (1 - eps) * np.array([float(pred.p_spherical), float(pred.p_axisymmetric), float(pred.p_polygonal)]) + eps / 3
        if not bool(pred.valid) or rng.choice(3, p=probs / probs.sum()) != 2:
            continue
        folds = float(draw_polygonal_counts(rng, float(pred.folds_mean), float(pred.folds_sd)))
        dv_obs = rng.normal(v, dv_sd)
        if not 0 <= dv_obs < 1:
            continue
        measured = radius * math.exp(rng.normal(0, radius_rel_sd)) if radius_rel_sd else radius
        sd = measured * radius_rel_sd if radius_rel_sd else None
        out.append(Observation(folds=folds, dv_over_v=dv_obs, dv_over_v_sd=dv_sd, radius_um=measured, radius_sd_um=sd))
    raise InputError(f"could not draw {n} polygonal capsules at d = {thickness_um:g} um, nu = {poisson:g} in radii {list(radius_range_um)} um")
