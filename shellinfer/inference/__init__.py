"""Bayesian inversion: from W, dV/V, the state and a pressure to d/R, nu and Y3D.

Public API::

    from shellinfer.inference import Observation, Priors, Problem, infer
    from shellinfer.forward import LawsForward
    post = infer(Problem(Observation(folds=9, dv_over_v=0.6, dv_over_v_sd=0.03), LawsForward()), seed=1)
    post.summary()          # DataFrame: median, q05, q16, q84, q95, unit, identified

Parameters sampled: log10(d/R), nu, the latent true DeltaV/V, and log10(Y3D) when a pressure is
given. See docs/inference.md for the priors, the likelihood terms and the checks.
"""

from .likelihood import Likelihood, LikelihoodSettings, log_count_probability
from .observation import DEFAULT_DV_SD, STATES, Observation
from .posterior import Diagnostics, Posterior, infer, load_chain, write_json
from .priors import EffectivePriors, Priors
from .sampler import ChainRun, Problem, SamplerSettings, run_chain
from .batch import BatchModel, BatchPosterior, BatchProblem, CapsuleFit, infer_batch, simulate_batch

__all__ = [
    "ChainRun",
    "DEFAULT_DV_SD",
    "Diagnostics",
    "EffectivePriors",
    "Likelihood",
    "LikelihoodSettings",
    "Observation",
    "Posterior",
    "Priors",
    "Problem",
    "STATES",
    "SamplerSettings",
    "infer",
    "load_chain",
    "log_count_probability",
    "run_chain",
    "write_json",
    "BatchModel",
    "BatchPosterior",
    "BatchProblem",
    "CapsuleFit",
    "infer_batch",
    "simulate_batch",
]
