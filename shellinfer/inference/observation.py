"""What was observed on one capsule, validated once at the boundary."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ..conventions import FOLDS_MIN
from ..errors import InputError

STATES = ("spherical", "axisymmetric", "polygonal")

#: sd assumed for DeltaV/V when a value is given without one (recorded in every result).
DEFAULT_DV_SD = 0.03


def _positive(name, value):
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive number, got {value}")


def _check_folds(folds) -> None:
    """W is a count of s-cones: 0 (not polygonal) or a whole number >= FOLDS_MIN."""
    if folds is None:
        return
    if not math.isfinite(folds) or folds != round(folds):
        raise InputError(f"fold count W must be a whole number (0, or >= {FOLDS_MIN}), got {folds:g}; "
                         "for several capsules analyse them together (shellinfer analyse IMAGE...)")
    if folds < 0 or 0 < folds < FOLDS_MIN:
        raise InputError(f"fold count W must be 0 (not polygonal) or >= {FOLDS_MIN} (a polygonal depression "
                         f"has at least {FOLDS_MIN} s-cones), got {folds:g}")


@dataclass(frozen=True)
class Observation:
    """One capsule's data.

    folds: observed fold count W: 0 ("not polygonal") or an integer >= FOLDS_MIN (3); a mean over
    several capsules is not one capsule's count (invert a batch jointly instead:
    :func:`shellinfer.inference.batch.infer_batch`). folds_sd: its measurement sd (None: an exact count).
    dv_over_v, dv_over_v_sd: relative volume change and its sd (None: not measured).
    state: 'spherical', 'axisymmetric', 'polygonal' or None (then W > 0 implies polygonal and
    W = 0 means "not polygonal").
    radius_um, radius_sd_um: capsule radius R (micrometres) and its sd, for the thickness d = (d/R) R.
    pressure_pa, pressure_sd_pa: DeltaP = P_ext - P_int (Pa) and its sd, which identifies Y3D.
    """

    folds: float | None = None
    folds_sd: float | None = None
    dv_over_v: float | None = None
    dv_over_v_sd: float | None = None
    state: str | None = None
    radius_um: float | None = None
    radius_sd_um: float | None = None
    pressure_pa: float | None = None
    pressure_sd_pa: float | None = None

    def __post_init__(self):
        _check_folds(self.folds)
        _positive("folds sd", self.folds_sd)
        if self.dv_over_v is not None and not (math.isfinite(self.dv_over_v) and 0 <= self.dv_over_v < 1):
            raise InputError(f"dV/V must lie in [0, 1), got {self.dv_over_v}")
        _positive("dV/V sd", self.dv_over_v_sd)
        if self.dv_over_v_sd is not None and self.dv_over_v is None:
            raise InputError("a dV/V sd was given without a dV/V value")
        if self.state is not None and self.state not in STATES:
            raise InputError(f"state must be one of {', '.join(STATES)}, got {self.state!r}")
        if self.state in ("spherical", "axisymmetric") and self.folds:
            raise InputError(f"a {self.state} capsule has no folds, but W = {self.folds:g} was given")
        if self.state is None and self.folds is None:
            raise InputError("nothing to invert: give a fold count W and/or a state")
        _positive("radius", self.radius_um)
        _positive("radius sd", self.radius_sd_um)
        if self.radius_sd_um is not None and self.radius_um is None:
            raise InputError("a radius sd was given without a radius")
        _positive("pressure", self.pressure_pa)
        _positive("pressure sd", self.pressure_sd_pa)
        if (self.pressure_pa is None) != (self.pressure_sd_pa is None):
            raise InputError("a pressure needs its sd (--pressure-pa P --pressure-sd-pa S)")

    @property
    def effective_state(self) -> str:
        """The state the likelihood uses: given, or implied by W ('not_polygonal' for W = 0)."""
        if self.state is not None:
            return self.state
        return "polygonal" if self.folds and self.folds > 0 else "not_polygonal"

    @property
    def uses_folds(self) -> bool:
        return self.folds is not None and self.effective_state == "polygonal"

    @property
    def has_pressure(self) -> bool:
        return self.pressure_pa is not None

    @property
    def dv_sd_used(self) -> float | None:
        if self.dv_over_v is None:
            return None
        return self.dv_over_v_sd if self.dv_over_v_sd is not None else DEFAULT_DV_SD

    def to_dict(self) -> dict:
        out = asdict(self)
        out["effective_state"] = self.effective_state
        out["dv_over_v_sd_used"] = self.dv_sd_used
        return out
