"""The self-contained HTML report (figures embedded as base64 PNG; prints on A4)."""

from __future__ import annotations

import html
import math
from datetime import datetime, timezone

import numpy as np

from .. import __version__
from ..fileio import atomic_write_bytes
from ..inference.posterior import LABELS, UNITS
from .figures import corner_figure, figure_png_base64, folds_predictive_figure, poisson_figure, trace_figure

CITATION = (
    "Quilliet C., Numerical deflation of beach balls with various Poisson's ratios: "
    "from sphere to bowl's shape, Eur. Phys. J. E 35, 48 (2012)"
)
EMCEE_CITATION = "Foreman-Mackey D. et al., emcee: the MCMC hammer, PASP 125, 306 (2013)"

_CSS = """
body{font-family:Helvetica,Arial,sans-serif;max-width:60em;margin:1.5em auto;padding:0 1em;color:#111;font-size:14px}
h1{font-size:1.5em;margin-bottom:0.2em} h2{font-size:1.15em;border-bottom:1px solid #999;margin-top:1.6em}
table{border-collapse:collapse;margin:0.5em 0} td,th{border:1px solid #bbb;padding:0.2em 0.5em;text-align:right}
th{background:#eee} td.l,th.l{text-align:left} .flag{background:#fff3cd;border-left:4px solid #d39e00;padding:0.4em 0.7em;margin:0.3em 0}
.ok{color:#176317} .bad{color:#a00} img{max-width:100%} .method{background:#f4f4f4;padding:0.7em;font-family:Georgia,serif}
.small{color:#555;font-size:0.9em}
@media print{body{max-width:none;font-size:11px} h2{page-break-after:avoid} img,table,.fig{page-break-inside:avoid}}
"""


def _fmt(v, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    if isinstance(v, (int, np.integer)):
        return f"{v}"
    a = abs(v)
    text = f"{v:.3g}" if (a == 0 or 1e-3 <= a < 1e5) else f"{v:.3e}"
    return text + (f" {unit}" if unit and unit != "1" else "")


def _img(fig, alt):
    return f'<div class="fig"><img alt="{html.escape(alt)}" src="data:image/png;base64,{figure_png_base64(fig)}"></div>'


def _table(rows, header):
    head = "".join(f'<th class="{"l" if i == 0 else ""}">{html.escape(h)}</th>' for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i == 0 else ""}">{c}</td>' for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def method_paragraph(post) -> str:
    """A paragraph a user can paste into a methods section."""
    p = post.problem
    obs = p.observation
    eff = p.effective_priors
    d = post.diagnostics
    data = []
    if obs.uses_folds:
        data.append(f"the fold count W = {obs.folds:g}" + (f" (sd {obs.folds_sd:g})" if obs.folds_sd else ""))
    data.append(f"the shape state ({obs.effective_state.replace('_', ' ')})")
    if obs.dv_over_v is not None:
        data.append(f"the relative volume change DeltaV/V = {obs.dv_over_v:.3g} (sd {obs.dv_sd_used:.2g})")
    if obs.has_pressure:
        data.append(f"the pressure difference DeltaP = {obs.pressure_pa:.3g} Pa (sd {obs.pressure_sd_pa:.2g} Pa)")
    if obs.radius_um is not None:
        data.append(f"the capsule radius R = {obs.radius_um:.3g} um" + (f" (sd {obs.radius_sd_um:.2g} um)" if obs.radius_sd_um else ""))
    young = (
        f" and log10 Y3D uniform on [{eff.log10_young_pa[0]:.3g}, {eff.log10_young_pa[1]:.3g}]"
        if obs.has_pressure
        else "; without a pressure measurement the Young modulus is not identified and is not reported"
    )
    return (
        f"The relative shell thickness d/R and Poisson ratio nu were inferred with shellinfer {__version__} by "
        f"Bayesian inversion of {', '.join(data)}. The forward model ('{p.forward.name}', version {p.forward.version}) "
        f"uses the laws of {CITATION}. Priors: log10 d/R uniform on [{eff.log10_d_over_r[0]:.3g}, {eff.log10_d_over_r[1]:.3g}] and "
        f"nu uniform on [{eff.poisson[0]:.3g}, {eff.poisson[1]:.3g}], restricted to Foppl-von Karman numbers "
        f"{eff.domain.fvk_min:g} <= gamma <= {eff.domain.fvk_max:g}{young}. The fold count enters as a discretised normal "
        f"with the model's scatter and the measurement sd in quadrature, the state through the buckling thresholds. "
        f"The posterior was sampled with emcee ({EMCEE_CITATION}; {d.n_walkers} walkers, {d.n_steps} steps, "
        f"largest integrated autocorrelation time {max(d.autocorr_time.values()):.1f} steps, seed {post.seed}); "
        f"we report posterior medians with 68 % and 90 % credible intervals."
    )


def render_report(post, *, title="shellinfer report", measurement=None, overlay_png_b64=None, inputs=None) -> str:
    """The report as one HTML string."""
    p = post.problem
    obs = p.observation
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"]
    parts.append(f"<h1>{html.escape(title)}</h1>")
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts.append(f"<p class='small'>shellinfer {__version__}, forward model '{p.forward.name}' {html.escape(p.forward.version)}, seed {post.seed}, {stamp}</p>")

    if post.flags:
        parts.append("<h2>Warnings</h2>" + "".join(f"<div class='flag'>{html.escape(f)}</div>" for f in post.flags))

    parts.append("<h2>Inputs</h2>")
    rows = [[html.escape(k), html.escape(str(v))] for k, v in obs.to_dict().items() if v is not None]
    eff = p.effective_priors
    rows.append(["prior log10 d/R (uniform)", html.escape(f"[{eff.log10_d_over_r[0]:.3g}, {eff.log10_d_over_r[1]:.3g}]")])
    rows.append(["prior nu (uniform)", html.escape(f"[{eff.poisson[0]:.3g}, {eff.poisson[1]:.3g}]")])
    rows.append(["prior DeltaV/V (uniform)", html.escape(f"[{eff.dv_over_v[0]:.3g}, {eff.dv_over_v[1]:.3g}]")])
    if obs.has_pressure:
        rows.append(["prior log10 Y3D/Pa (uniform)", html.escape(f"[{eff.log10_young_pa[0]:.3g}, {eff.log10_young_pa[1]:.3g}]")])
    rows.append(["prior restricted to gamma in", html.escape(f"[{eff.domain.fvk_min:g}, {eff.domain.fvk_max:g}]")])
    ls = p.likelihood_settings
    rows.append(["state misclassification rate", f"{ls.state_error:g}"])
    if obs.has_pressure:
        rows.append(["extra pressure model rel. sd", f"{ls.pressure_model_rel_sd:g}"])
    for k, v in (inputs or {}).items():
        rows.append([html.escape(str(k)), html.escape(str(v))])
    parts.append(_table(rows, ["input", "value"]))
    if measurement is not None:
        parts.append("<h2>Measurement</h2>")
        if overlay_png_b64:
            parts.append(f"<div class='fig'><img alt='measurement overlay' src='data:image/png;base64,{overlay_png_b64}' style='max-width:28em'></div>")
        mrows = [[html.escape(str(k)), html.escape(_fmt(v) if isinstance(v, float) else str(v))] for k, v in measurement.items()]
        parts.append(_table(mrows, ["measured", "value"]))

    parts.append("<h2>Posterior</h2>")
    summ = post.summary()
    prow = []
    for _, r in summ.iterrows():
        unit = UNITS[r["quantity"]]
        if r["identified"]:
            cells = [_fmt(r[k]) for k in ("median", "q16", "q84", "q05", "q95")]
            ident = "<span class='ok'>yes</span>"
        else:
            cells = ["&ndash;"] * 5
            ident = f"<span class='bad'>no</span>: {html.escape(str(r.get('reason', '')))}"
        prow.append([html.escape(LABELS[r["quantity"]])] + [html.escape(unit)] + cells + [ident])
    parts.append(_table(prow, ["quantity", "unit", "median", "16 %", "84 %", "5 %", "95 %", "identified"]))
    info = post.checks["poisson_information"]
    parts.append(
        f"<p>How far the data moved nu from its prior: posterior sd / prior sd = {info['sd_ratio']:.2f}, "
        f"KL(posterior || prior) = {info['kl_nats']:.3f} nats (identified when &gt; 0.1). "
        + ("With the published laws W does not depend on nu; only the buckling thresholds do, so nu is "
           "at best weakly identified by shapes.</p>" if p.forward.name == "laws" else "nu is at best weakly identified by shapes.</p>")
    )
    parts.append(_img(corner_figure(post), "corner plot"))
    parts.append(_img(poisson_figure(post), "nu prior and posterior"))

    parts.append("<h2>Posterior predictive check: fold count</h2>")
    parts.append(_img(folds_predictive_figure(post), "W posterior predictive"))
    checks = [[html.escape(k), html.escape(str(v))] for k, v in post.checks.items() if k not in ("poisson_information", "kl_nats")]
    parts.append(_table(checks, ["check", "value"]))

    parts.append("<h2>Sampler diagnostics</h2>")
    d = post.diagnostics
    drows = [[k, html.escape(_fmt(v) if isinstance(v, float) else str(v))] for k, v in d.to_dict().items() if k != "autocorr_time"]
    drows += [[f"tau({html.escape(k)})", _fmt(v)] for k, v in d.autocorr_time.items()]
    parts.append(_table(drows, ["diagnostic", "value"]))
    status = "<span class='ok'>converged</span>" if d.converged else "<span class='bad'>NOT converged</span>"
    parts.append(f"<p>{status}: run length {d.run_over_tau:.0f} x the largest integrated autocorrelation time (required: &ge; {post.sampler_settings.tau_factor:g}); mean acceptance {d.acceptance:.2f}.</p>")
    parts.append(_img(trace_figure(post), "walker traces"))

    parts.append("<h2>Forward model</h2>")
    parts.append(f"<p>{html.escape(p.forward.describe())}</p>")
    parts.append("<h2>Method (to paste)</h2>")
    parts.append(f"<p class='method'>{html.escape(method_paragraph(post))}</p>")
    parts.append(f"<p class='small'>Cite: {html.escape(CITATION)}. Sampler: {html.escape(EMCEE_CITATION)}.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(path, post, **kw) -> None:
    atomic_write_bytes(path, render_report(post, **kw).encode("utf-8"))
