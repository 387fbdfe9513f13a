"""The report of a batch: one wall thickness d for all capsules, each capsule's own fit beside it.

Same conventions as the single-capsule report (shellinfer.report.html): the result first, rounded to
its uncertainty, then the capsules, the consistency check, the figure, a method paragraph that is
true for the run, and the settings.
"""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

from .. import __version__
from ..fileio import atomic_write_bytes
from ..inference.batch import UNITS as BATCH_UNITS
from .figures import figure_png_base64
from .html import (_CSS, CITATION, EMCEE_CITATION, FOLDS_STATUS, UNIT_TEXT, _e, _table, _unit_cell,
                   missing_and_caveats, readable_flag)
from .numbers import estimate, format_number, times_ten

#: Joint parameters in the results box, in order, with their labels.
BATCH_LABELS = {
    "thickness_um": "shell thickness d (common)",
    "poisson": "Poisson ratio \u03bd",
    "young_pa": "Young modulus Y3D",
    "sigma_ln_thickness": "capsule-to-capsule spread of ln d (\u03c3)",
}



def _estimate_cells(samples) -> tuple:
    q05, q16, med, q84, q95 = np.quantile(samples, [0.05, 0.16, 0.5, 0.84, 0.95])
    return estimate(q05, q16, med, q84, q95)


def joint_rows(batch) -> list[list[str]]:
    """Results-box rows: each identified joint parameter, median and 68 % / 90 % intervals."""
    rows = []
    for name, label in BATCH_LABELS.items():
        if name not in batch.samples or not batch.identified.get(name, False):
            continue
        est = _estimate_cells(batch.samples[name])
        unit = _unit_cell(est.exponent, UNIT_TEXT[BATCH_UNITS[name]])
        rows.append([_e(label), f"<b>{_e(est.median)}</b>", _e(est.interval68), _e(est.interval90), _e(unit)])
    return rows


def _own_d(fit) -> str:
    t = fit.thickness_um
    if not t:
        return "not identified"
    est = estimate(t["q05"], t["q16"], t["median"], t["q84"], t["q95"])
    return f"{est.median} ({est.interval90}){times_ten(est.exponent)}"


def capsule_rows(batch, folders=None) -> list[list[str]]:
    """One row per capsule: what was measured, its own d (90 %), its agreement with the joint fit."""
    rows = []
    for k, fit in enumerate(batch.capsules):
        o = fit.observation
        label = _e(fit.label)
        if folders and folders[k]:
            label = f"<a href='../{_e(folders[k])}/report.html'>{label}</a>"
        p = fit.folds_p_value
        rows.append([
            label, _e(o.effective_state.replace("_", " ")), _e(format_number(o.folds) if o.uses_folds else "\u2013"),
            _e(format_number(o.dv_over_v) if o.dv_over_v is not None else "\u2013"),
            _e(format_number(o.radius_um)), _e(_own_d(fit)),
            _e(_signed(fit.z_score)),
            _e(format_number(p, 2) if p is not None else "\u2013"),
            "<span class='bad'>outlier</span>" if fit.outlier else "<span class='ok'>fits</span>",
        ])  # fmt: skip
    return rows


def _signed(z) -> str:
    """A z-score with its sign, one decimal, never '-0.0'."""
    if z is None:
        return "\u2013"
    text = f"{z:+.1f}"
    return "0.0" if text in ("+0.0", "-0.0") else text


CAPSULE_HEADER = ["capsule", "state", "W", "\u0394V/V", "R (\u00b5m)", "own d, \u00b5m (90 %)", "z vs joint d",
                  "predictive p of W", "joint fit"]


def batch_caveats(batch) -> list[str]:
    """The batch's flags, the forward model's status, the joint model's assumption."""
    out = [readable_flag(f) for f in batch.flags]
    uses_folds = any(o.uses_folds for o in batch.problem.observations)
    name = batch.problem.forward.name
    if uses_folds and name in FOLDS_STATUS:
        out.append(FOLDS_STATUS[name])
    if not batch.problem.population_spread:
        out.append("The joint fit assumes that every capsule has the same wall thickness d (one synthesis); "
                   "the consistency check below tests that assumption (--population-spread relaxes it).")
    return out


def forest_figure(batch, fig=None):
    """Each capsule's own d (median, 68 % and 90 %) against the joint d's 68 % and 90 % bands."""
    from matplotlib.figure import Figure

    fits = batch.capsules
    fig = fig or Figure(figsize=(7.5, 0.4 * len(fits) + 2.2))
    ax = fig.subplots()
    q = np.quantile(batch.samples["thickness_um"], [0.05, 0.16, 0.5, 0.84, 0.95])
    ax.axvspan(q[0], q[4], color="tab:blue", alpha=0.12, lw=0, label="joint d, 90 %")
    ax.axvspan(q[1], q[3], color="tab:blue", alpha=0.25, lw=0, label="joint d, 68 %")
    ax.axvline(q[2], color="tab:blue", lw=1.2, label="joint d, median")
    for y, fit in enumerate(fits):
        t = fit.thickness_um
        if not t:
            continue
        color = "tab:red" if fit.outlier else "0.2"
        ax.plot([t["q05"], t["q95"]], [y, y], color=color, lw=1)
        ax.plot([t["q16"], t["q84"]], [y, y], color=color, lw=3)
        ax.plot(t["median"], y, "o", color=color, ms=4)
    ax.set_yticks(range(len(fits)), [f.label for f in fits], fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("wall thickness d (\u00b5m)")
    ax.set_ylabel("capsule")
    ax.set_ylim(len(fits) - 0.4, -0.6)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=3, frameon=False)
    fig.tight_layout()
    return fig


def batch_method_paragraph(batch) -> str:
    """A paragraph for a methods section, true for this run."""
    p = batch.problem
    n = len(p.observations)
    d = batch.diagnostics
    polygonal = sum(o.uses_folds for o in p.observations)
    spread = ("with a log-normal capsule-to-capsule spread of d (sd \u03c3 of ln d, half-normal prior) "
              if p.population_spread else "assuming one common wall thickness d ")
    return (
        f"The wall thickness d was inferred jointly from {n} capsules ({polygonal} polygonal) with shellinfer "
        f"{__version__}, {spread}and one Poisson ratio \u03bd for all, while each capsule's radius R and volume "
        f"change \u0394V/V are its own (d/R_i = d / R_i). Each capsule enters through its single-capsule likelihood "
        f"(state, fold count, \u0394V/V{', pressure' if p.with_young else ''}) with its true \u0394V/V and, where "
        f"given, its radius uncertainty integrated out numerically, using the forward model '{p.forward.name}' "
        f"(version {p.forward.version}), based on {CITATION}. The joint posterior was sampled with emcee "
        f"({EMCEE_CITATION}; {d.n_walkers} walkers, {d.n_steps} steps, seed {batch.seed}); each capsule was "
        f"also inverted alone, and the batch's consistency with one d was checked by the scatter of the "
        f"capsules' own d about their mean (chi-square) and a predictive check of each capsule's W under the "
        f"joint fit. We report medians with 68 % and 90 % credible intervals."
    )


def render_batch_report(batch, *, title="shellinfer batch", folders=None, failed=()) -> str:
    """The batch report as one HTML string. ``folders``: each capsule's output folder (links);
    ``failed``: (file, reason) of inputs that could not be measured or inverted."""
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_e(title)}</title><style>{_CSS}</style></head><body>",
             f"<h1>{_e(title)}</h1>",
             f"<p class='small'>shellinfer {__version__}, forward model '{_e(batch.problem.forward.name)}', "
             f"{len(batch.capsules)} capsules, seed {batch.seed}, {stamp}</p>",
             "<div class='results' id='results'><h2>Result (all capsules together)</h2>"]
    rows = joint_rows(batch)
    if rows:
        parts.append(_table(rows, ["quantity", "median", "68 % interval", "90 % interval", "unit"], cls="headline"))
    else:
        parts.append("<p class='bad'>No joint quantity was identified by these data.</p>")
    parts.append(f"<p><b>Consistency:</b> {_e(batch.verdict)}.</p>")
    missing = [(BATCH_LABELS[k], w) for k, w in batch.reasons.items() if k in BATCH_LABELS]
    parts.append(missing_and_caveats(missing, batch_caveats(batch)))
    parts.append("</div>")
    parts.append("<h2>Capsules</h2>")
    parts.append(_table(capsule_rows(batch, folders), CAPSULE_HEADER, left=(0, 1, -1)))
    parts.append("<p class='caption'>Own d: each capsule inverted alone. z: its own median ln d minus the joint "
                 "median, in units of its own 68 % half-width. Predictive p: how probable its W is under the joint "
                 "fit (two-sided). An outlier fails one of these at the Bonferroni-corrected 1 % level.</p>")
    if failed:
        parts.append("<h3>Not inverted</h3><ul>" + "".join(f"<li>{_e(f)}: {_e(r)}</li>" for f, r in failed) + "</ul>")
    parts.append(f'<div class="fig"><img alt="own and joint thickness" src="data:image/png;base64,'
                 f'{figure_png_base64(forest_figure(batch))}"></div>')
    parts.append("<p class='caption'>Each capsule's own d (dot: median; thick bar: 68 %; thin bar: 90 %; red: "
                 "outlier) against the joint d of the batch (blue bands).</p>")
    parts.append("<h2>Method (to paste)</h2>")
    parts.append(f"<p class='method'>{_e(batch_method_paragraph(batch))}</p>")
    d = batch.diagnostics
    status = "converged" if d.converged else "NOT converged"
    parts.append("<h2>Priors and sampler</h2>")
    lo, hi = batch.d_range_um
    parts.append(_table([
        [_e("prior on d"), _e(f"log-uniform on [{format_number(lo)}, {format_number(hi)}] \u00b5m")],
        [_e("forward model"), _e(f"'{batch.problem.forward.name}', version {batch.problem.forward.version}")],
        [_e("sampler"), _e(f"{status}: run = {d.run_over_tau:.0f} autocorrelation times, acceptance {d.acceptance:.2f}")],
    ], ["setting", "value"], left=(0, 1)))
    parts.append(f"<p class='small'>Cite: {_e(CITATION)}. Sampler: {_e(EMCEE_CITATION)}.</p></body></html>")
    return "\n".join(parts)


def write_batch_report(path, batch, **kw) -> None:
    atomic_write_bytes(path, render_batch_report(batch, **kw).encode("utf-8"))
