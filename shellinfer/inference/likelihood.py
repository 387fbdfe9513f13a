"""Log-likelihood of one capsule's observation, vectorised over parameter vectors.

Sampled coordinates theta = (log10 d/R, nu, DeltaV/V_true[, log10 Y3D/Pa]). Terms (all stated in
docs/inference.md):

- state: log p_state from the forward model's threshold probabilities, mixed with a small
  misclassification rate eps so that a single mislabelled image cannot make the posterior empty:
  p = (1 - eps) p_state + eps / 3;
- W (only for a polygonal capsule): a discretised normal (ordinal) model on the counts a polygon can
  have, W >= 3. The latent W* ~ N(W_model, s^2), s^2 = folds_sd_model^2 + folds_sd_measured^2, the
  count W is W* rounded, conditioned on the state being polygonal (W* >= 5/2):
  P(W) = [Phi((W + 1/2 - W_model)/s) - Phi((W - 1/2 - W_model)/s)] / Phi((W_model - 5/2)/s);
- DeltaV/V: the observed value ~ N(DeltaV/V_true, sd^2);
- pressure (when given): DeltaP ~ N(pi Y3D (d/R)^2, sd_meas^2 + (pi Y3D (d/R)^2)^2 (r_model^2 + r_extra^2)),
  pi = pressure_over_landau, r_model the forward model's relative sd and r_extra a stated extra model
  uncertainty for real shells (imperfections, the experiment is not the simulation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import log_ndtr, ndtr, ndtri

from ..conventions import FOLDS_MIN

from ..forward import ForwardModel, ForwardPrediction
from .observation import Observation

_LOG_2PI = np.log(2.0 * np.pi)


def log_count_probability(count, mean, sd):
    """log P(round(W*) = count) for W* ~ N(mean, sd^2), stable in both tails.

    Uses the upper tail (1 - Phi) where the window lies above the mean, so the difference of two
    nearly equal numbers close to 1 is never taken; far tails fall back to log of the density at the
    window centre (the window is one count wide)."""
    count, mean, sd = np.broadcast_arrays(np.asarray(count, float), np.asarray(mean, float), np.asarray(sd, float))
    a = (count - 0.5 - mean) / sd
    b = (count + 0.5 - mean) / sd
    upper = a > 0
    # Probabilities in the tail where the window sits: Phi(b)-Phi(a) or Phi(-a)-Phi(-b).
    hi = np.where(upper, ndtr(-a), ndtr(b))
    lo = np.where(upper, ndtr(-b), ndtr(a))
    diff = hi - lo
    with np.errstate(divide="ignore"):
        exact = np.log(np.where(diff > 1e-300, diff, 1.0))
    z = (count - mean) / sd
    approx = -0.5 * z**2 - 0.5 * _LOG_2PI - np.log(sd)
    return np.where(diff > 1e-300, exact, approx)


def log_polygonal_count_probability(count, mean, sd):
    """log P(W = count | polygonal): the rounded normal conditioned on W >= FOLDS_MIN."""
    mean, sd = np.asarray(mean, float), np.asarray(sd, float)
    return log_count_probability(count, mean, sd) - log_ndtr((mean - (FOLDS_MIN - 0.5)) / sd)


def draw_polygonal_counts(rng: np.random.Generator, mean, sd) -> np.ndarray:
    """Replicated fold counts of polygonal capsules: W* ~ N(mean, sd^2) given W* >= FOLDS_MIN - 1/2,
    drawn by inverting the upper tail (stable where the cut lies far above the mean), then rounded."""
    mean, sd = np.broadcast_arrays(np.asarray(mean, float), np.asarray(sd, float))
    a = (FOLDS_MIN - 0.5 - mean) / sd
    tail = rng.uniform(0.0, 1.0, mean.shape) * ndtr(-a)
    with np.errstate(divide="ignore"):
        z = -ndtri(np.maximum(tail, np.finfo(float).tiny))
    return np.maximum(np.rint(mean + sd * np.maximum(z, a)), FOLDS_MIN)


@dataclass(frozen=True)
class LikelihoodSettings:
    """state_error: misclassification rate eps; pressure_model_rel_sd: extra relative pressure
    uncertainty added in quadrature to the forward model's own."""

    state_error: float = 0.02
    pressure_model_rel_sd: float = 0.10


@dataclass(frozen=True)
class Likelihood:
    observation: Observation
    forward: ForwardModel
    settings: LikelihoodSettings = LikelihoodSettings()

    @property
    def ndim(self) -> int:
        return 4 if self.observation.has_pressure else 3

    def predict(self, theta: np.ndarray) -> ForwardPrediction:
        return self.forward.predict(10.0 ** theta[:, 0], theta[:, 1], theta[:, 2])

    def state_probability(self, pred: ForwardPrediction) -> np.ndarray:
        """P(observed state | parameters) before the misclassification mixing."""
        state = self.observation.effective_state
        if state == "spherical":
            return pred.p_spherical
        if state == "axisymmetric":
            return pred.p_axisymmetric
        if state == "polygonal":
            return pred.p_polygonal
        return pred.p_spherical + pred.p_axisymmetric  # W = 0 with no state: "not polygonal"

    def folds_total_sd(self, pred: ForwardPrediction) -> np.ndarray:
        meas = self.observation.folds_sd or 0.0
        return np.sqrt(pred.folds_sd**2 + meas**2)

    def pressure_moments(self, theta: np.ndarray, pred: ForwardPrediction):
        """(mean, sd) of the predicted DeltaP in Pa."""
        x = 10.0 ** theta[:, 0]
        young = 10.0 ** theta[:, 3]
        mean = pred.pressure_over_landau * young * x**2
        rel2 = pred.pressure_rel_sd**2 + self.settings.pressure_model_rel_sd**2
        sd = np.sqrt(self.observation.pressure_sd_pa**2 + mean**2 * rel2)
        return mean, sd

    def __call__(self, theta: np.ndarray, pred: ForwardPrediction | None = None) -> np.ndarray:
        """log L for theta of shape (n, ndim); -inf where the forward model is not valid."""
        obs = self.observation
        pred = self.predict(theta) if pred is None else pred
        eps = self.settings.state_error
        p_state = (1.0 - eps) * self.state_probability(pred) + eps / 3.0
        logl = np.log(p_state)
        if obs.uses_folds:
            logl = logl + log_polygonal_count_probability(obs.folds, pred.folds_mean, self.folds_total_sd(pred))
        if obs.dv_over_v is not None:
            sd = obs.dv_sd_used
            logl = logl - 0.5 * ((obs.dv_over_v - theta[:, 2]) / sd) ** 2 - np.log(sd) - 0.5 * _LOG_2PI
        if obs.has_pressure:
            mean, sd = self.pressure_moments(theta, pred)
            logl = logl - 0.5 * ((obs.pressure_pa - mean) / sd) ** 2 - np.log(sd) - 0.5 * _LOG_2PI
        return np.where(pred.valid, logl, -np.inf)
