"""Fit the paper's master curves (Quilliet 2012) to a table's runs and draw one figure per law.

Laws (Quilliet 2012, secs. 3-5), with gamma = fvk, d/R = sqrt(12 (1 - nu^2) / gamma):

- folds: W_deflated = A (d/R)^b; paper A = 0.940 at b = -1/2 (sec. 4.2, fig. 9).
- first buckling volume: (DeltaV/V)_buck1 = sqrt(3 (1 - nu)/(1 + nu)) d/R (eq. (8));
  reported as the median over runs of measured / theory.
- first buckling pressure: DeltaP_c / DeltaP_Landau = 2 [3 (1 - nu^2)]^(-1/2) (eq. (7)).
- second buckling volume: (DeltaV/V)_buck2 = A gamma^b, paper A = 8470, b = -1.085
  (eq. (10)); only runs with gamma >= 4170 (the paper's range) whose wrinkles
  appear on an existing axisymmetric bowl.
- pressure master curve: DeltaP_min/Y3D (1 - nu^2)^x = a (d/R)^c for d/R >= 0.014; paper x = 0.773,
  a = 0.75, c = 2.5. With DeltaP_min/Y3D = (DeltaP_min/DeltaP_Landau) (d/R)^2.

Every fit is ordinary least squares on logarithms, as in the paper.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..laws import (FOLDS_EXPONENT, FOLDS_PREFACTOR, FOLDS_WINDOW, RESOLVED_FOLDS_EXPONENT_TOLERANCE, buckle1_volume,
                    folds_deflated)
from .grid import FVK_NO_BUCKLE2
from .store import atomic_write_bytes, jsonable

log = logging.getLogger(__name__)

PAPER = {
    "folds_prefactor": FOLDS_PREFACTOR, "folds_exponent": FOLDS_EXPONENT,
    "buckle1_ratio": 1.0,
    "buckle2_prefactor": 8470.0, "buckle2_exponent": -1.085, "buckle2_fvk_min": FVK_NO_BUCKLE2,
    "pressure_min_prefactor": 0.75, "pressure_min_exponent": 2.5, "pressure_min_nu_exponent": 0.773,
    "pressure_min_d_over_r_min": 0.014,
}
#: Acceptance of the shipped table (issue 4): against the paper's laws, and for W also against the
#: solver's own fold count on locally refined meshes (issue 23: the same W at every d/R checked,
#: laws.RESOLVED_FOLDS), which the tables, on uniform meshes, should reproduce.
CHECKS = {  # check: (the fit it reads, accepted range)
    "folds_exponent": ("folds_exponent", (-0.65, -0.35)),
    "folds_exponent_refined": ("folds_exponent",
                               (-RESOLVED_FOLDS_EXPONENT_TOLERANCE, RESOLVED_FOLDS_EXPONENT_TOLERANCE)),
    "folds_prefactor_fixed_exponent": ("folds_prefactor_fixed_exponent", (FOLDS_PREFACTOR * 0.75, FOLDS_PREFACTOR * 1.25)),
    "buckle1_ratio_median": ("buckle1_ratio_median", (0.8, 1.2)),
}


#: (DeltaV/V)_buck1 = sqrt(3 (1 - nu)/(1 + nu)) d/R (shellinfer.laws.buckle1_volume).
buckle1_theory = buckle1_volume


def hutchinson_over_landau(poisson):
    """DeltaP_c / DeltaP_Landau = 2 / sqrt(3 (1 - nu^2))."""
    return 2.0 / np.sqrt(3.0 * (1.0 - np.asarray(poisson, float) ** 2))


def _loglog_fit(x, y):
    """(prefactor, exponent, n) of y = A x^b by least squares on logs; None where < 2 distinct x."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 2 or np.unique(x[ok]).size < 2:
        return None, None, int(ok.sum())
    b, log_a = np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)
    return float(math.exp(log_a)), float(b), int(ok.sum())


def _fixed_exponent_prefactor(x, y, exponent):
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if not ok.any():
        return None, 0
    return float(np.exp(np.mean(np.log(y[ok]) - exponent * np.log(x[ok])))), int(ok.sum())


def fit_laws(runs: pd.DataFrame) -> dict:
    """The laws' parameters from a table's per-run frame (``Table.runs``)."""
    out: dict = {}
    d, nu, fvk = (runs[c].to_numpy(float) for c in ("d_over_r", "poisson", "fvk"))

    w = runs["folds_deflated"].to_numpy(float)
    out["folds_prefactor"], out["folds_exponent"], out["folds_runs"] = _loglog_fit(d, w)
    out["folds_prefactor_fixed_exponent"], _ = _fixed_exponent_prefactor(d, w, -0.5)
    # How far the mesh resolved the W window of the runs fitted (assemble: a run is used up to its
    # first state with folded faces, recorded from solver 0.7.2): fold-free through 0.76, cut
    # inside the window, or not recorded (older solvers; used whole).
    lo, hi = FOLDS_WINDOW
    cut = (runs["folded_from_dv_over_v"].to_numpy(float) if "folded_from_dv_over_v" in runs.columns
           else np.full(len(runs), np.nan))
    has_w = np.isfinite(w)
    out["folds_runs_fold_free"] = int((has_w & (cut > hi)).sum())
    out["folds_runs_cut_in_window"] = int((has_w & (cut > lo) & (cut <= hi)).sum())
    out["folds_runs_unrecorded"] = int((has_w & np.isnan(cut)).sum())

    b1 = runs["buckle1_dv_over_v"].to_numpy(float)
    ratio = b1 / buckle1_theory(d, nu)
    ok = np.isfinite(ratio)
    out["buckle1_ratio_median"] = float(np.median(ratio[ok])) if ok.any() else None
    out["buckle1_ratio_range"] = [float(ratio[ok].min()), float(ratio[ok].max())] if ok.any() else None
    out["buckle1_runs"] = int(ok.sum())
    p1 = runs["buckle1_pressure_over_landau"].to_numpy(float) / hutchinson_over_landau(nu)
    ok = np.isfinite(p1)
    out["buckle1_pressure_ratio_median"] = float(np.median(p1[ok])) if ok.any() else None

    # The paper's law holds above gamma_c = 4170 (none below); wrinkles the table finds below it
    # (deep states, lookup_tables/README.md) are counted, not fitted.
    sel = runs["axisymmetric_before_polygonal"].to_numpy(bool)
    b2_all = runs["buckle2_dv_over_v"].to_numpy(float)
    b2 = np.where(sel & (fvk >= PAPER["buckle2_fvk_min"]), b2_all, np.nan)
    out["buckle2_prefactor"], out["buckle2_exponent"], out["buckle2_runs"] = _loglog_fit(fvk, b2)
    out["buckle2_runs_below_threshold"] = int((np.isfinite(b2_all) & (fvk < PAPER["buckle2_fvk_min"])).sum())

    pmin = runs["pressure_min_over_landau"].to_numpy(float)
    thick = d >= PAPER["pressure_min_d_over_r_min"]
    y = pmin * d**2 * (1.0 - nu**2) ** PAPER["pressure_min_nu_exponent"]
    ysel = np.where(thick, y, np.nan)
    out["pressure_min_prefactor_fixed"], out["pressure_min_runs"] = _fixed_exponent_prefactor(d, ysel, 2.5)
    out["pressure_min_prefactor"], out["pressure_min_exponent"], _ = _loglog_fit(d, ysel)
    # Free nu exponent x: log(pmin) = log a + (c - 2) log(d/R) - x log(1 - nu^2).
    ok = thick & np.isfinite(pmin) & (pmin > 0)
    out["pressure_min_nu_exponent"] = None
    if ok.sum() >= 3 and np.unique(nu[ok]).size >= 2 and np.unique(d[ok]).size >= 2:
        design = np.column_stack([np.ones(ok.sum()), np.log(d[ok]), -np.log(1.0 - nu[ok] ** 2)])
        coef, *_ = np.linalg.lstsq(design, np.log(pmin[ok]), rcond=None)
        out["pressure_min_nu_exponent"] = float(coef[2])
    return out


def _checks(fits: dict) -> dict:
    res = {}
    for key, (fit, (lo, hi)) in CHECKS.items():
        value = fits.get(fit)
        res[key] = {"value": value, "range": [lo, hi], "pass": None if value is None else bool(lo <= value <= hi)}
    return res


def _log_ticks(ax):
    """Labels at 1, 2, 5 per decade, plain numbers, no minor labels (matplotlib's defaults overlap
    when a log axis spans about one decade)."""
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FormatStrFormatter("%g"))
            axis.set_minor_formatter(NullFormatter())


def _by_nu(ax, runs, x, y, **kw):
    for nu, grp in runs.groupby("poisson"):
        ax.plot(x(grp), y(grp), "o", label=f"nu = {nu:g}", **kw)


def draw_figures(runs: pd.DataFrame, out_dir: Path, fits: dict) -> dict:
    """One PNG per law: the table's points per nu, the paper's line. Returns {law: file name}."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    files = {}
    d = runs["d_over_r"].to_numpy(float)
    dgrid = np.geomspace(max(d.min() / 1.5, 1e-4), d.max() * 1.5, 100) if len(d) else np.geomspace(1e-3, 0.2, 100)

    def save(fig, name):
        for ax in fig.axes:
            _log_ticks(ax)
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=120)
        plt.close(fig)
        files[name.split(".")[0]] = name

    fig, ax = plt.subplots(figsize=(5, 4))
    _by_nu(ax, runs, lambda g: g["d_over_r"], lambda g: g["folds_deflated"])
    ax.plot(dgrid, folds_deflated(dgrid), "k-", label=f"paper: {FOLDS_PREFACTOR:.3f} (d/R)^-1/2")
    if fits.get("folds_prefactor"):
        ax.plot(dgrid, fits["folds_prefactor"] * dgrid ** fits["folds_exponent"], "r--",
                label=f"fit: {fits['folds_prefactor']:.3g} (d/R)^{fits['folds_exponent']:.3f}")
    ax.set(xscale="log", yscale="log", xlabel="d/R", ylabel="W_deflated (0.53 <= dV/V <= 0.76)")
    ax.legend(fontsize=7)
    save(fig, "folds.png")

    fig, ax = plt.subplots(figsize=(5, 4))
    _by_nu(ax, runs, lambda g: 6 * (1 - g["poisson"]) * g["fvk"] ** -0.5, lambda g: g["buckle1_dv_over_v"])
    x = np.geomspace(1e-3, 1.0, 50)
    ax.plot(x, x, "k-", label="paper: 6 (1 - nu) gamma^-1/2")
    ax.set(xscale="log", yscale="log", xlabel="6 (1 - nu) gamma^-1/2", ylabel="(dV/V)_buck1")
    ax.legend(fontsize=7)
    save(fig, "buckle1.png")

    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(runs["poisson"], runs["buckle1_pressure_over_landau"], "o", label="table")
    nus = np.linspace(-0.9, 0.5, 100)
    ax.plot(nus, hutchinson_over_landau(nus), "k-", label="paper: 2 [3 (1 - nu^2)]^-1/2")
    ax.set(xlabel="nu", ylabel="dP_buck1 / dP_Landau")
    ax.legend(fontsize=7)
    save(fig, "buckle1_pressure.png")

    fig, ax = plt.subplots(figsize=(5, 4))
    sel = runs[runs["axisymmetric_before_polygonal"]]
    _by_nu(ax, sel, lambda g: np.sqrt(12 / g["fvk"]), lambda g: g["buckle2_dv_over_v"])
    gam = np.geomspace(PAPER["buckle2_fvk_min"], max(5e5, runs["fvk"].max() * 1.5), 100)
    ax.plot(np.sqrt(12 / gam), PAPER["buckle2_prefactor"] * gam ** PAPER["buckle2_exponent"], "k-",
            label="paper: 8470 gamma^-1.085")
    ax.axvline(np.sqrt(12 / PAPER["buckle2_fvk_min"]), color="0.6", ls=":",
               label="gamma = 4170 (paper: none beyond; not fitted)")
    ax.set(xscale="log", yscale="log", xlabel="sqrt(12 / gamma)", ylabel="(dV/V)_buck2")
    ax.legend(fontsize=7)
    save(fig, "buckle2.png")

    fig, ax = plt.subplots(figsize=(5, 4))
    _by_nu(ax, runs, lambda g: g["d_over_r"],
           lambda g: g["pressure_min_over_landau"] * g["d_over_r"] ** 2 * (1 - g["poisson"] ** 2) ** 0.773)
    thick = dgrid[dgrid >= 0.014]
    ax.plot(thick, 0.75 * thick**2.5, "k-", label="paper: 0.75 (d/R)^2.5 (d/R >= 0.014)")
    ax.axvline(0.014, color="0.6", ls=":")
    ax.set(xscale="log", yscale="log", xlabel="d/R", ylabel="dP_min / Y3D (1 - nu^2)^0.773")
    ax.legend(fontsize=7)
    save(fig, "pressure_min.png")
    return files


def write_laws(table, out_dir, *, figures: bool = True) -> Path:
    """Fit the laws of ``table`` and write ``out_dir/laws.json`` (+ figures); return the JSON path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = table.runs
    fits = fit_laws(runs)
    cov = table.coverage
    result = {
        "table": {"name": table.manifest["name"], "version": table.version, "solver_versions": table.solver_versions,
                  "source": table.manifest["source"], "complete": table.manifest["complete"]},
        "coverage": {"fvk_min": cov["fvk_min"], "fvk_max": cov["fvk_max"], "poisson": cov["poisson"],
                     "runs": cov["runs"], "d_over_r_min": cov["d_over_r_min"], "d_over_r_max": cov["d_over_r_max"],
                     "meshes": table.manifest["meshes"]},
        **fits,
        "paper": PAPER,
        "checks": _checks(fits),
        "definitions": {
            "folds_deflated": "mean W over polygonal converged equilibria with 0.53 <= dV/V <= 0.76, before the "
                              "run's first state with folded faces (folds_runs_fold_free / _cut_in_window / "
                              "_unrecorded: runs fitted whose window is fold-free, cut by a fold, or from a solver "
                              "< 0.7.2 that recorded none)",
            "buckle1_ratio_median": "median over runs of (dV/V)_buck1 / (sqrt(3(1-nu)/(1+nu)) d/R)",
            "buckle2": "fit of (dV/V)_buck2 = A gamma^b over runs with gamma >= 4170 and an axisymmetric bowl "
                       "before wrinkles (buckle2_runs_below_threshold: runs below 4170 that wrinkle anyway)",
            "pressure_min": "dP_min/Y3D (1-nu^2)^0.773 = a (d/R)^c over runs with d/R >= 0.014",
        },
        "figures": draw_figures(runs, out_dir, fits) if figures and len(runs) else {},
    }
    path = out_dir / "laws.json"
    import json

    atomic_write_bytes(path, json.dumps(jsonable(result), indent=1, sort_keys=True).encode())
    return path
