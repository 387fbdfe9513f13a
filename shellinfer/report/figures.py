"""Figures of a posterior. Each function takes ``fig=None`` and returns the matplotlib Figure."""

from __future__ import annotations

import base64
import io
import logging

import numpy as np

from ..forward import folds_deflated

log = logging.getLogger(__name__)

_AXIS_LABELS = {
    "log10_d_over_r": "log10 d/R",
    "poisson": "nu",
    "dv_over_v": "DeltaV/V",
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
    return np.column_stack([cols[n] for n in names]), [_AXIS_LABELS[n] for n in names]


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


def folds_predictive_figure(post, fig=None):
    """Posterior predictive of W against the paper's law W = 0.940 (d/R)^-1/2.

    Left: the law (with the forward model's +-sd band), posterior draws of (d/R, replicated W), the
    observed W. Right: the replicated W distribution against the observed count."""
    fig = _figure(fig, figsize=(9, 3.6))
    ax, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.6, 1]})
    dom = post.problem.forward.domain()
    lo, hi = dom.d_over_r_bounds(np.array([0.0]))
    grid = np.geomspace(lo.min() / 1.5, hi.max() * 1.2, 200)
    w = folds_deflated(grid)
    scatter = getattr(post.problem.forward, "folds_scatter", 1.0)
    ax.fill_between(grid, w - scatter, w + scatter, color="tab:blue", alpha=0.15, lw=0)
    ax.plot(grid, w, color="tab:blue", label="paper: W = 0.940 (d/R)^-1/2")
    x = post.samples["d_over_r"]
    rng = np.random.default_rng(0)  # jitter only, for display
    take = rng.choice(len(x), size=min(len(x), 1500), replace=False)
    obs = post.problem.observation
    if post.folds_replicated is not None:
        wrep = post.folds_replicated
        ax.scatter(x[take], wrep[take] + rng.uniform(-0.25, 0.25, len(take)), s=3, color="0.3", alpha=0.35, label="posterior predictive")
        ax.axhline(obs.folds, color="tab:red", lw=1.2, label=f"observed W = {obs.folds:g}")
        bins = np.arange(wrep.min() - 0.5, max(wrep.max(), obs.folds) + 1.5)
        ax2.hist(wrep, bins=bins, color="0.6", density=True, label="replicated W")
        ax2.axvline(obs.folds, color="tab:red", lw=1.5, label="observed")
        p = post.checks["folds_predictive"]["p_value"]
        ax2.set_title(f"posterior predictive p = {p:.2f}", fontsize=9)
        ax2.legend(fontsize=7)
    else:
        q = np.quantile(x, [0.05, 0.95])
        ax.axvspan(q[0], q[1], color="0.8", alpha=0.5, label="90 % interval of d/R")
        ax2.text(0.5, 0.5, "no fold count observed\n(state only)", ha="center", va="center", transform=ax2.transAxes)
        ax2.set_axis_off()
    ax.set_xscale("log")
    ax.set_xlabel("d/R")
    ax.set_ylabel("W (folds)")
    ax.set_ylim(0, max(np.max(w[grid > lo.min()]) * 1.1, (obs.folds or 0) + 3))
    ax.legend(fontsize=7, loc="upper right")
    ax2.set_xlabel("W")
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
    ax.set_title(f"nu: sd ratio {info['sd_ratio']:.2f}, KL {info['kl_nats']:.2f} nats", fontsize=9)
    ax.set_xlabel("nu")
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
        ax.set_ylabel(_AXIS_LABELS[names[k]], fontsize=8)
    axes[-1].set_xlabel("step")
    fig.tight_layout()
    return fig


def figure_png_base64(fig, dpi: int = 90) -> str:
    """PNG bytes of a figure, base64-encoded for an <img src="data:..."> tag."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return base64.b64encode(buf.getvalue()).decode("ascii")
