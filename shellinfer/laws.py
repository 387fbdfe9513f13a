"""The paper's laws and the project's conversions, each defined once (Quilliet 2012).

Used alike by the forward solver (``shellinfer.solver``: theory values of a run, W_deflated), the
tables (``shellinfer.tables``: grid, law fits), the inference (``shellinfer.forward``: the 'laws'
and 'resolved' forward models) and the reports. Beside the paper's laws, the solver's fold count on
locally refined meshes (RESOLVED_FOLDS: not the paper's W law). Vectorised numpy: every function broadcasts its arguments.
"""

from __future__ import annotations

import numpy as np

#: DeltaV/V window of the paper's fold law W_deflated (Quilliet 2012, sec. 4.2, fig. 9): W is
#: averaged over the polygonal states of 0.53 <= DeltaV/V <= 0.76.
FOLDS_WINDOW = (0.53, 0.76)

#: W_deflated = FOLDS_PREFACTOR (d/R)^FOLDS_EXPONENT (Quilliet 2012, sec. 4.2, fig. 9).
FOLDS_PREFACTOR, FOLDS_EXPONENT = 0.940, -0.5

#: Below this gamma the paper finds no second (polygonal) buckling (Quilliet 2012, eq. (10)).
FVK_BUCKLE2_MIN = 4170.0

#: The fold count of shellinfer's own solver on locally refined meshes (docs/resolved_w.md, "In
#: short"): (gamma, nu, DeltaV/V, W of the lowest stable state found on the finest level, that
#: state's relative energy change under its last refinement).
RESOLVED_FOLDS = ((1.49e4, 0.5, 0.6, 4, 0.0035), (6.06e4, 0.5, 0.6, 4, 0.0155), (2e5, 0.5, 0.6, 4, 0.0276))
#: W of the 'resolved' forward model: the check points' mean (the same W at every gamma measured).
RESOLVED_FOLDS_MEAN = float(sum(p[3] for p in RESOLVED_FOLDS) / len(RESOLVED_FOLDS))
#: The gamma range the check points span (the 'resolved' model assumes the same W outside it).
RESOLVED_FVK_RANGE = (min(p[0] for p in RESOLVED_FOLDS), max(p[0] for p in RESOLVED_FOLDS))
#: The W(d/R) exponent the check points allow: the same W at each, known to half a fold (an integer
#: count), over their span of d/R (d/R ~ gamma^-1/2): |b| <= ln((W + 1/2) / (W - 1/2)) / ln(d/R span).
RESOLVED_FOLDS_EXPONENT_TOLERANCE = float(
    np.log((RESOLVED_FOLDS_MEAN + 0.5) / (RESOLVED_FOLDS_MEAN - 0.5))
    / (0.5 * np.log(RESOLVED_FVK_RANGE[1] / RESOLVED_FVK_RANGE[0])))


def folds_deflated_stats(folds) -> tuple[float, float]:
    """(mean, sd) of the fold counts of the polygonal states inside FOLDS_WINDOW: W_deflated and its
    scatter (sample sd, ddof = 1; NaN for fewer than two states). The caller selects the states."""
    w = np.asarray(folds, dtype=float)
    if w.size == 0:
        return float("nan"), float("nan")
    return float(w.mean()), float(w.std(ddof=1)) if w.size > 1 else float("nan")


def fvk_from(d_over_r, poisson):
    """Foppl-von Karman number gamma = 12 (1 - nu^2) (R/d)^2 (Quilliet 2012, sec. 2, with eq. (5))."""
    return 12.0 * (1.0 - np.asarray(poisson, dtype=float) ** 2) / np.asarray(d_over_r, dtype=float) ** 2


def d_over_r_from(fvk, poisson):
    """d/R = sqrt(12 (1 - nu^2) / gamma) (Quilliet 2012, eq. (5))."""
    return np.sqrt(12.0 * (1.0 - np.asarray(poisson, dtype=float) ** 2) / np.asarray(fvk, dtype=float))


# --- The published laws ------------------------------------------------------------------------


def buckle1_volume(d_over_r, poisson):
    """First (sphere -> bowl) buckling volume, Quilliet 2012, eq. (8):
    (DeltaV/V)_buck1 = sqrt(3 (1 - nu) / (1 + nu)) d/R."""
    nu = np.asarray(poisson, dtype=float)
    return np.sqrt(3.0 * (1.0 - nu) / (1.0 + nu)) * np.asarray(d_over_r, dtype=float)


def buckle2_volume(d_over_r, poisson):
    """Second (bowl -> polygonal) buckling volume, Quilliet 2012, eqs. (11) and (10):
    (DeltaV/V)_buck2 = 571 ((d/R) / sqrt(1 - nu^2))^2.17 (= 8470 gamma^-1.085).
    Values above 1 mean no polygonal depression (gamma < 4170)."""
    nu = np.asarray(poisson, dtype=float)
    return 571.0 * (np.asarray(d_over_r, dtype=float) / np.sqrt(1.0 - nu**2)) ** 2.17


def folds_deflated(d_over_r):
    """Fold count when deeply deflated (0.53 <= DeltaV/V <= 0.76), Quilliet 2012, sec. 4.2, fig. 9
    (and eq. (12)):
    W_deflated = 0.940 (d/R)^-1/2, i.e. fold size 2 pi R / W = 6.7 sqrt(d R)."""
    return FOLDS_PREFACTOR * np.asarray(d_over_r, dtype=float) ** FOLDS_EXPONENT


def pressure_prebuckling_over_landau(d_over_r, poisson, dv_over_v):
    """Linear pre-buckling response (Quilliet 2012, sec. 3.2, the unnumbered equation before eq. (8),
    after Knoche 2011):
    DeltaV/V = 3 (1 - nu)/2 (R/d) DeltaP/Y3D  =>  DeltaP/DeltaP_Landau = 2 (DeltaV/V) / (3 (1 - nu) d/R).
    At the buckling volume it equals the Hutchinson pressure 2 / sqrt(3 (1 - nu^2))."""
    nu = np.asarray(poisson, dtype=float)
    return 2.0 * np.asarray(dv_over_v, dtype=float) / (3.0 * (1.0 - nu) * np.asarray(d_over_r, dtype=float))


def pressure_min_over_landau(d_over_r, poisson):
    """Post-buckling pressure minimum, paper master curve (Quilliet 2012, sec. 5, fig. 11):
    DeltaP_min / Y3D (1 - nu^2)^0.773 = 0.75 (d/R)^2.5  =>  DeltaP_min/DeltaP_Landau = 0.75 (d/R)^0.5 (1 - nu^2)^-0.773."""
    nu = np.asarray(poisson, dtype=float)
    return 0.75 * np.sqrt(np.asarray(d_over_r, dtype=float)) * (1.0 - nu**2) ** -0.773


def buckle1_pressure_over_landau(poisson):
    """Classical (Hutchinson) buckling pressure of a perfect sphere, Quilliet 2012, eq. (7):
    DeltaP_c / DeltaP_Landau = 2 / sqrt(3 (1 - nu^2))."""
    return 2.0 / np.sqrt(3.0 * (1.0 - np.asarray(poisson, dtype=float) ** 2))
