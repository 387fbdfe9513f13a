"""Forward models: from (d/R, nu, dV/V) to what a micrograph and a pressure gauge show.

A forward model predicts, for a single-depression capsule of relative thickness d/R and Poisson
ratio nu deflated to DeltaV/V:

- the fold count W (mean and scatter),
- the probabilities of the three shape states (spherical, axisymmetric bowl, polygonal),
- the pressure difference in units of DeltaP_Landau = Y3D (d/R)^2, with its relative model sd,
- whether (d/R, nu) lies inside the range where the model is defined (``valid``).

All inputs broadcast against each other; the sampler calls ``predict`` once per step for every
walker at the same time, so everything here is plain vectorised numpy.

Three implementations:

- :class:`LawsForward`: the published laws of Quilliet, Eur. Phys. J. E 35, 48 (2012), eqs. (7)-(12)
  and secs. 3-5. They need no tables.
- :class:`ResolvedForward` (the default): the same laws, but the fold count shellinfer's solver
  gives on locally refined meshes (docs/resolved_w.md): W independent of d/R, so W carries no
  thickness information.
- :class:`TablesForward`: wraps the lookup tables of ``shellinfer.tables`` (issue 4) behind the
  same protocol; :func:`make_forward` returns it for ``--forward tables``.

The CLI default is :data:`DEFAULT_FORWARD` below.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.special import ndtr

from .errors import InputError, TableError
# The laws live in shellinfer.laws (one definition each); re-exported here, where the 'laws'
# forward model uses them.
from .laws import (  # noqa: F401 (re-exported)
    FOLDS_WINDOW,
    RESOLVED_FOLDS,
    RESOLVED_FOLDS_MEAN,
    RESOLVED_FVK_RANGE,
    buckle1_volume,
    buckle2_volume,
    d_over_r_from,
    folds_deflated,
    fvk_from,
    pressure_min_over_landau,
    pressure_prebuckling_over_landau,
)

log = logging.getLogger(__name__)

#: The forward model `shellinfer infer/analyse` use when ``--forward`` is not given: the fold count
#: of the solver on locally refined meshes (issue 23, docs/resolved_w.md: W 4 at every thickness
#: checked, where the paper's law predicts 6.0-11.5), not the paper's law ('laws' on request).
DEFAULT_FORWARD = "resolved"

FORWARD_CHOICES = ("laws", "resolved", "tables")


@dataclass(frozen=True)
class ForwardPrediction:
    """Predicted observables, each an array of the broadcast input shape.

    folds_mean, folds_sd: fold count W expected for a polygonal capsule and its scatter (counts).
    p_spherical, p_axisymmetric, p_polygonal: state probabilities (sum to 1).
    pressure_over_landau: DeltaP / (Y3D (d/R)^2); pressure_rel_sd: its relative model sd.
    valid: True where (d/R, nu, dV/V) is inside the model's range.
    """

    folds_mean: np.ndarray
    folds_sd: np.ndarray
    p_spherical: np.ndarray
    p_axisymmetric: np.ndarray
    p_polygonal: np.ndarray
    pressure_over_landau: np.ndarray
    pressure_rel_sd: np.ndarray
    valid: np.ndarray


@runtime_checkable
class ForwardModel(Protocol):
    """What the inference needs from a forward model."""

    name: str
    version: str

    def predict(self, d_over_r, poisson, dv_over_v) -> ForwardPrediction: ...

    def describe(self) -> str: ...

    def domain(self) -> "ForwardDomain": ...


@dataclass(frozen=True)
class ForwardDomain:
    """Where a forward model is defined: a box in nu and a band in fvk = 12 (1 - nu^2) / (d/R)^2.

    The d/R range at a given nu is [sqrt(12 (1 - nu^2) / fvk_max), sqrt(12 (1 - nu^2) / fvk_min)];
    its width in log d/R does not depend on nu.
    """

    fvk_min: float
    fvk_max: float
    poisson_min: float
    poisson_max: float
    dv_over_v_max: float

    def d_over_r_bounds(self, poisson):
        """(lower, upper) d/R bounds at the given nu (arrays broadcast like ``poisson``)."""
        return d_over_r_from(self.fvk_max, poisson), d_over_r_from(self.fvk_min, poisson)

    def contains(self, d_over_r, poisson):
        d_over_r = np.asarray(d_over_r, dtype=float)
        poisson = np.asarray(poisson, dtype=float)
        inside_nu = (poisson >= self.poisson_min) & (poisson <= self.poisson_max)
        with np.errstate(invalid="ignore", divide="ignore"):
            fvk = fvk_from(d_over_r, poisson)
        return inside_nu & (d_over_r > 0) & (fvk >= self.fvk_min) & (fvk <= self.fvk_max)


@dataclass(frozen=True)
class LawsForward:
    """The paper's published laws as a forward model (no simulation, no tables).

    Laws (Quilliet 2012, eqs. (7)-(12), secs. 3-5):

    - first buckling at (DeltaV/V)_1 = sqrt(3 (1 - nu)/(1 + nu)) d/R (checked for nu in [-0.8, 0.5]);
    - second buckling at (DeltaV/V)_2 = 571 ((d/R)/sqrt(1 - nu^2))^2.17 (none for gamma < 4170);
    - W = 0.940 (d/R)^-1/2 for 0.53 <= DeltaV/V <= 0.76, with scatter ``folds_scatter`` (typical +-1);
    - pressure: pre-buckling linear law up to the Hutchinson pressure 2/sqrt(3 (1 - nu^2)) DeltaP_Landau,
      after buckling the master curve 0.75 (d/R)^0.5 (1 - nu^2)^-0.773 DeltaP_Landau (d/R >= 0.014).

    Choices made here, not in the paper (stated in ``describe()``):

    - the state thresholds are smoothed: P(buckled) = Phi(ln((DeltaV/V) / (DeltaV/V)_1) / width1),
      P(polygonal | buckled) = Phi(ln((DeltaV/V) / (DeltaV/V)_2) / width2) (log-normal threshold scatter);
    - outside 0.53 <= DeltaV/V <= 0.76 the W law is extrapolated with a widened scatter
      sd = sqrt(folds_scatter^2 + (W * distance)^2), distance = how far DeltaV/V lies outside the range;
    - after buckling the pressure is the master-curve minimum with relative sd ``plateau_rel_sd``
      (the paper's ~15 % plateau variation); for d/R < 0.014 the pressure rises again after the drop
      by an amount the paper does not give: the relative sd is widened to ``thin_rel_sd`` there;
    - pre-buckling pressure relative sd ``prebuckling_rel_sd``;
    - across the smooth transition the pressure mean/sd are the moments of the pre/post mixture.

    Domain (``valid``): gamma in [800, 4.7e5] (the paper's simulated range), nu in [-0.95, 0.5]
    (the paper checked -0.8 .. 0.5; below -0.8 is an extrapolation of smooth laws),
    DeltaV/V in [0, 0.9] (self-contact near 0.9).
    """

    folds_scatter: float = 1.0
    buckle1_width: float = 0.10
    buckle2_width: float = 0.20
    prebuckling_rel_sd: float = 0.05
    plateau_rel_sd: float = 0.15
    thin_rel_sd: float = 0.50
    folds_range: tuple = FOLDS_WINDOW
    fvk_min: float = 8.0e2
    fvk_max: float = 4.7e5
    poisson_min: float = -0.95
    poisson_max: float = 0.5
    dv_over_v_max: float = 0.9
    name: str = field(default="laws", init=False)
    version: str = field(default="quilliet2012-laws/1", init=False)

    def domain(self) -> ForwardDomain:
        return ForwardDomain(self.fvk_min, self.fvk_max, self.poisson_min, self.poisson_max, self.dv_over_v_max)

    @property
    def folds_window(self):
        """The DeltaV/V range the fold law was fitted over (outside it: extrapolated, scatter widened)."""
        return self.folds_range

    def state_probabilities(self, d_over_r, poisson, dv_over_v):
        """(p_spherical, p_axisymmetric, p_polygonal) through the two smoothed thresholds.

        When the second threshold lies below the first (thinnest shells) the sphere goes straight to
        the polygonal state at first buckling, as the paper observes."""
        v = np.clip(np.asarray(dv_over_v, dtype=float), 1e-12, None)
        with np.errstate(divide="ignore", invalid="ignore"):
            p_buckled = ndtr(np.log(v / buckle1_volume(d_over_r, poisson)) / self.buckle1_width)
            p_poly_given = ndtr(np.log(v / buckle2_volume(d_over_r, poisson)) / self.buckle2_width)
        p_buckled = np.nan_to_num(p_buckled, nan=0.0)
        p_poly_given = np.nan_to_num(p_poly_given, nan=0.0)
        return 1.0 - p_buckled, p_buckled * (1.0 - p_poly_given), p_buckled * p_poly_given

    def predict(self, d_over_r, poisson, dv_over_v) -> ForwardPrediction:
        x, nu, v = np.broadcast_arrays(
            np.asarray(d_over_r, dtype=float), np.asarray(poisson, dtype=float), np.asarray(dv_over_v, dtype=float)
        )
        valid = self.domain().contains(x, nu) & (v >= 0) & (v <= self.dv_over_v_max)
        # Evaluate the laws only at admissible points so that nu = -1 or d/R <= 0 give no warnings.
        xs = np.where(valid, x, 0.01)
        nus = np.where(valid, nu, 0.0)
        vs = np.where(valid, v, 0.5)

        folds = folds_deflated(xs)
        lo, hi = self.folds_range
        distance = np.maximum(lo - vs, 0.0) + np.maximum(vs - hi, 0.0)
        folds_sd = np.sqrt(self.folds_scatter**2 + (folds * distance) ** 2)

        p_sph, p_axi, p_pol = self.state_probabilities(xs, nus, vs)
        p_buckled = p_axi + p_pol

        pre = pressure_prebuckling_over_landau(xs, nus, vs)
        post = pressure_min_over_landau(xs, nus)
        post_rel = np.where(xs >= 0.014, self.plateau_rel_sd, self.thin_rel_sd)
        mean = p_sph * pre + p_buckled * post
        second = p_sph * pre**2 * (1.0 + self.prebuckling_rel_sd**2) + p_buckled * post**2 * (1.0 + post_rel**2)
        spread = np.sqrt(np.maximum(second - mean**2, 0.0))
        rel_sd = np.where(mean > 0, spread / np.where(mean > 0, mean, 1.0), self.prebuckling_rel_sd)  # mean = 0 only at dV/V = 0

        return ForwardPrediction(
            folds_mean=folds,
            folds_sd=folds_sd,
            p_spherical=p_sph,
            p_axisymmetric=p_axi,
            p_polygonal=p_pol,
            pressure_over_landau=mean,
            pressure_rel_sd=rel_sd,
            valid=valid,
        )

    def describe(self) -> str:
        lo, hi = self.folds_range
        return (
            f"Published laws of Quilliet, Eur. Phys. J. E 35, 48 (2012) (forward model '{self.name}', "
            f"version {self.version}). First buckling at DeltaV/V = sqrt(3(1-nu)/(1+nu)) d/R and second "
            f"buckling at 571 ((d/R)/sqrt(1-nu^2))^2.17 (none for gamma < 4170), each smoothed with a "
            f"log-normal threshold scatter of {self.buckle1_width:g} and {self.buckle2_width:g}; fold count "
            f"W = 0.940 (d/R)^-1/2 with sd {self.folds_scatter:g} for {lo:g} <= DeltaV/V <= {hi:g}, "
            f"extrapolated outside that range with an sd widened by W times the distance in DeltaV/V; "
            f"pressure: linear pre-buckling law up to 2/sqrt(3(1-nu^2)) DeltaP_Landau "
            f"(relative sd {self.prebuckling_rel_sd:g}), then the master curve DeltaP_min = 0.75 "
            f"(d/R)^0.5 (1-nu^2)^-0.773 DeltaP_Landau (relative sd {self.plateau_rel_sd:g} for d/R >= 0.014, "
            f"{self.thin_rel_sd:g} below, where the paper only gives the minimum). Defined for gamma in "
            f"[{self.fvk_min:g}, {self.fvk_max:g}], nu in [{self.poisson_min:g}, {self.poisson_max:g}] "
            f"(the paper checked nu in [-0.8, 0.5]) and DeltaV/V in [0, {self.dv_over_v_max:g}]."
        )


@dataclass(frozen=True)
class ResolvedForward(LawsForward):
    """The paper's laws with the fold count of shellinfer's solver on locally refined meshes.

    At nu 0.5 and DeltaV/V 0.6 the lowest stable state found on meshes refined at the rim and the
    s-cones is W = 4 at every gamma of laws.RESOLVED_FOLDS (docs/resolved_w.md), where the paper's
    W = 0.940 (d/R)^-1/2 gives 6.0, 8.5 and 11.5. Here W has the mean RESOLVED_FOLDS_MEAN with sd
    ``folds_scatter`` at every (d/R, nu, DeltaV/V): the W likelihood is one constant, so the fold
    count tells nothing of the thickness, which comes from the state (the buckling volumes), the
    pressure and the prior. Not widened with DeltaV/V as the laws' is: the true DeltaV/V is sampled,
    and a scatter that grew with it would let W pull DeltaV/V, and through the buckling thresholds
    d/R; the refined deflation at gamma 1.49e4 (docs/resolved_w.md, part (b)) has W 4-5 from
    DeltaV/V 0.12 and 4 from 0.2 to 0.61. Buckling and pressure as LawsForward. Measured for gamma in
    RESOLVED_FVK_RANGE at nu 0.5 only; assumed elsewhere (a scatter widened with the distance in gamma
    would make W spuriously informative the same way)."""

    name: str = field(default="resolved", init=False)
    version: str = field(default="resolved-w/2", init=False)

    @property
    def folds_window(self):
        """No DeltaV/V window: W is the same at every depth (LawsForward.folds_window)."""
        return None

    def predict(self, d_over_r, poisson, dv_over_v) -> ForwardPrediction:
        pred = super().predict(d_over_r, poisson, dv_over_v)
        shape = pred.valid.shape
        return replace(pred, folds_mean=np.full(shape, RESOLVED_FOLDS_MEAN), folds_sd=np.full(shape, self.folds_scatter))

    def describe(self) -> str:
        points = "; ".join(f"W {w} at gamma {g:g}, nu {nu:g}, DeltaV/V {dv:g}" for g, nu, dv, w, _ in RESOLVED_FOLDS)
        lo, hi = RESOLVED_FVK_RANGE
        return (f"{super().describe()} Except the fold count: shellinfer's solver on locally refined meshes "
                f"({points}; docs/resolved_w.md) in place of the paper's law: W = {RESOLVED_FOLDS_MEAN:g} with "
                f"sd {self.folds_scatter:g} at every d/R, nu and DeltaV/V, so that W carries no information on "
                f"d/R; measured for gamma in [{lo:g}, {hi:g}] at nu 0.5, assumed elsewhere.")


# --- Lookup tables (issue 4) ------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TablesForward:
    """The solver's lookup tables (``shellinfer.tables.Table``) behind the :class:`ForwardModel` protocol.

    ``table`` is anything with ``interpolate(d_over_r, poisson, dv_over_v) -> dict`` (keys folds_mean,
    folds_sd, pressure_over_landau, p_spherical, p_axisymmetric, p_polygonal, p_multi, in_range),
    ``coverage`` (fvk_min, fvk_max, poisson list, dv_over_v_max), ``version`` and ``describe()``.

    Choices made here (stated in ``describe()``):

    - the tables give p_multi (several dimples, a failure of the numerical protocol); an observed
      single-depression capsule is compared with the three single-depression states renormalised
      by 1 - p_multi;
    - folds_sd is floored at ``folds_sd_floor`` (the paper's minimum error bar, 0.5);
    - the tables carry no pressure scatter: a relative sd ``pressure_rel_sd`` is assumed;
    - ``valid`` is the table's ``in_range`` (no extrapolation, holes in the coverage excluded).
    """

    table: object
    folds_sd_floor: float = 0.5
    pressure_rel_sd: float = 0.15
    name: str = field(default="tables", init=False)

    @property
    def version(self) -> str:
        return str(getattr(self.table, "version", "unknown"))

    def domain(self) -> ForwardDomain:
        c = self.table.coverage
        nu = np.asarray(c["poisson"], dtype=float)
        return ForwardDomain(float(c["fvk_min"]), float(c["fvk_max"]), float(nu.min()), float(nu.max()), float(c["dv_over_v_max"]))

    def predict(self, d_over_r, poisson, dv_over_v) -> ForwardPrediction:
        out = self.table.interpolate(d_over_r, poisson, dv_over_v)
        valid = np.asarray(out["in_range"], dtype=bool)
        p_sph, p_axi, p_pol = (np.nan_to_num(np.asarray(out[k], dtype=float)) for k in ("p_spherical", "p_axisymmetric", "p_polygonal"))
        single = p_sph + p_axi + p_pol
        valid = valid & (single > 1e-9)
        norm = np.where(valid, single, 1.0)
        folds = np.asarray(out["folds_mean"], dtype=float)
        # W is conditional on a polygonal dimple: NaN only where no surrounding node is polygonal,
        # i.e. where p_polygonal = 0 and the state term already excludes the point.
        has_folds = np.isfinite(folds)
        folds_sd = np.where(has_folds, np.fmax(np.nan_to_num(np.asarray(out["folds_sd"], dtype=float)), self.folds_sd_floor), 1.0)
        pol = np.asarray(out["pressure_over_landau"], dtype=float)
        valid = valid & np.isfinite(pol) & (pol > 0)
        return ForwardPrediction(
            folds_mean=np.where(has_folds, folds, 0.0),
            folds_sd=folds_sd,
            p_spherical=p_sph / norm,
            p_axisymmetric=p_axi / norm,
            p_polygonal=p_pol / norm,
            pressure_over_landau=np.where(valid, pol, 1.0),
            pressure_rel_sd=np.full(valid.shape, self.pressure_rel_sd),
            valid=valid,
        )

    def describe(self) -> str:
        desc = getattr(self.table, "describe", None)
        text = desc() if callable(desc) else "lookup tables interpolated in (log fvk, nu, dV/V)"
        path = getattr(self.table, "path", None)
        if path is not None:  # a report names the table's file, not where it lies on this machine
            text = text.replace(str(path), os.path.basename(str(path)))
        return (
            f"Lookup tables of the shellinfer solver (forward model '{self.name}', version {self.version}), "
            f"multilinear interpolation, no extrapolation. State probabilities renormalised over the three "
            f"single-depression states; W sd floored at {self.folds_sd_floor:g}; pressure relative sd "
            f"{self.pressure_rel_sd:g} assumed. {text}"
        )


def make_forward(name: str | None = None, table_path=None) -> ForwardModel:
    """The forward model called ``name`` ('laws', 'resolved' or 'tables'; None: :data:`DEFAULT_FORWARD`).

    ``table_path``: a table manifest or folder for 'tables' (None: the shipped table). Raises
    TableError when the tables are asked for but not available, InputError for unknown names."""
    name = name or DEFAULT_FORWARD
    if name == "laws":
        return LawsForward()
    if name == "resolved":
        return ResolvedForward()
    if name == "tables":
        try:
            from .tables import load_table  # issue 4
        except ImportError as exc:
            raise TableError(f"the lookup-table forward model is not available ({exc}); use --forward {DEFAULT_FORWARD} "
                             "(the default) or laws") from None
        return TablesForward(load_table(table_path))
    raise InputError(f"unknown forward model {name!r}; choose one of {', '.join(FORWARD_CHOICES)}")
