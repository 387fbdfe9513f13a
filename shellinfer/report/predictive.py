"""What the report says about the posterior predictive fold count, computed from the replicated W.

The replicated counts (``Posterior.folds_replicated``) are one W drawn from the likelihood's own
discretised normal per posterior sample. For a discrete distribution a two-sided tail "p-value"
capped at 1 is 1.00 whenever the observed count is the median, so the report shows instead the
probability of the observed count, the two one-sided tails (counts at least as extreme as the observed
one, each way) and the 90 % predictive interval; the verdict reads the smaller tail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import FOLDS_MIN

#: Smaller one-sided tail probability below which the observed W is "in the tail".
TAIL_PROBABILITY = 0.05
#: ... and below which the model is said not to reproduce the observed count.
INCONSISTENT_PROBABILITY = 0.01

#: The predictive interval shown (central, as the posterior intervals).
PREDICTIVE_LEVEL = 0.90


@dataclass(frozen=True)
class FoldsCheck:
    """observed: W; median, lo, hi: replicated median and central PREDICTIVE_LEVEL interval;
    p_observed = P(W_rep = W); p_at_most = P(W_rep <= W), p_at_least = P(W_rep >= W): the one-sided
    tails; below_support: fraction of replicated W < FOLDS_MIN (not a polygon)."""

    observed: int
    median: float
    lo: float
    hi: float
    p_observed: float
    p_at_most: float
    p_at_least: float
    below_support: float

    @property
    def inside(self) -> bool:
        return self.lo <= self.observed <= self.hi

    @property
    def tail(self) -> float:
        """The smaller one-sided tail: how often the fitted model gives a count this far out or further."""
        return min(self.p_at_most, self.p_at_least)

    @property
    def verdict(self) -> str:
        """The check in plain words."""
        side = "low" if self.p_at_most < self.p_at_least else "high"
        if self.tail < INCONSISTENT_PROBABILITY:
            return (f"not reproduced: the fitted model gives a count as {side} as W = {self.observed} "
                    f"with probability {self.tail:.3f}")
        if self.tail < TAIL_PROBABILITY:
            return f"in the tail: the fitted model gives a count as {side} as W = {self.observed} with probability {self.tail:.2f}"
        where = "inside" if self.inside else "outside"
        return f"consistent: W = {self.observed} lies {where} the {PREDICTIVE_LEVEL:.0%} predictive interval"


def count_probabilities(replicated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(counts k, P(W_rep = k)) over every count from 0 to the largest replicated one."""
    k = np.arange(0, int(np.max(replicated)) + 1)
    p = np.bincount(replicated.astype(int), minlength=len(k)) / len(replicated)
    return k, p


def folds_check(replicated: np.ndarray | None, observed) -> FoldsCheck | None:
    """The fold-count check, or None when no fold count entered the likelihood."""
    if replicated is None or observed is None or len(replicated) == 0:
        return None
    rep = np.asarray(replicated, dtype=float)
    w = int(round(observed))
    k, p = count_probabilities(rep)
    p_obs = float(p[w]) if w < len(p) else 0.0
    tail = (1.0 - PREDICTIVE_LEVEL) / 2.0
    lo, hi = np.quantile(rep, [tail, 1.0 - tail])
    return FoldsCheck(
        observed=w,
        median=float(np.median(rep)),
        lo=float(lo),
        hi=float(hi),
        p_observed=p_obs,
        p_at_most=float(np.mean(rep <= w)),
        p_at_least=float(np.mean(rep >= w)),
        below_support=float(np.mean(rep < FOLDS_MIN)),
    )
