"""Figures of a posterior. Each function takes ``fig=None`` and returns the matplotlib Figure."""

from __future__ import annotations

import base64
import io
import logging

import numpy as np

from ..conventions import FOLDS_MIN
from ..forward import folds_deflated
from .predictive import count_probabilities, folds_check

log = logging.getLogger(__name__)

#: The sd band counts as widened (and the nominal scatter is drawn too) above this ratio.
WIDENED_RATIO = 1.05

AXIS_LABELS = {
    "log10_d_over_r": "log10 d/R",
    "poisson": "\u03bd",
    "dv_over_v": "\u0394V/V",
    "log10_young_pa": "log10 Y3D/Pa",
}


def _figure(fig, **kw):
    if fig is not None:
        return fig
    from matplotlib.figure import Figure

    return Figure(**kw)  # no pyplot state: figures are not registered globally


def sampled_matrix(post):
    """Posterior samples in the sampled coordinates, (n, ndim), and their labels."""
    names = post.problem.names
    s = post.samples
    cols = {
        "log10_d_over_r": np.log10(s["d_over_r"]),
        "poisson": s["poisson"],
        "dv_over_v": s["dv_over_v"],
        "log10_young_pa": np.log10(s["young_pa"]) if "young_pa" in s else None,
    }
    return np.column_stack([cols[n] for n in names]), [AXIS_LABELS[n] for n in names]


def corner_figure(post, fig=None):
    """Corner plot of the sampled parameters (the ``corner`` package if installed, else a pair plot)."""
    data, labels = sampled_matrix(post)
    ndim = data.shape[1]
    fig = _figure(fig, figsize=(2.2 * ndim, 2.2 * ndim))
    try:
        import corner
    except ImportError:
        corner = None
    if corner is not None:
        if not fig.axes:
            fig.subplots(ndim, ndim)
        return corner.corner(data, labels=labels, quantiles=[0.05, 0.5, 0.95], show_titles=True, title_fmt=".3g", fig=fig, bins=30, smooth=1.0)
    axes = fig.subplots(ndim, ndim, squeeze=False)
    for i in range(ndim):
        for j in range(ndim):
            ax = axes[i, j]
            if j > i:
                ax.set_visible(False)
                continue
            if i == j:
                ax.hist(data[:, i], bins=40, color="0.3", histtype="step")
                for q in np.quantile(data[:, i], [0.05, 0.5, 0.95]):
                    ax.axvline(q, color="0.5", ls="--", lw=0.8)
                ax.set_yticks([])
            else:
                ax.hist2d(data[:, j], data[:, i], bins=40, cmap="Greys")
            if i == ndim - 1:
                ax.set_xlabel(labels[j])
            if j == 0 and i > 0:
                ax.set_ylabel(labels[i])
    fig.tight_layout()
    return fig


def _scatter_used(post, d_over_r):
    """Forward-model mean W and the total sd the likelihood uses (model scatter, widened outside the
    W law's DeltaV/V window, and the measurement sd in quadrature) along ``d_over_r``, at the
    posterior medians of nu and DeltaV/V; NaN where the model is not defined."""
    nu = float(np.median(post.samples["poisson"]))
    dv = float(np.median(post.samples["dv_over_v"]))
    pred = post.problem.forward.predict(d_over_r, nu, dv)
    sd = post.problem.likelihood.folds_total_sd(pred)
    ok = np.asarray(pred.valid, bool)
    return np.where(ok, pred.folds_mean, np.nan), np.where(ok, sd, np.nan), dv


def _shade_not_polygonal(ax, vertical: bool) -> None:
    """Grey band over the counts a polygonal capsule cannot have (W < FOLDS_MIN)."""
    edge = FOLDS_MIN - 0.5
    span = ax.axvspan if vertical else ax.axhspan
    span(-0.5 if vertical else 0.0, edge, color="0.85", lw=0, zorder=0, label=f"W < {FOLDS_MIN}: not polygonal")


def _law_panel(ax, post, check) -> None:
    """W against d/R: the forward model's mean with the sd the likelihood actually used, posterior
    draws of (d/R, replicated W), the observed count."""
    x = post.samples["d_over_r"]
    lo, hi = np.quantile(x, [0.005, 0.995])
    grid = np.geomspace(lo / 1.5, hi * 1.5, 200)
    mean, sd, dv = _scatter_used(post, grid)
    nominal = getattr(post.problem.forward, "folds_scatter", None)
    widened = nominal is not None and np.nanmax(sd) > WIDENED_RATIO * nominal
    _shade_not_polygonal(ax, vertical=False)
    ax.fill_between(grid, mean - sd, mean + sd, color="tab:blue", alpha=0.18, lw=0,
                    label=f"\u00b11 sd used (\u0394V/V = {dv:.2f}" + (", widened)" if widened else ")"))
    if widened:
        for sign in (-1, 1):
            ax.plot(grid, mean + sign * nominal, color="tab:blue", ls=":", lw=0.9,
                    label=f"\u00b1{nominal:g} nominal scatter" if sign > 0 else None)
    ax.plot(grid, mean, color="tab:blue", label=f"model mean ('{post.problem.forward.name}')")
    if post.problem.forward.name != "laws":
        ax.plot(grid, folds_deflated(grid), color="k", ls="--", lw=0.8, label="paper: W = 0.940 (d/R)$^{-1/2}$")
    obs = post.problem.observation
    top = FOLDS_MIN + 2.0
    if check is not None:
        rng = np.random.default_rng(0)  # jitter only, for display
        take = rng.choice(len(x), size=min(len(x), 1500), replace=False)
        wrep = post.folds_replicated
        ax.scatter(x[take], wrep[take] + rng.uniform(-0.25, 0.25, len(take)), s=3, color="0.3", alpha=0.35,
                   label="posterior draws (d/R, replicated W)")
        ax.axhline(obs.folds, color="tab:red", lw=1.2, label=f"observed W = {obs.folds:g}")
        top = max(top, float(np.max(wrep)), obs.folds)
    else:
        q = np.quantile(x, [0.05, 0.95])
        ax.axvspan(q[0], q[1], color="0.8", alpha=0.5, label="90 % interval of d/R")
    top = max(top, float(np.nanmax(mean + sd)))
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))  # a short log axis: label 1, 2, 5 x 10^k
    ax.xaxis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlim(grid[0], grid[-1])
    ax.set_ylim(0, top + 1.5)
    ax.set_xlabel("relative thickness d/R")
    ax.set_ylabel("fold count W")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)


def _count_panel(ax, post, check) -> None:
    """P(replicated W = k) with the observed count and the 90 % predictive interval."""
    from matplotlib.ticker import MaxNLocator

    k, p = count_probabilities(post.folds_replicated)
    _shade_not_polygonal(ax, vertical=True)
    ax.axvspan(check.lo - 0.5, check.hi + 0.5, color="tab:blue", alpha=0.10, lw=0, label="90 % predictive interval")
    colours = np.where(k == check.observed, "tab:red", "0.55")
    ax.bar(k, p, width=0.85, color=colours, label="replicated W")
    ax.set_xlim(-0.5, max(k[-1], check.observed) + 1.5)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"P(W$_{{rep}}$ = {check.observed}) = {check.p_observed:.2f}  (observed: red)", fontsize=9)
    ax.set_xlabel("fold count W")
    ax.set_ylabel("probability")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=1, frameon=False)


def folds_predictive_figure(post, fig=None):
    """Posterior predictive of W (paper's law W = 0.940 (d/R)^-1/2 for the 'laws' forward model).

    Left: the forward model's W with the sd the likelihood used, posterior draws of (d/R, replicated
    W), the observed W. Right: the distribution of replicated W against the observed count. Counts
    below FOLDS_MIN (no polygon) are shaded."""
    fig = _figure(fig, figsize=(9.5, 4.6))
    ax, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.5, 1]})
    obs = post.problem.observation
    check = folds_check(post.folds_replicated, obs.folds if obs.uses_folds else None)
    _law_panel(ax, post, check)
    if check is not None:
        _count_panel(ax2, post, check)
    else:
        ax2.text(0.5, 0.5, "no fold count observed\n(state only)", ha="center", va="center", transform=ax2.transAxes)
        ax2.set_axis_off()
    fig.tight_layout()
    return fig


def poisson_figure(post, fig=None):
    """Prior versus posterior of nu: how far the data moved it."""
    fig = _figure(fig, figsize=(4.5, 3.0))
    ax = fig.subplots()
    lo, hi = post.problem.effective_priors.poisson
    bins = np.linspace(lo, hi, 29)
    ax.hist(post.prior_samples["poisson"], bins=bins, density=True, histtype="step", color="0.5", label="prior")
    ax.hist(post.samples["poisson"], bins=bins, density=True, histtype="stepfilled", alpha=0.5, color="tab:green", label="posterior")
    info = post.checks["poisson_information"]
    ax.set_title(f"\u03bd: sd ratio {info['sd_ratio']:.2f}, KL {info['kl_nats']:.2f} nats", fontsize=9)
    ax.set_xlabel("Poisson ratio \u03bd")
    ax.set_ylabel("probability density")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def trace_figure(post, fig=None):
    """Walker traces of the sampled parameters (burn-in shaded)."""
    chain = post.run.chain
    names = post.problem.names
    fig = _figure(fig, figsize=(8, 1.3 * len(names) + 0.6))
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    steps = np.arange(chain.shape[0])
    for k, ax in enumerate(axes):
        ax.plot(steps, chain[:, :, k], color="k", alpha=0.15, lw=0.5)
        ax.axvspan(0, post.diagnostics.burn, color="tab:orange", alpha=0.2, lw=0)
        ax.set_ylabel(AXIS_LABELS[names[k]], fontsize=8)
    axes[-1].set_xlabel("step")
    fig.tight_layout()
    return fig


def figure_png_base64(fig, dpi: int = 90) -> str:
    """PNG bytes of a figure, base64-encoded for an <img src="data:..."> tag."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return base64.b64encode(buf.getvalue()).decode("ascii")
