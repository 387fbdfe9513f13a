"""The self-contained HTML report (figures embedded as base64 PNG; prints on A4).

Layout: a results box first (the answer with its intervals, what was measured, what is not
identified and why, every caveat that applies), then the data, the posterior table, the predictive
check, a method paragraph true for this run, and the sampler's diagnostics last. Numbers are
rounded by :mod:`shellinfer.report.numbers`; the texts (caveats, data rows, the method paragraph)
are built by small pure functions so that the tests can check them one by one.
"""

from __future__ import annotations

import html
import math
import os
import re
from datetime import datetime, timezone

import numpy as np

from .. import __version__
from ..conventions import FOLDS_MIN, QUANTILES, UNITS
from ..laws import FOLDS_WINDOW, RESOLVED_FOLDS, RESOLVED_FOLDS_MEAN, d_over_r_from, folds_deflated
from ..fileio import atomic_write_bytes
from ..solver.refine import RESOLVED_ENERGY_REL
from .figures import AXIS_LABELS, corner_figure, figure_png_base64, folds_predictive_figure, poisson_figure, trace_figure
from .numbers import estimate, format_number, format_with_sd, quantile_texts, times_ten
from .predictive import PREDICTIVE_LEVEL, folds_check

CITATION = (
    "Quilliet C., Numerical deflation of beach balls with various Poisson's ratios: "
    "from sphere to bowl's shape, Eur. Phys. J. E 35, 48 (2012)"
)
EMCEE_CITATION = "Foreman-Mackey D. et al., emcee: the MCMC hammer, PASP 125, 306 (2013)"

#: Human names of the posterior quantities (keys as in shellinfer.conventions.UNITS).
QUANTITY_LABELS = {
    "thickness_um": "shell thickness d",
    "d_over_r": "relative thickness d/R",
    "fvk": "F\u00f6ppl\u2013von K\u00e1rm\u00e1n number \u03b3",
    "young_pa": "Young modulus Y3D",
    "poisson": "Poisson ratio \u03bd",
    "dv_over_v": "true \u0394V/V",
    "stretch_modulus_n_per_m": "stretching modulus Y2D = Y3D d",
    "bending_modulus_j": "bending modulus \u03ba",
}

#: Units as printed; dimensionless quantities get none.
UNIT_TEXT = {"um": "\u00b5m", "1": "", "Pa": "Pa", "N/m": "N/m", "J": "J"}

#: The quantities of the results box, in this order (each shown when identified).
HEADLINE = ("thickness_um", "d_over_r", "fvk", "young_pa")

#: Rows of the full posterior table, in this order.
TABLE_ORDER = ("thickness_um", "d_over_r", "fvk", "poisson", "young_pa", "dv_over_v", "stretch_modulus_n_per_m", "bending_modulus_j")

#: Quantile columns, in increasing order of probability.
QUANTILE_HEADERS = ("5 %", "16 %", "50 %", "84 %", "95 %")

def _resolved_folds_text() -> str:
    """The solver's fold count on refined meshes against the paper's law, one phrase per check
    point of laws.RESOLVED_FOLDS, with how far the state is from converged in the mesh
    ("W = 4 at gamma = 1.49e4, nu = 0.5, dV/V = 0.6 (the law: 6.0; energy +0.35 % under the last
    refinement)"); "not yet converged" where that change is above refine.RESOLVED_ENERGY_REL."""
    def phrase(g, nu, dv, w, change):
        law = float(folds_deflated(d_over_r_from(g, nu)))
        status = "" if change < RESOLVED_ENERGY_REL else ": not yet converged"
        return (f"W = {w} at \u03b3 = {format_number(g)}, \u03bd = {nu:g}, \u0394V/V = {dv:g} (the law: {law:.1f}; "
                f"energy +{100 * change:.2f} % under the last refinement{status})")
    parts = [phrase(*point) for point in RESOLVED_FOLDS]
    return "; ".join(parts[:-1]) + ("; and " if len(parts) > 1 else "") + parts[-1]


MODEL_STATUS = (
    "The thickness rests on the paper's fold law W = 0.94 (d/R)^(\u22121/2) (forward model 'laws'), "
    "which shellinfer's own 3D solver does not reproduce: on locally refined meshes (up to ~80,000 "
    f"vertices) it gives {_resolved_folds_text()}. The d/R reported is what the published law "
    "implies, not a value the project's simulations confirm (README, \"Limits\"; docs/resolved_w.md)."
)

TABLES_FOLDS_STATUS = (
    "The tables' fold count comes from shellinfer's solver on 10,242-vertex meshes, which resolve the rim "
    "but not the s-cone tips (faces fold there in deep states): it is not a mesh-converged result of the "
    "continuum model, and it does not follow the paper's W ∝ (d/R)^(−1/2) (README, \"Limits\"; "
    "docs/solver.md, \"Fold count W\")."
)

RESOLVED_STATUS = (
    "The fold count carries no thickness information in this model (forward model 'resolved'): on "
    f"locally refined meshes shellinfer's solver gives {_resolved_folds_text()}, the same W at every "
    "thickness checked, so W enters with the same likelihood at every d/R and the thickness comes from the "
    "state (the buckling volumes), the pressure and the prior (README, \"Limits\"; docs/resolved_w.md)."
)

#: The caveat on each forward model's fold count, where the fit uses W.
FOLDS_STATUS = {"laws": MODEL_STATUS, "resolved": RESOLVED_STATUS, "tables": TABLES_FOLDS_STATUS}

IMAGE_METHOD = (
    "with shellinfer's image module: R by a circle fit to the outline, \u0394V/V = (1 \u2212 cos \u03b8)\u00b2 "
    "(2 + cos \u03b8)/2 from the depression rim seen face-on (sin \u03b8 = r_rim/R), the state and W from "
    "the rim's corners and the fold streaks (rim and angular intensity spectra)"
)

_CSS = """
body{font-family:Helvetica,Arial,sans-serif;max-width:60em;margin:1.5em auto;padding:0 1em;color:#111;font-size:14px;line-height:1.35}
h1{font-size:1.5em;margin-bottom:0.2em} h2{font-size:1.15em;border-bottom:1px solid #999;margin-top:1.6em}
table{border-collapse:collapse;margin:0.5em 0} td,th{border:1px solid #bbb;padding:0.2em 0.5em;text-align:right;vertical-align:top}
th{background:#eee} td.l,th.l{text-align:left}
.results{border:2px solid #2a5d8f;border-radius:6px;padding:0.6em 1em;background:#f5f9fd;margin:1em 0}
.results h2{margin-top:0.2em;border:none;font-size:1.25em} .results table td,.results table th{font-size:1.05em}
.results td.v{font-weight:bold} .results h3{font-size:1em;margin:0.8em 0 0.2em}
.results ul{margin:0.2em 0;padding-left:1.4em}
.flag{background:#fff3cd;border-left:4px solid #d39e00;padding:0.3em 0.6em;margin:0.25em 0;list-style:none}
.posterior td:nth-child(2),.headline td:nth-child(5){white-space:nowrap} .posterior td:last-child{font-size:0.9em}
.ok{color:#176317} .bad{color:#a00} img{max-width:100%} .method{background:#f4f4f4;padding:0.7em;font-family:Georgia,serif}
.small{color:#555;font-size:0.9em} .caption{color:#333;font-size:0.92em;max-width:44em}
@media print{body{max-width:none;font-size:11px} h2{page-break-after:avoid} img,table,.fig,.results{page-break-inside:avoid}}
"""

_DASH = "\u2013"


# ---- small helpers --------------------------------------------------------------------------


def _e(text) -> str:
    return html.escape(str(text))


def _img(fig, alt):
    return f'<div class="fig"><img alt="{_e(alt)}" src="data:image/png;base64,{figure_png_base64(fig)}"></div>'


def _table(rows, header, cls="", left=(0,)):
    """rows of already-escaped cells; the columns ``left`` (indices, negative from the end) left-aligned."""
    n = len(header)
    lefts = {i % n for i in left}

    def cell(tag, i, c):
        return f'<{tag} class="{"l" if i in lefts else ""}">{c}</{tag}>'

    head = "".join(cell("th", i, _e(h)) for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(cell("td", i, c) for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table class='{cls}'><tr>{head}</tr>{body}</table>"


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _unit_cell(exponent: int, unit: str) -> str:
    """'× 10⁴ Pa', 'µm', or an en dash for a dimensionless quantity without a power of ten."""
    text = (times_ten(exponent).strip() + " " + unit).strip()
    return text or _DASH


def _quantiles(post, name):
    return np.quantile(post.samples[name], list(QUANTILES.values()))  # q05, q16, median, q84, q95


# ---- what the run did and assumed (pure, tested) -------------------------------------------


def image_name(measurement: dict | None) -> str | None:
    """The measured image's base name (never its absolute path)."""
    if not measurement:
        return None
    path = measurement.get("image") or measurement.get("file")
    return os.path.basename(str(path)) if path else None


def _same(a, b) -> bool:
    if a is None or b is None:
        return False
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    return _finite(a) and _finite(b) and math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)


def data_sources(obs, measurement: dict | None) -> dict:
    """For each datum of the observation: 'measured' (equal to the image's value) or 'given'."""
    m = measurement or {}
    pairs = {"folds": "folds", "dv_over_v": "dv_over_v", "state": "state", "radius_um": "capsule_radius_um"}
    out = {}
    for field, key in pairs.items():
        value = getattr(obs, field)
        if value is not None:
            out[field] = "measured" if _same(value, m.get(key)) else "given"
    for field in ("pressure_pa",):
        if getattr(obs, field) is not None:
            out[field] = "given"
    return out


def data_rows(obs, measurement: dict | None = None) -> list[tuple[str, str, str]]:
    """(quantity, value with unit, how it entered) for every datum the likelihood used."""
    src = data_sources(obs, measurement)
    rows = []
    if obs.folds is not None:
        sd = f" \u00b1 {format_number(obs.folds_sd)}" if obs.folds_sd else ""
        note = "exact count" if not obs.folds_sd else "count with measurement sd"
        rows.append(("fold count W", f"{obs.folds:.0f}{sd}", f"{src['folds']}; {note}"))
    if obs.dv_over_v is not None:
        note = src["dv_over_v"] + ("" if obs.dv_over_v_sd is not None else f"; sd {format_number(obs.dv_sd_used)} assumed (none given)")
        rows.append(("relative volume change \u0394V/V", format_with_sd(obs.dv_over_v, obs.dv_sd_used), note))
    state = obs.effective_state.replace("_", " ")
    if obs.state is None:
        rows.append(("shape state", state, f"assumed from W {'> 0' if obs.folds else '= 0'} (no state given)"))
    else:
        rows.append(("shape state", state, src["state"]))
    if obs.radius_um is not None:
        note = src["radius_um"] + ("" if obs.radius_sd_um else "; treated as exact (no sd given)")
        rows.append(("capsule radius R", format_with_sd(obs.radius_um, obs.radius_sd_um) + " \u00b5m", note))
    if obs.has_pressure:
        rows.append(("pressure difference \u0394P = P_ext \u2212 P_int", format_with_sd(obs.pressure_pa, obs.pressure_sd_pa) + " Pa", "given"))
    return rows


def _folds_law_extrapolated(post) -> bool:
    return any("W law" in f and "extrapolated" in f for f in post.flags)


#: ASCII relations in the posterior's flags, as a reader expects them.
_RELATIONS = (("<=", "\u2264"), (">=", "\u2265"), ("dV/V", "\u0394V/V"))


#: "gamma <= 470000" in a flag: the bound is rewritten in the report's one number format.
_GAMMA_BOUND = re.compile(r"gamma (<=|>=) ([0-9][0-9.e+]*)")


def readable_flag(flag: str) -> str:
    """A posterior flag as a sentence: capitalised, with \u2264 / \u2265 and \u03b3 bounds in the
    report's number format (the meaning unchanged)."""
    flag = _GAMMA_BOUND.sub(lambda m: f"\u03b3 {m.group(1)} {format_number(float(m.group(2)))}", flag)
    for ascii_text, symbol in _RELATIONS:
        flag = flag.replace(ascii_text, symbol)
    flag = flag[:1].upper() + flag[1:]
    return flag if flag.endswith(".") else flag + "."


def caveats(post) -> list[str]:
    """Every caveat that applies to this run: the posterior's own flags, then the model's status and
    the assumptions the data forced (state, R, dV/V sd, no pressure)."""
    p = post.problem
    obs = p.observation
    out = [readable_flag(f) for f in post.flags]
    if obs.uses_folds and p.forward.name in FOLDS_STATUS:
        out.append(FOLDS_STATUS[p.forward.name])
    if obs.state is None:
        out.append(f"The shape state was not given; it was assumed {obs.effective_state.replace('_', ' ')} "
                   f"from W {'> 0' if obs.folds else '= 0'}.")
    if obs.radius_um is not None and not obs.radius_sd_um:
        out.append(f"R = {format_number(obs.radius_um)} \u00b5m was treated as exact (no --radius-sd-um): "
                   "the interval of d leaves out the radius's own uncertainty.")
    if obs.dv_over_v is not None and obs.dv_over_v_sd is None:
        out.append(f"No sd was given for \u0394V/V; {format_number(obs.dv_sd_used)} was assumed.")
    if not obs.has_pressure:
        out.append("No pressure was given: these data say nothing about the Young modulus Y3D.")
    return out


def not_identified(post) -> list[tuple[str, str]]:
    """(quantity, why) for the quantities the data did not constrain."""
    return [(QUANTITY_LABELS[n], post.reasons[n]) for n in TABLE_ORDER[:5] if n in post.reasons and not post.identified.get(n, False)]


def measurement_sentence(obs, measurement: dict | None) -> str | None:
    """How the data were measured, in a sentence, when they came from a micrograph."""
    if not measurement:
        return None
    src = data_sources(obs, measurement)
    names = {"folds": "W", "dv_over_v": "\u0394V/V", "state": "the state", "radius_um": "R"}
    measured = [names[k] for k, v in src.items() if v == "measured"]
    given = [names[k] for k, v in src.items() if v == "given" and k in names]
    if not measured:
        return None
    px = measurement.get("pixel_size_um")
    where = f"the micrograph {image_name(measurement) or ''}".rstrip()
    where += f" (pixel size {format_number(px)} \u00b5m)" if _finite(px) else ""
    text = f"{_join(measured)} {'was' if len(measured) == 1 else 'were'} measured on {where} {IMAGE_METHOD}."
    if given:
        text += f" {_join(given)} {'was' if len(given) == 1 else 'were'} given on the command line instead of the measured value."
    return text


def _join(items) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


# ---- the method paragraph -------------------------------------------------------------------


def _data_phrase(obs) -> str:
    parts = []
    if obs.uses_folds:
        parts.append(f"the fold count W = {obs.folds:.0f}" + (f" (sd {format_number(obs.folds_sd)})" if obs.folds_sd else " (an exact count)"))
    parts.append(f"the shape state ({obs.effective_state.replace('_', ' ')}{', assumed from W' if obs.state is None else ''})")
    if obs.dv_over_v is not None:
        parts.append(f"the relative volume change \u0394V/V = {format_with_sd(obs.dv_over_v, obs.dv_sd_used)}"
                     + ("" if obs.dv_over_v_sd is not None else " (sd assumed)"))
    if obs.has_pressure:
        parts.append(f"the pressure difference \u0394P = {format_with_sd(obs.pressure_pa, obs.pressure_sd_pa)} Pa")
    if obs.radius_um is not None:
        parts.append(f"the capsule radius R = {format_with_sd(obs.radius_um, obs.radius_sd_um)} \u00b5m"
                     + ("" if obs.radius_sd_um else " (treated as exact)"))
    return _join(parts)


def _forward_phrase(post) -> str:
    p = post.problem
    f = p.forward
    if f.name == "tables":
        return (f"The forward model ('{f.name}', version {f.version}) interpolates lookup tables computed with "
                f"shellinfer's own 3D solver; the paper, {CITATION}, is the reference for its laws.")
    if f.name == "resolved":
        return (f"The forward model ('{f.name}', version {f.version}) uses the published laws of {CITATION} for "
                f"the two buckling volumes and the pressure, and for the fold count the result of shellinfer's "
                f"own 3D solver on locally refined meshes ({_resolved_folds_text()}): W = "
                f"{RESOLVED_FOLDS_MEAN:g} at every d/R, so W does not inform the thickness.")
    lo, hi = getattr(f, "folds_range", FOLDS_WINDOW)
    text = (f"The forward model ('{f.name}', version {f.version}) uses the published laws of {CITATION}: the two "
            f"buckling volumes and the fold count W = 0.94 (d/R)^(\u22121/2), which the paper fitted for "
            f"{lo:g} \u2264 \u0394V/V \u2264 {hi:g}")
    if p.observation.uses_folds and _folds_law_extrapolated(post):
        text += "; at this capsule's \u0394V/V the law is extrapolated with a widened scatter"
    if p.observation.uses_folds:
        text += (". shellinfer's own 3D solver does not reproduce this fold law on locally refined meshes "
                 f"({_resolved_folds_text()}), so the result rests on the paper's law")
    return text + "."


def _likelihood_phrase(post) -> str:
    p = post.problem
    obs = p.observation
    scatter = getattr(p.forward, "folds_scatter", None)
    parts = []
    if obs.uses_folds:
        parts.append("the fold count enters as a discretised normal with the model's scatter"
                     + ((f" (sd {scatter:g}, widened outside the law's \u0394V/V window)" if getattr(p.forward, "folds_window", None)
                         else f" (sd {scatter:g})") if scatter is not None else "")
                     + " and the measurement sd in quadrature")
    parts.append(f"the state through the smoothed buckling thresholds with a misclassification rate of "
                 f"{p.likelihood_settings.state_error:g}")
    if obs.has_pressure:
        parts.append(f"the pressure with the model's relative sd and an extra {p.likelihood_settings.pressure_model_rel_sd:g} "
                     "in quadrature")
    text = _join(parts)
    return text[0].upper() + text[1:] + "."


def _prior_phrase(post) -> str:
    eff = post.problem.effective_priors
    obs = post.problem.observation
    text = (f"Priors: d/R log-uniform on [{format_number(10 ** eff.log10_d_over_r[0])}, {format_number(10 ** eff.log10_d_over_r[1])}], "
            f"\u03bd uniform on [{format_number(eff.poisson[0])}, {format_number(eff.poisson[1])}], restricted to "
            f"{format_number(eff.domain.fvk_min)} \u2264 \u03b3 \u2264 {format_number(eff.domain.fvk_max)}")
    if obs.has_pressure:
        text += (f", and Y3D log-uniform on [{format_number(10 ** eff.log10_young_pa[0])}, "
                 f"{format_number(10 ** eff.log10_young_pa[1])}] Pa")
    return text + "."


def _sampler_phrase(post) -> str:
    d = post.diagnostics
    tau = max(d.autocorr_time.values())
    conv = "" if d.converged else "; the chain did NOT meet the convergence criterion, so the intervals are rough"
    return (f"The posterior was sampled with emcee ({EMCEE_CITATION}) with {d.n_walkers} walkers and {d.n_steps} steps "
            f"(burn-in {d.burn}, largest integrated autocorrelation time {tau:.0f} steps, i.e. a run of "
            f"{d.run_over_tau:.0f} autocorrelation times{conv}; seed {post.seed}); we report posterior medians with "
            "68 % and 90 % credible intervals.")


def _identification_phrase(post) -> str:
    obs = post.problem.observation
    parts = []
    if not post.identified.get("poisson", False):
        kl = post.checks.get("kl_nats", {}).get("poisson")
        parts.append("the Poisson ratio \u03bd is not identified by these data (its posterior is indistinguishable from the prior"
                     + (f", KL = {kl:.3f} nats)" if kl is not None else ")"))
    if not obs.has_pressure:
        parts.append("without a pressure measurement Y3D is not identified and is not reported")
    elif not post.identified.get("young_pa", False):
        parts.append("Y3D is not identified by these data")
    if not parts:
        return ""
    text = "; ".join(parts)
    return " " + text[0].upper() + text[1:] + "."


def method_paragraph(post, measurement: dict | None = None) -> str:
    """A paragraph a user can paste into a methods section, true for this run: data and how they were
    measured, assumptions, forward model and its status, likelihood, priors, sampler."""
    obs = post.problem.observation
    what = "d/R, the thickness d = (d/R) R" if obs.radius_um is not None else "d/R"
    what += " and the Young modulus Y3D" if obs.has_pressure else ""
    parts = [f"The relative shell thickness {what} and the Poisson ratio \u03bd were inferred with shellinfer "
             f"{__version__} by Bayesian inversion of {_data_phrase(obs)}."]
    sentence = measurement_sentence(obs, measurement)
    if sentence:
        parts.append(sentence)
    parts += [_forward_phrase(post), _likelihood_phrase(post), _prior_phrase(post), _sampler_phrase(post)]
    return " ".join(parts) + _identification_phrase(post)


# ---- sections -------------------------------------------------------------------------------


def _headline_rows(post) -> list[list[str]]:
    rows = []
    for name in HEADLINE:
        if not post.identified.get(name, False) or name not in post.samples:
            continue
        q05, q16, med, q84, q95 = _quantiles(post, name)
        est = estimate(q05, q16, med, q84, q95)
        unit = _unit_cell(est.exponent, UNIT_TEXT[UNITS[name]])
        rows.append([_e(QUANTITY_LABELS[name]), f"<b>{_e(est.median)}</b>", _e(est.interval68), _e(est.interval90), _e(unit)])
    return rows


def _results_box(post, measurement) -> str:
    obs = post.problem.observation
    parts = ["<div class='results' id='results'><h2>Result</h2>"]
    rows = _headline_rows(post)
    if rows:
        parts.append(_table(rows, ["quantity", "median", "68 % interval", "90 % interval", "unit"], cls="headline"))
    else:
        parts.append("<p class='bad'>No quantity was identified by these data.</p>")
    measured = [f"{q} = {v} ({n})" if q != "shape state" else f"state {v} ({n})" for q, v, n in data_rows(obs, measurement)]
    parts.append("<h3>From</h3><ul>" + "".join(f"<li>{_e(m)}</li>" for m in measured) + "</ul>")
    sentence = measurement_sentence(obs, measurement)
    if sentence:
        parts.append(f"<p class='small'>{_e(sentence)}</p>")
    check = folds_check(post.folds_replicated, obs.folds if obs.uses_folds else None)
    if check is not None:
        parts.append(f"<p>Model check: {_e(check.verdict)} (see below).</p>")
    parts.append(missing_and_caveats(not_identified(post), caveats(post)))
    parts.append("</div>")
    return "".join(parts)


def missing_and_caveats(missing, notes) -> str:
    """The results box's two closing lists: (quantity, why) not identified, and the caveats."""
    out = []
    if missing:
        out.append("<h3>Not identified</h3><ul>" + "".join(f"<li><b>{_e(q)}</b>: {_e(w)}</li>" for q, w in missing) + "</ul>")
    if notes:
        out.append("<h3>Caveats</h3><ul>" + "".join(f"<li class='flag'>{_e(c)}</li>" for c in notes) + "</ul>")
    return "".join(out)


def _data_section(post, measurement) -> str:
    rows = [[_e(q), _e(v), f"<span class='small'>{_e(n)}</span>"] for q, v, n in data_rows(post.problem.observation, measurement)]
    return "<h2>Data used</h2>" + _table(rows, ["quantity", "value", "how it entered"], left=(0, 2))


def measurement_rows(measurement: dict) -> list[tuple[str, str]]:
    """Curated (label, value) pairs of an image measurement row: no positions, angles or paths."""
    m = measurement
    rows = []
    name = image_name(m)
    if name:
        rows.append(("image", name + (f", page {m['page']}" if m.get("page") else "")))
    if _finite(m.get("pixel_size_um")):
        rows.append(("pixel size", f"{format_number(m['pixel_size_um'])} \u00b5m"))
    for label, key in (("capsule radius R", "capsule_radius"), ("depression rim radius r_rim", "rim_radius")):
        if _finite(m.get(f"{key}_um")):
            rows.append((label, f"{format_with_sd(m[f'{key}_um'], m.get(f'{key}_sd_um'))} \u00b5m"))
    if _finite(m.get("rim_angle_rad")):
        rows.append(("rim angle \u03b8 = asin(r_rim/R)", f"{math.degrees(m['rim_angle_rad']):.1f}\u00b0"))
    if _finite(m.get("dv_over_v")):
        rows.append(("\u0394V/V = (1 \u2212 cos \u03b8)\u00b2 (2 + cos \u03b8)/2", format_with_sd(m["dv_over_v"], m.get("dv_over_v_sd"))))
    if m.get("state"):
        rows.append(("state", str(m["state"])))
    if m.get("folds") is not None:
        sd = m.get("folds_sd")
        rows.append(("fold count W", f"{m['folds']}" + (f" \u00b1 {sd:.1f}" if _finite(sd) and round(sd, 1) > 0 else "")))
    if _finite(m.get("folds_confidence")):
        rows.append(("confidence in W", f"{m['folds_confidence']:.2f}"))
    if _finite(m.get("rim_modulation")):
        rows.append(("rim modulation (rms, harmonics \u2265 2)", f"{100 * m['rim_modulation']:.1f} % of r_rim"))
    if _finite(m.get("rim_clipped_fraction")) and m["rim_clipped_fraction"] > 0:
        rows.append(("rim at the search limit (censored)", f"{100 * m['rim_clipped_fraction']:.0f} % of azimuths"))
    if m.get("near_border"):
        rows.append(("capsule", "touches the image border"))
    if m.get("error"):
        rows.append(("note", str(m["error"])))
    return rows


def _overlay_caption(measurement) -> str:
    m = measurement
    w = m.get("folds")
    parts = ["The micrograph with the measurement drawn on it: green circle, the fitted capsule outline"]
    if _finite(m.get("capsule_radius_um")):
        parts[0] += f" (R = {format_number(m['capsule_radius_um'])} \u00b5m)"
    parts.append("orange, the depression rim")
    parts.append(f"red ticks, the fold tips numbered 1\u2013{w}" if w else "red ticks, the fold tips (none found)")
    return "; ".join(parts) + ". A scale bar is drawn when the overlay knows the pixel size."


def _measurement_section(measurement, overlay_png_b64) -> str:
    if measurement is None:
        return ""
    parts = ["<h2>Measurement on the micrograph</h2>"]
    if overlay_png_b64:
        parts.append(f"<div class='fig'><img alt='measurement overlay' src='data:image/png;base64,{overlay_png_b64}' "
                     "style='max-width:30em'><p class='caption'>" + _e(_overlay_caption(measurement)) + "</p></div>")
    rows = [[_e(k), _e(v)] for k, v in measurement_rows(measurement)]
    parts.append(_table(rows, ["measured", "value"], left=(0, 1)))
    return "".join(parts)


def _posterior_table(post) -> str:
    rows = []
    for name in TABLE_ORDER:
        if name not in post.samples and name not in post.reasons:
            continue
        unit = UNIT_TEXT[UNITS[name]]
        if post.identified.get(name, False) and name in post.samples:
            texts, e = quantile_texts(*_quantiles(post, name))
            cells = [_e(t) for t in texts] + ["<span class='ok'>yes</span>"]
            unit = _unit_cell(e, unit)
        else:
            cells = [_DASH] * 5 + [f"<span class='bad'>no</span>: {_e(post.reasons.get(name, ''))}"]
            unit = unit or _DASH
        rows.append([_e(QUANTITY_LABELS[name]), _e(unit)] + cells)
    return _table(rows, ["quantity", "unit", *QUANTILE_HEADERS, "identified"], cls="posterior", left=(0, -1))


def _posterior_section(post) -> str:
    info = post.checks["poisson_information"]
    nu_note = ("In this forward model W does not depend on \u03bd; only the buckling thresholds do, so \u03bd is at "
               "best weakly identified by shapes." if post.problem.forward.name in ("laws", "resolved") else "\u03bd is at best weakly identified by shapes.")
    return (
        "<h2>Posterior</h2>" + _posterior_table(post)
        + f"<p>How far the data moved \u03bd from its prior: posterior sd / prior sd = {info['sd_ratio']:.2f}, "
        f"KL(posterior || prior) = {info['kl_nats']:.2f} nats (identified when &gt; 0.1). {_e(nu_note)}</p>"
    )


def predictive_rows(post) -> list[tuple[str, str]]:
    """The posterior predictive check as (item, value) rows."""
    obs = post.problem.observation
    rows = []
    check = folds_check(post.folds_replicated, obs.folds if obs.uses_folds else None)
    if check is not None:
        rows += [
            ("observed W", f"{check.observed}"),
            ("replicated W: median", f"{check.median:.0f}"),
            (f"replicated W: {PREDICTIVE_LEVEL:.0%} predictive interval", f"{check.lo:.0f}{_DASH}{check.hi:.0f}"),
            (f"P(W_rep = {check.observed})", f"{check.p_observed:.2f}"),
            (f"P(W_rep \u2264 {check.observed}) / P(W_rep \u2265 {check.observed})", f"{check.p_at_most:.2f} / {check.p_at_least:.2f}"),
        ]
        if check.below_support > 0:
            rows.append((f"replicated W below {FOLDS_MIN} (not a polygon)", f"{100 * check.below_support:.1f} %"))
        rows.append(("verdict", check.verdict))
    pp = post.checks.get("pressure_predictive")
    if pp:
        rows.append(("pressure: observed / replicated median", f"{format_number(pp['observed_pa'])} / {format_number(pp['replicated_median_pa'])} Pa"))
        rows.append(("pressure: two-sided tail probability", f"{pp['p_value']:.2f}"))
    rows.append(("posterior-mean probability of the observed state", f"{post.checks['state_probability_mean']:.2f}"))
    return rows


#: What the W predictive check shows: where d/R is fitted to W (the paper's law), and where the model's W
#: is the same at every d/R ('resolved').
_PREDICTIVE_FITTED = ("With a single capsule the check is weak: d/R is fitted to this W, so the replicated counts "
                      "centre on it; it flags a count the model cannot produce at any thickness in its range "
                      "together with the other data.")
_PREDICTIVE_FIXED = ("In this forward model W is the same at every thickness, so the replicated counts centre on the "
                     "model's W whatever the data: the check tells whether the counted W is one the model produces.")


def _predictive_section(post) -> str:
    rows = [[_e(k), _e(v)] for k, v in predictive_rows(post)]
    return (
        "<h2>Does the model reproduce the data?</h2>" + _table(rows, ["posterior predictive check", "value"], left=(0, 1))
        + "<p class='small'>Replicated W: one count drawn from the likelihood's scatter for each posterior sample. "
        + (_PREDICTIVE_FITTED if getattr(post.problem.forward, "folds_window", None) else _PREDICTIVE_FIXED) + "</p>"
        + _img(folds_predictive_figure(post), "W posterior predictive")
    )


def _diagnostics_section(post) -> str:
    d = post.diagnostics
    status = "<span class='ok'>converged</span>" if d.converged else "<span class='bad'>NOT converged</span>"
    taus = ", ".join(f"{_e(AXIS_LABELS.get(k, k))} {v:.0f}" for k, v in d.autocorr_time.items())
    return (
        "<h2>Sampler diagnostics</h2>"
        f"<p class='small'>{status}: run of {d.run_over_tau:.0f} times the largest integrated autocorrelation time "
        f"(required \u2265 {post.sampler_settings.tau_factor:g}); {d.n_walkers} walkers \u00d7 {d.n_steps} steps, burn-in {d.burn}, "
        f"thin {d.thin}, {d.n_samples} samples; acceptance {d.acceptance:.2f} (lowest walker {d.acceptance_min:.2f}); "
        f"autocorrelation times (steps): {taus}; {d.wall_s:.1f} s; seed {post.seed}.</p>"
        + _img(trace_figure(post), "walker traces")
    )


def _settings_section(post, inputs) -> str:
    p = post.problem
    eff = p.effective_priors
    rows = [
        ("forward model", f"'{p.forward.name}', version {p.forward.version}"),
        ("prior on d/R", f"log-uniform on [{format_number(10 ** eff.log10_d_over_r[0])}, {format_number(10 ** eff.log10_d_over_r[1])}]"),
        ("prior on \u03bd", f"uniform on [{format_number(eff.poisson[0])}, {format_number(eff.poisson[1])}]"),
        ("prior on the true \u0394V/V", f"uniform on [{format_number(eff.dv_over_v[0])}, {format_number(eff.dv_over_v[1])}]"),
        ("model domain", f"{format_number(eff.domain.fvk_min)} \u2264 \u03b3 \u2264 {format_number(eff.domain.fvk_max)}"),
        ("state misclassification rate", format_number(p.likelihood_settings.state_error)),
    ]
    if p.observation.has_pressure:
        rows.insert(4, ("prior on Y3D", f"log-uniform on [{format_number(10 ** eff.log10_young_pa[0])}, {format_number(10 ** eff.log10_young_pa[1])}] Pa"))
        rows.append(("extra relative sd of the pressure model", format_number(p.likelihood_settings.pressure_model_rel_sd)))
    rows += [(str(k), str(v)) for k, v in (inputs or {}).items()]
    return (
        "<h2>Priors and model</h2>" + _table([[_e(k), _e(v)] for k, v in rows], ["setting", "value"], left=(0, 1))
        + f"<p class='small'>{_e(p.forward.describe())}</p>"
    )


def render_report(post, *, title="shellinfer report", measurement=None, overlay_png_b64=None, inputs=None) -> str:
    """The report as one HTML string.

    measurement: the image's measurement row (CapsuleMeasurement.to_row columns plus ``image`` and
    ``pixel_size_um``), or None when the data were typed in; overlay_png_b64: the overlay PNG,
    base64; inputs: extra (setting, value) pairs shown with the priors."""
    p = post.problem
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f"<p class='small'>shellinfer {__version__}, forward model '{_e(p.forward.name)}' {_e(p.forward.version)}, seed {post.seed}, {stamp}</p>",
        _results_box(post, measurement),
        _data_section(post, measurement),
        _measurement_section(measurement, overlay_png_b64),
        _posterior_section(post),
        _predictive_section(post),
        "<h2>Method (to paste)</h2>",
        f"<p class='method'>{_e(method_paragraph(post, measurement))}</p>",
        f"<p class='small'>Cite: {_e(CITATION)}. Sampler: {_e(EMCEE_CITATION)}.</p>",
        _settings_section(post, inputs),
        "<h2>Posterior details</h2>",
        _img(corner_figure(post), "corner plot"),
        _img(poisson_figure(post), "nu prior and posterior"),
        _diagnostics_section(post),
        "</body></html>",
    ]
    return "\n".join(parts)


def write_report(path, post, **kw) -> None:
    """Write :func:`render_report` atomically (keywords as there)."""
    atomic_write_bytes(path, render_report(post, **kw).encode("utf-8"))
