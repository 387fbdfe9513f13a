"""Priors: stated, settable, and restricted to where the forward model is defined."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError
from ..forward import ForwardDomain


@dataclass(frozen=True)
class Priors:
    """Independent priors, then restricted to the forward model's domain.

    - log10(d/R): uniform over ``d_over_r_range`` (None: the forward model's whole validity band);
    - nu: uniform over ``poisson_range`` (default [-0.9, 0.5]; must lie in (-1, 0.5]);
    - DeltaV/V (latent true value): uniform over ``dv_over_v_range``;
    - log10(Y3D / Pa): uniform over ``young_range_pa`` (sampled only when a pressure is given).

    The joint density is uniform in (log10 d/R, nu, DeltaV/V[, log10 Y3D]) over the box intersected
    with the domain gamma_min <= 12 (1 - nu^2) / (d/R)^2 <= gamma_max. That band has the same width in
    log d/R at every nu, so with the default d/R range the marginal prior of nu stays uniform.
    """

    d_over_r_range: tuple | None = None
    poisson_range: tuple = (-0.9, 0.5)
    young_range_pa: tuple = (1.0e3, 1.0e11)
    dv_over_v_range: tuple = (0.0, 0.9)

    def __post_init__(self):
        a, b = self.poisson_range
        if not (-1.0 < a < b <= 0.5):
            raise InputError(f"Poisson-ratio range must satisfy -1 < A < B <= 0.5, got [{a}, {b}]")
        if self.d_over_r_range is not None:
            a, b = self.d_over_r_range
            if not (0 < a < b < 1):
                raise InputError(f"d/R range must satisfy 0 < A < B < 1, got [{a}, {b}]")
        a, b = self.young_range_pa
        if not (0 < a < b and math.isfinite(b)):
            raise InputError(f"Young-modulus range must satisfy 0 < A < B, got [{a}, {b}] Pa")
        a, b = self.dv_over_v_range
        if not (0 <= a < b < 1):
            raise InputError(f"dV/V prior range must satisfy 0 <= A < B < 1, got [{a}, {b}]")

    def effective(self, domain: ForwardDomain) -> "EffectivePriors":
        """Intersect the ranges with the forward model's domain; raise if nothing is left."""
        nu_lo = max(self.poisson_range[0], domain.poisson_min)
        nu_hi = min(self.poisson_range[1], domain.poisson_max)
        if nu_lo >= nu_hi:
            raise InputError(
                f"the nu range [{self.poisson_range[0]}, {self.poisson_range[1]}] lies outside the forward "
                f"model's domain [{domain.poisson_min}, {domain.poisson_max}]"
            )
        band_lo = float(np.min(domain.d_over_r_bounds(np.array([nu_lo, nu_hi, 0.0 if nu_lo < 0 < nu_hi else nu_lo]))[0]))
        band_hi = float(np.max(domain.d_over_r_bounds(np.array([nu_lo, nu_hi, 0.0 if nu_lo < 0 < nu_hi else nu_lo]))[1]))
        x_lo, x_hi = band_lo, band_hi
        if self.d_over_r_range is not None:
            x_lo, x_hi = max(band_lo, self.d_over_r_range[0]), min(band_hi, self.d_over_r_range[1])
            if x_lo >= x_hi:
                raise InputError(
                    f"the d/R range [{self.d_over_r_range[0]}, {self.d_over_r_range[1]}] lies outside the forward "
                    f"model's domain [{band_lo:.3g}, {band_hi:.3g}]"
                )
        dv_hi = min(self.dv_over_v_range[1], domain.dv_over_v_max)
        return EffectivePriors(
            log10_d_over_r=(math.log10(x_lo), math.log10(x_hi)),
            poisson=(nu_lo, nu_hi),
            dv_over_v=(self.dv_over_v_range[0], dv_hi),
            log10_young_pa=(math.log10(self.young_range_pa[0]), math.log10(self.young_range_pa[1])),
            truncated_poisson=(nu_lo, nu_hi) != tuple(self.poisson_range),
            domain=domain,
        )

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class EffectivePriors:
    """Uniform boxes in the sampled coordinates, plus the forward domain they are restricted to."""

    log10_d_over_r: tuple
    poisson: tuple
    dv_over_v: tuple
    log10_young_pa: tuple
    truncated_poisson: bool
    domain: ForwardDomain

    def box(self, with_young: bool) -> np.ndarray:
        rows = [self.log10_d_over_r, self.poisson, self.dv_over_v]
        if with_young:
            rows.append(self.log10_young_pa)
        return np.array(rows, dtype=float)

    def log_prior(self, theta: np.ndarray) -> np.ndarray:
        """0 inside the box and the forward domain, -inf elsewhere (unnormalised), for theta (n, ndim)."""
        box = self.box(theta.shape[1] == 4)
        inside = np.all((theta >= box[:, 0]) & (theta <= box[:, 1]), axis=1)
        inside &= self.domain.contains(10.0 ** theta[:, 0], theta[:, 1])
        return np.where(inside, 0.0, -np.inf)

    def draw(self, rng: np.random.Generator, n: int, with_young: bool) -> np.ndarray:
        """n independent prior draws (rejection from the box)."""
        box = self.box(with_young)
        out = np.empty((0, box.shape[0]))
        for _ in range(100):
            cand = rng.uniform(box[:, 0], box[:, 1], size=(max(2 * n, 256), box.shape[0]))
            cand = cand[np.isfinite(self.log_prior(cand))]
            out = np.vstack([out, cand])
            if len(out) >= n:
                return out[:n]
        raise InputError("the prior box and the forward model's domain barely overlap; widen the ranges")

    def to_dict(self) -> dict:
        return {
            "log10_d_over_r": list(self.log10_d_over_r),
            "poisson": list(self.poisson),
            "dv_over_v": list(self.dv_over_v),
            "log10_young_pa": list(self.log10_young_pa),
            "poisson_truncated_to_forward_domain": self.truncated_poisson,
            "restricted_to_fvk": [self.domain.fvk_min, self.domain.fvk_max],
        }
