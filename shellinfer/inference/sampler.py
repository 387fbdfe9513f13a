"""The emcee ensemble run: seeded start, chunks until the chain is >= 50 autocorrelation times long.

Reproducibility: one ``numpy.random.default_rng(seed)`` draws the prior sample, the initial walker
positions, emcee's own RandomState seed and the derived-quantity draws, in that order; the same seed,
data and settings give the same chain bit for bit.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError
from ..forward import ForwardModel
from .likelihood import Likelihood, LikelihoodSettings
from .observation import Observation
from .priors import Priors

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SamplerSettings:
    """nwalkers walkers; chunks of ``chunk`` steps until the run is >= ``tau_factor`` times the
    largest integrated autocorrelation time (and >= ``min_steps``), at most ``max_steps``.
    ``prior_draws`` prior samples are kept to measure how far the data moved each parameter."""

    nwalkers: int = 32
    min_steps: int = 1000
    max_steps: int = 10000
    chunk: int = 500
    tau_factor: float = 50.0
    prior_draws: int = 4000

    def __post_init__(self):
        if self.nwalkers < 8 or self.nwalkers % 2:
            raise InputError(f"the number of walkers must be even and >= 8, got {self.nwalkers}")
        if not (0 <= self.min_steps <= self.max_steps) or self.chunk < 1:
            raise InputError("sampler steps must satisfy 0 <= min_steps <= max_steps and chunk >= 1")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Problem:
    """Everything that defines a posterior: data, forward model, priors, likelihood settings."""

    observation: Observation
    forward: ForwardModel
    priors: Priors = Priors()
    likelihood_settings: LikelihoodSettings = LikelihoodSettings()

    @property
    def likelihood(self) -> Likelihood:
        return Likelihood(self.observation, self.forward, self.likelihood_settings)

    @property
    def effective_priors(self):
        return self.priors.effective(self.forward.domain())

    @property
    def names(self) -> tuple:
        base = ("log10_d_over_r", "poisson", "dv_over_v")
        return base + (("log10_young_pa",) if self.observation.has_pressure else ())

    def log_probability(self, theta: np.ndarray, eff=None, like=None) -> np.ndarray:
        """Unnormalised log posterior for theta of shape (n, ndim); the forward model is called only
        inside the prior support."""
        eff = self.effective_priors if eff is None else eff
        like = self.likelihood if like is None else like
        theta = np.atleast_2d(theta)
        lp = eff.log_prior(theta)
        ok = np.isfinite(lp)
        out = np.full(len(theta), -np.inf)
        if ok.any():
            out[ok] = like(theta[ok])
        return out


def _initial_positions(problem: Problem, eff, rng: np.random.Generator, nwalkers: int, n_candidates: int = 4096):
    """Walker start: candidates near the data (prior draws, with DeltaV/V and Y3D drawn where the
    data put them), then importance-resampled by posterior density. Only the start; the chain forgets it."""
    obs = problem.observation
    with_young = obs.has_pressure
    cand = eff.draw(rng, n_candidates, with_young)
    if obs.dv_over_v is not None:
        lo, hi = eff.dv_over_v
        cand[:, 2] = np.clip(rng.normal(obs.dv_over_v, obs.dv_sd_used, len(cand)), lo, hi)
    if with_young:
        pred = problem.forward.predict(10.0 ** cand[:, 0], cand[:, 1], cand[:, 2])
        landau_per_young = pred.pressure_over_landau * 10.0 ** (2 * cand[:, 0])
        with np.errstate(divide="ignore", invalid="ignore"):
            logy = np.log10(obs.pressure_pa / landau_per_young) + rng.normal(0, 0.05, len(cand))
        lo, hi = eff.log10_young_pa
        cand[:, 3] = np.clip(np.nan_to_num(logy, nan=0.5 * (lo + hi)), lo, hi)
    lp = problem.log_probability(cand, eff)
    finite = np.isfinite(lp)
    if finite.sum() < nwalkers:
        raise InputError("fewer admissible starting points than walkers: the data lie outside the forward model's range")
    w = np.zeros(len(cand))
    w[finite] = np.exp(lp[finite] - lp[finite].max()) + 1e-9
    idx = rng.choice(len(cand), size=nwalkers, replace=False, p=w / w.sum())
    return cand[idx]


@dataclass(frozen=True)
class ChainRun:
    chain: np.ndarray  # (steps, walkers, ndim)
    log_prob: np.ndarray  # (steps, walkers)
    acceptance: np.ndarray  # (walkers,) over the whole run
    autocorr_time: np.ndarray  # (ndim,)
    wall_s: float


def autocorr_time(chain: np.ndarray) -> np.ndarray:
    """Integrated autocorrelation time per parameter (emcee's estimator, no length check)."""
    import emcee

    return emcee.autocorr.integrated_time(chain, tol=0, quiet=True)


def run_chain(problem: Problem, settings: SamplerSettings, rng: np.random.Generator, previous: ChainRun | None = None) -> ChainRun:
    """Run (or continue ``previous``) an emcee EnsembleSampler with a vectorised log-probability."""
    import emcee

    t0 = time.perf_counter()
    eff, like = problem.effective_priors, problem.likelihood
    ndim = len(problem.names)
    if previous is not None:
        if previous.chain.shape[1:] != (settings.nwalkers, ndim):
            raise InputError(
                f"the saved chain has {previous.chain.shape[1]} walkers x {previous.chain.shape[2]} parameters, "
                f"this run needs {settings.nwalkers} x {ndim}"
            )
        start = previous.chain[-1]
    else:
        start = _initial_positions(problem, eff, rng, settings.nwalkers)

    # Differential-evolution moves: integrated autocorrelation times ~15 steps here against ~45
    # for the default stretch move on the same posteriors (measured; see docs/inference.md).
    moves = [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(
        settings.nwalkers, ndim, lambda th: problem.log_probability(th, eff, like), vectorize=True, moves=moves
    )
    sampler.random_state = np.random.RandomState(int(rng.integers(2**31 - 1))).get_state()

    old_chain = previous.chain if previous is not None else np.empty((0, settings.nwalkers, ndim))
    old_lp = previous.log_prob if previous is not None else np.empty((0, settings.nwalkers))
    old_acc = previous.acceptance * len(old_chain) if previous is not None else np.zeros(settings.nwalkers)

    state = start
    new_steps = 0
    tau = autocorr_time(old_chain) if len(old_chain) > 50 else np.full(ndim, np.inf)
    while True:
        total = len(old_chain) + new_steps
        if total >= settings.min_steps and np.all(np.isfinite(tau)) and total >= settings.tau_factor * tau.max():
            break
        if total >= settings.max_steps:
            break
        n = min(settings.chunk, settings.max_steps - total)
        state = sampler.run_mcmc(state, n, progress=False)
        new_steps += n
        chain = np.concatenate([old_chain, sampler.get_chain()])
        tau = autocorr_time(chain)
        log.debug("after %d steps: tau = %s", len(chain), np.round(tau, 1))

    if new_steps:
        chain = np.concatenate([old_chain, sampler.get_chain()])
        lp = np.concatenate([old_lp, sampler.get_log_prob()])
        acc = (old_acc + sampler.acceptance_fraction * new_steps) / len(chain)
    else:
        chain, lp, acc = old_chain, old_lp, previous.acceptance
    tau = autocorr_time(chain)
    return ChainRun(chain, lp, acc, tau, time.perf_counter() - t0)
