"""Material of the surface model (Quilliet 2012, sec. 2, eqs. (1)-(5)), in reduced units
R = kappa = 1 internally.

gamma (fvk) = Y2D R^2 / kappa = 12 (1 - nu^2) (R/d)^2, so d/R = sqrt(12 (1 - nu^2) / gamma).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .. import laws


@dataclass(frozen=True)
class Material:
    """Reduced material: ``fvk`` (Foppl-von Karman number gamma) and ``poisson`` (nu).

    Lengths in units of R, energies in units of kappa: Y2D = fvk, kappa = 1.
    """

    fvk: float
    poisson: float

    def __post_init__(self):
        if not (self.fvk > 0 and math.isfinite(self.fvk)):
            raise ValueError(f"fvk must be a positive finite number, got {self.fvk}")
        if not (-1.0 < self.poisson < 1.0):
            raise ValueError(f"poisson must lie in (-1, 1), got {self.poisson}")

    @classmethod
    def from_physical(cls, young_pa: float, thickness_m: float, poisson: float, radius_m: float) -> "Material":
        """From a 3D shell: Y2D = Y3D d, kappa = Y3D d^3 / (12 (1 - nu^2)) (Quilliet 2012, eqs. (2)-(3))."""
        return cls(fvk=float(laws.fvk_from(thickness_m / radius_m, poisson)), poisson=poisson)

    @property
    def stretch_modulus(self) -> float:
        """Y2D in units of kappa / R^2."""
        return self.fvk

    @property
    def bending_modulus(self) -> float:
        return 1.0

    @property
    def d_over_r(self) -> float:
        """d/R = sqrt(12 (1 - nu^2) / gamma) (Quilliet 2012, eq. (5))."""
        return float(laws.d_over_r_from(self.fvk, self.poisson))

    @property
    def thin_shell_valid(self) -> bool:
        """The surface model describes an isotropic thin shell only for 12(1-nu^2)/gamma << 1, nu <= 1/2."""
        return self.poisson <= 0.5 and self.d_over_r < 0.1

    @property
    def landau_pressure(self) -> float:
        """DeltaP_Landau = Y3D (d/R)^2 = sqrt(12 Y2D kappa (1 - nu^2)) / R^2, in kappa / R^3."""
        return math.sqrt(12.0 * self.fvk * (1.0 - self.poisson**2))

    @property
    def surface_tension_eff(self) -> float:
        """gamma_eff = (1 - nu^2) kappa / (2 R^2) (Quilliet 2012, after eq. (6))."""
        return 0.5 * (1.0 - self.poisson**2)

    @property
    def spontaneous_curvature_eff(self) -> float:
        """c0* = (1 + nu) / R (Quilliet 2012, after eq. (6))."""
        return 1.0 + self.poisson

    @property
    def elastic_length(self) -> float:
        """l = R gamma^(-1/4): the length over which bending and stretching balance."""
        return self.fvk ** -0.25

    # Theoretical references (Quilliet 2012, eqs. (7)-(12), secs. 3-5), used for validation and
    # reporting.
    @property
    def buckle1_dv_theory(self) -> float:
        """(DeltaV/V)_buck1 = sqrt(3 (1 - nu)/(1 + nu)) d/R = 6 (1 - nu) gamma^(-1/2) (Quilliet 2012,
        eqs. (8)-(9))."""
        return float(laws.buckle1_volume(self.d_over_r, self.poisson))

    @property
    def buckle1_pressure_theory(self) -> float:
        """DeltaP_c / DeltaP_Landau = 2 / sqrt(3 (1 - nu^2)) (Quilliet 2012, eq. (7))."""
        return float(laws.buckle1_pressure_over_landau(self.poisson))

    def linear_dv_over_v(self, pressure_over_landau: float) -> float:
        """Pre-buckling law DeltaV/V = 3 (1 - nu)/2 (R/d) DeltaP/Y3D = 3(1-nu)/2 (d/R) DeltaP/DeltaP_Landau."""
        return 1.5 * (1.0 - self.poisson) * self.d_over_r * pressure_over_landau


@dataclass(frozen=True)
class PhysicalScale:
    """Converts reduced results to SI for a given shell (Y3D in Pa, d and R in metres)."""

    young_pa: float
    thickness_m: float
    radius_m: float
    poisson: float

    @property
    def bending_modulus_j(self) -> float:
        return self.young_pa * self.thickness_m**3 / (12.0 * (1.0 - self.poisson**2))

    def pressure_pa(self, reduced_pressure: float) -> float:
        """Pressures in kappa / R^3 -> Pa."""
        return reduced_pressure * self.bending_modulus_j / self.radius_m**3

    def energy_j(self, reduced_energy: float) -> float:
        return reduced_energy * self.bending_modulus_j
