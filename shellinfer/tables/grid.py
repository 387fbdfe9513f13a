"""The sweep grid: which (fvk, nu, seed, mesh) runs a lookup table is made of.

Material relations (Quilliet 2012, sec. 2 and eq. (5)): gamma = 12 (1 - nu^2) (R/d)^2, so
d/R = sqrt(12 (1 - nu^2) / gamma).

Mesh rule (the project's; docs/tables.md, "Mesh per fvk"): the rim width and the s-cone size scale
with sqrt(d R) (Quilliet 2012, sec. 4.2 and eq. (12)), so a mesh edge
must be well below sqrt(d R). We take the smallest icosphere, never coarser than the solver's default
level (10,242 vertices), whose area-equivalent edge a is at most ``MAX_EDGE_OVER_SQRT_DR`` = 0.4 of
sqrt(d R) -- i.e. at least 2.5 edges across sqrt(d R) and, with the fold size l = 6.7 sqrt(d R),
at least ~17 edges per s-cone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..laws import FVK_BUCKLE2_MIN, d_over_r_from, fvk_from

from ..errors import InputError

#: Largest admissible mesh edge, in units of sqrt(d R).
MAX_EDGE_OVER_SQRT_DR = 0.4
#: Icosphere vertex counts 10 * 4^k + 2 (k = 3..7), coarse to fine.
ICOSPHERE_VERTICES = tuple(10 * 4**k + 2 for k in range(1, 8))
#: The solver's default mesh (its coarsest production level); tables never go below it.
MIN_TABLE_VERTICES = 10242
#: The paper's threshold below which no second buckling happens (gamma_c,buck2 = 4170): W does not
#: scatter there, so one seed is enough.
FVK_NO_BUCKLE2 = FVK_BUCKLE2_MIN
DEFAULT_POISSON = (-0.8, -0.5, 0.0, 0.3, 0.5)


#: d/R = sqrt(12 (1 - nu^2) / gamma) (Quilliet 2012, eq. (5)); the tables' name for shellinfer.laws'.
d_over_r_from_fvk = d_over_r_from


def fvk_from_d_over_r(d_over_r, poisson):
    """gamma = 12 (1 - nu^2) / (d/R)^2 (shellinfer.laws.fvk_from), inf/NaN without warnings at d/R = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return fvk_from(d_over_r, poisson)


def mesh_edge_over_r(vertices: int) -> float:
    """Area-equivalent edge of an icosphere with ``vertices`` vertices on the unit sphere.

    F = 2 (V - 2) faces tile 4 pi, so an equilateral triangle of side a has area 4 pi / F
    and a = sqrt(16 pi / (sqrt(3) F)).
    """
    faces = 2 * (int(vertices) - 2)
    return math.sqrt(16.0 * math.pi / (math.sqrt(3.0) * faces))


def edge_over_sqrt_dr(vertices: int, fvk: float, poisson: float) -> float:
    """Mesh edge over sqrt(d R) (both in units of R): below ~0.4 for W to mean anything."""
    return mesh_edge_over_r(vertices) / math.sqrt(float(d_over_r_from_fvk(fvk, poisson)))


def mesh_for(fvk: float, poisson: float, max_edge_over_sqrt_dr: float = MAX_EDGE_OVER_SQRT_DR) -> int:
    """Vertex count of the coarsest icosphere (>= 10,242) with edge <= ``max_edge_over_sqrt_dr`` sqrt(d R)."""
    for vertices in ICOSPHERE_VERTICES:
        if vertices < MIN_TABLE_VERTICES:
            continue
        if edge_over_sqrt_dr(vertices, fvk, poisson) <= max_edge_over_sqrt_dr:
            return vertices
    raise InputError(
        f"no icosphere up to {ICOSPHERE_VERTICES[-1]} vertices resolves sqrt(dR) at fvk={fvk:g}, nu={poisson:g}"
    )


@dataclass(frozen=True, order=True)
class RunSpec:
    """One solver run of a sweep: a deflation of the shell (fvk, poisson) on a given mesh and seed."""

    fvk: float
    poisson: float
    seed: int
    vertices: int
    dv_max: float = 0.8

    @property
    def d_over_r(self) -> float:
        return float(d_over_r_from_fvk(self.fvk, self.poisson))

    @property
    def run_id(self) -> str:
        """Stable, file-name-safe identifier (the store's key)."""
        nu = f"{self.poisson:+.3f}".replace("+", "p").replace("-", "m").replace(".", "_")
        dv = f"{self.dv_max:.3f}".replace(".", "_")
        return f"fvk{self.fvk:.5e}_nu{nu}_v{self.vertices}_dv{dv}_s{self.seed}".replace("+", "")

    def as_dict(self) -> dict:
        return {"fvk": self.fvk, "poisson": self.poisson, "seed": self.seed, "vertices": self.vertices,
                "dv_max": self.dv_max}


@dataclass(frozen=True)
class GridSpec:
    """A sweep: fvk log-spaced in [fvk_min, fvk_max] x Poisson ratios x seeds, mesh chosen per point.

    ``seeds`` runs per point where W scatters (fvk >= 4170, where the second buckling exists),
    ``seeds_below_buckle2`` elsewhere. ``vertices`` forces one mesh for every run (tests, coarse
    trial sweeps); ``None`` applies :func:`mesh_for`.
    """

    fvk_min: float = 8e2
    fvk_max: float = 5e5
    n_fvk: int = 12
    poisson: tuple = DEFAULT_POISSON
    seeds: int = 3
    seeds_below_buckle2: int = 1
    vertices: int | None = None
    dv_max: float = 0.8
    first_seed: int = 0
    fvk_values: tuple | None = field(default=None)  # explicit list instead of log spacing

    def __post_init__(self):
        if self.fvk_values is None and not (0 < self.fvk_min <= self.fvk_max):
            raise InputError(f"need 0 < fvk_min <= fvk_max, got {self.fvk_min}, {self.fvk_max}")
        if self.fvk_values is None and self.n_fvk < 1:
            raise InputError("need at least one fvk value")
        for nu in self.poisson:
            if not -1.0 < nu <= 0.5:
                raise InputError(f"Poisson ratio {nu} outside (-1, 0.5] (thin isotropic shells)")
        if self.seeds < 1 or self.seeds_below_buckle2 < 1:
            raise InputError("need at least one seed per point")
        if not 0.0 < self.dv_max < 1.0:
            raise InputError(f"dv_max must be in (0, 1), got {self.dv_max}")

    def fvk_grid(self) -> np.ndarray:
        if self.fvk_values is not None:
            return np.array(sorted(float(f) for f in self.fvk_values))
        if self.n_fvk == 1:
            return np.array([float(self.fvk_min)])
        # Rounded to 4 significant digits so that run ids and table axes are readable and stable.
        raw = np.geomspace(self.fvk_min, self.fvk_max, self.n_fvk)
        return np.array([float(f"{f:.4g}") for f in raw])

    def runs(self) -> list[RunSpec]:
        """Every run of the sweep, cheapest (smallest fvk) first."""
        specs = []
        for fvk in self.fvk_grid():
            n_seeds = self.seeds if fvk >= FVK_NO_BUCKLE2 else self.seeds_below_buckle2
            for nu in self.poisson:
                vertices = self.vertices if self.vertices is not None else mesh_for(fvk, nu)
                for seed in range(self.first_seed, self.first_seed + n_seeds):
                    specs.append(RunSpec(float(fvk), float(nu), int(seed), int(vertices), float(self.dv_max)))
        return specs
