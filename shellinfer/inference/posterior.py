"""The posterior: samples, derived quantities, diagnostics, honesty flags; summary and chain files."""

from __future__ import annotations

import io
import json
import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..fileio import atomic_write_bytes
from .. import __version__
from ..errors import InputError
from ..conventions import LABELS, QUANTILES, UNITS  # noqa: F401 (their home; re-exported)
from ..laws import fvk_from
from .likelihood import draw_polygonal_counts
from .sampler import ChainRun, Problem, SamplerSettings, run_chain

log = logging.getLogger(__name__)

#: KL(posterior || prior) in nats below which a parameter counts as not identified by the data.
IDENTIFIED_KL = 0.1

def kl_from_samples(post: np.ndarray, prior: np.ndarray, bins: int = 20) -> float:
    """KL(posterior || prior) in nats from two samples, histograms on the prior's range.

    A plug-in estimate; its bias is about (bins - 1) / (2 n_eff), ~0.01 nats for our sample sizes."""
    lo, hi = np.min(prior), np.max(prior)
    if not hi > lo:
        return 0.0
    edges = np.linspace(lo, hi, bins + 1)
    p, _ = np.histogram(np.clip(post, lo, hi), edges)
    q, _ = np.histogram(prior, edges)
    p = p / p.sum()
    q = (q + 0.5) / (q + 0.5).sum()
    nz = p > 0
    return float(np.sum(p[nz] * np.log(p[nz] / q[nz])))


@dataclass(frozen=True)
class Diagnostics:
    autocorr_time: dict
    acceptance: float
    acceptance_min: float
    n_steps: int
    n_walkers: int
    burn: int
    thin: int
    n_samples: int
    run_over_tau: float
    converged: bool
    wall_s: float

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Posterior:
    """A finished inversion. ``samples`` maps quantity names (see UNITS) to posterior draws;
    ``prior_samples`` the same for the prior (sampled parameters only)."""

    problem: Problem
    run: ChainRun
    samples: dict
    prior_samples: dict
    identified: dict
    reasons: dict
    folds_replicated: np.ndarray | None
    checks: dict
    diagnostics: Diagnostics
    flags: tuple
    seed: int
    sampler_settings: SamplerSettings
    versions: dict = field(default_factory=dict)

    # ---- tables ---------------------------------------------------------------------------
    def summary(self) -> pd.DataFrame:
        """One row per quantity: median and 68 % / 90 % interval bounds, unit, identified."""
        rows = []
        for name in UNITS:
            if name not in self.samples and name not in self.reasons:
                continue
            row = {"quantity": name, "label": LABELS[name], "unit": UNITS[name], "identified": self.identified.get(name, False)}
            if row["identified"]:
                q = np.quantile(self.samples[name], list(QUANTILES.values()))
                row.update(dict(zip(QUANTILES, q)))
            else:
                row.update({k: np.nan for k in QUANTILES})
                row["reason"] = self.reasons.get(name, "")
            rows.append(row)
        return pd.DataFrame(rows)

    def parameter_json(self, name: str) -> dict:
        if not self.identified.get(name, False):
            return {"identified": False, "reason": self.reasons.get(name, "not constrained by the data")}
        q = np.quantile(self.samples[name], list(QUANTILES.values()))
        out = {k: float(v) for k, v in zip(QUANTILES, q)}
        out = {"median": out["median"], "q05": out["q05"], "q16": out["q16"], "q84": out["q84"], "q95": out["q95"]}
        out.update({"identified": True, "unit": UNITS[name]})
        return out

    def to_json_dict(self) -> dict:
        """The summary.json document (schema in docs/inference.md)."""
        p = self.problem
        params = {name: self.parameter_json(name) for name in ("d_over_r", "poisson", "young_pa", "thickness_um")}
        extra = {name: self.parameter_json(name) for name in UNITS if name not in params and (name in self.samples or name in self.reasons)}
        return {
            "parameters": params,
            "derived": extra,
            "diagnostics": self.diagnostics.to_dict(),
            "checks": self.checks,
            "flags": list(self.flags),
            "forward_model": {"name": p.forward.name, "version": p.forward.version, "description": p.forward.describe()},
            "observation": p.observation.to_dict(),
            "priors": {"requested": p.priors.to_dict(), "effective": p.effective_priors.to_dict()},
            "likelihood": {
                "state_error": p.likelihood_settings.state_error,
                "pressure_model_rel_sd": p.likelihood_settings.pressure_model_rel_sd,
            },
            "sampler": self.sampler_settings.to_dict(),
            "seed": self.seed,
            "versions": self.versions,
        }

    # ---- files ----------------------------------------------------------------------------
    def save_chain(self, path) -> None:
        """Write the full chain (npz) atomically: chain, log_prob, acceptance, names and the run's
        settings as JSON, so that ``infer --resume`` can continue it or re-plot it."""
        meta = json.dumps(self.to_json_dict(), default=_json_default)
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            chain=self.run.chain,
            log_prob=self.run.log_prob,
            acceptance=self.run.acceptance,
            names=np.array(self.problem.names),
            meta=np.array(meta),
        )
        atomic_write_bytes(path, buf.getvalue())

    def plot(self, fig=None):
        """Corner plot of the identified quantities (see shellinfer.report.figures)."""
        from ..report.figures import corner_figure

        return corner_figure(self, fig=fig)


def load_chain(path, problem: Problem) -> ChainRun:
    """A chain written by :meth:`Posterior.save_chain`, checked against this problem's parameters."""
    try:
        with np.load(path, allow_pickle=False) as z:
            names = tuple(str(n) for n in z["names"])
            run = ChainRun(z["chain"], z["log_prob"], z["acceptance"], np.full(len(names), np.nan), 0.0)
            meta = str(z["meta"]) if "meta" in z.files else "{}"
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"cannot read chain file {path}: {exc}") from None
    if names != problem.names:
        raise InputError(f"the chain in {path} samples {names}, this problem needs {problem.names}")
    saved = _saved_forward(meta)
    here = {"name": problem.forward.name, "version": problem.forward.version}
    if saved is not None and {k: saved.get(k) for k in here} != here:
        raise InputError(f"the chain in {path} was sampled with forward model '{saved.get('name')}' "
                         f"({saved.get('version')}), this run uses '{here['name']}' ({here['version']}): "
                         f"give --forward {saved.get('name')} to continue it")
    return run


def _saved_forward(meta_json: str) -> dict | None:
    """The forward model (name, version) a saved chain's metadata names; None where it names none."""
    try:
        meta = json.loads(meta_json)
    except ValueError:
        return None
    fm = meta.get("forward_model") if isinstance(meta, dict) else None
    return fm if isinstance(fm, dict) else None


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.bool_):
        return bool(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def write_json(path, doc: dict) -> None:
    atomic_write_bytes(path, (json.dumps(doc, indent=2, default=_json_default, allow_nan=False) + "\n").encode())


# ---- building the posterior -----------------------------------------------------------------


def _versions() -> dict:
    import emcee
    import scipy

    return {"shellinfer": __version__, "numpy": np.__version__, "scipy": scipy.__version__, "emcee": emcee.__version__}


def infer(problem: Problem, seed: int = 0, settings: SamplerSettings = SamplerSettings(), previous: ChainRun | None = None) -> Posterior:
    """Sample the posterior of ``problem`` and assemble a :class:`Posterior` (the library entry point)."""
    rng = np.random.default_rng(seed)
    eff = problem.effective_priors
    obs = problem.observation
    prior_theta = eff.draw(rng, settings.prior_draws, obs.has_pressure)
    run = run_chain(problem, settings, rng, previous)
    return assemble(problem, run, prior_theta, rng, seed, settings)


def _diagnostics(problem: Problem, run: ChainRun, settings: SamplerSettings) -> Diagnostics:
    n_steps = run.chain.shape[0]
    tau = run.autocorr_time
    tau_max = float(np.max(tau))
    burn = min(int(np.ceil(2 * tau_max)), n_steps // 2)
    thin = max(1, int(0.5 * np.min(tau)))
    n_samples = len(range(burn, n_steps, thin)) * run.chain.shape[1]
    run_over_tau = n_steps / tau_max if tau_max > 0 else np.inf
    acc = float(np.mean(run.acceptance))
    converged = bool(run_over_tau >= settings.tau_factor and acc >= 0.1)
    return Diagnostics(
        autocorr_time={n: float(t) for n, t in zip(problem.names, tau)},
        acceptance=acc,
        acceptance_min=float(np.min(run.acceptance)),
        n_steps=n_steps,
        n_walkers=run.chain.shape[1],
        burn=burn,
        thin=thin,
        n_samples=n_samples,
        run_over_tau=float(run_over_tau),
        converged=converged,
        wall_s=float(run.wall_s),
    )


def assemble(problem: Problem, run: ChainRun, prior_theta: np.ndarray, rng, seed: int, settings: SamplerSettings) -> Posterior:
    """Derived quantities, identification, predictive checks and flags from a finished chain."""
    obs = problem.observation
    forward = problem.forward
    diag = _diagnostics(problem, run, settings)
    theta = run.chain[diag.burn :: diag.thin].reshape(-1, run.chain.shape[2])
    flags = []
    if not diag.converged:
        msg = (
            f"chain not converged: run = {diag.run_over_tau:.0f} autocorrelation times (need >= {settings.tau_factor:g}), "
            f"acceptance {diag.acceptance:.2f}; treat the intervals as rough, or rerun with more steps / --resume"
        )
        log.warning(msg)
        flags.append(msg)

    def named(t):
        out = {"d_over_r": 10.0 ** t[:, 0], "poisson": t[:, 1], "dv_over_v": t[:, 2]}
        out["fvk"] = fvk_from(out["d_over_r"], out["poisson"])
        if t.shape[1] == 4:
            out["young_pa"] = 10.0 ** t[:, 3]
        return out

    samples = named(theta)
    prior = named(prior_theta)

    identified, reasons, checks = {}, {}, {}
    kls = {}
    for name in ("d_over_r", "poisson", "dv_over_v", "young_pa"):
        if name not in samples:
            continue
        coord = np.log10 if name in ("d_over_r", "young_pa") else (lambda a: a)
        kls[name] = kl_from_samples(coord(samples[name]), coord(prior[name]))
        identified[name] = kls[name] > IDENTIFIED_KL
        if not identified[name]:
            reasons[name] = f"posterior indistinguishable from the prior (KL = {kls[name]:.3f} nats < {IDENTIFIED_KL})"
    identified["fvk"] = identified["d_over_r"]
    if not identified["fvk"]:
        reasons["fvk"] = reasons["d_over_r"]
    if "young_pa" not in samples:
        identified["young_pa"] = False
        reasons["young_pa"] = (
            "at imposed volume Y3D does not change the shape; give a pressure "
            "(--pressure-pa, --pressure-sd-pa) to constrain it"
        )
    nu_prior_sd, nu_post_sd = float(np.std(prior["poisson"])), float(np.std(samples["poisson"]))
    checks["poisson_information"] = {
        "prior_sd": nu_prior_sd,
        "posterior_sd": nu_post_sd,
        "sd_ratio": nu_post_sd / nu_prior_sd,
        "kl_nats": kls["poisson"],
        "prior_mean": float(np.mean(prior["poisson"])),
        "posterior_mean": float(np.mean(samples["poisson"])),
    }
    checks["kl_nats"] = kls

    # Radius -> thickness (R's sd propagated sample by sample), then the 2D moduli.
    if obs.radius_um is not None:
        radius = rng.normal(obs.radius_um, obs.radius_sd_um or 0.0, len(theta))
        radius = np.abs(radius)  # a radius sd comparable to R would be meaningless anyway
        samples["thickness_um"] = samples["d_over_r"] * radius
        identified["thickness_um"] = identified["d_over_r"]
        if not identified["thickness_um"]:
            reasons["thickness_um"] = reasons["d_over_r"]
        if "young_pa" in samples:
            d_m = samples["thickness_um"] * 1e-6
            samples["stretch_modulus_n_per_m"] = samples["young_pa"] * d_m
            samples["bending_modulus_j"] = samples["young_pa"] * d_m**3 / (12.0 * (1.0 - samples["poisson"] ** 2))
            for k in ("stretch_modulus_n_per_m", "bending_modulus_j"):
                identified[k] = identified["young_pa"] and identified["d_over_r"]
                if not identified[k]:
                    reasons[k] = "needs both Y3D and d identified"
    else:
        identified["thickness_um"] = False
        reasons["thickness_um"] = "no capsule radius given (--radius-um); only d/R is inferred"

    # Posterior predictive checks.
    pred = forward.predict(samples["d_over_r"], samples["poisson"], samples["dv_over_v"])
    like = problem.likelihood
    p_state = like.state_probability(pred)
    checks["state_probability_mean"] = float(np.mean(p_state))
    folds_rep = None
    if obs.uses_folds:
        sd = like.folds_total_sd(pred)
        folds_rep = draw_polygonal_counts(rng, pred.folds_mean, sd)
        p_hi = float(np.mean(folds_rep >= obs.folds))
        p_lo = float(np.mean(folds_rep <= obs.folds))
        checks["folds_predictive"] = {
            "observed": obs.folds,
            "replicated_median": float(np.median(folds_rep)),
            "replicated_q05": float(np.quantile(folds_rep, 0.05)),
            "replicated_q95": float(np.quantile(folds_rep, 0.95)),
            "p_value": min(1.0, 2.0 * min(p_hi, p_lo)),
        }
        if checks["folds_predictive"]["p_value"] < 0.01:
            flags.append(
                f"W = {obs.folds:g} is inconsistent with the forward model anywhere in its range "
                f"(posterior predictive p = {checks['folds_predictive']['p_value']:.3g}); the fit is not trustworthy"
            )
    if obs.has_pressure:
        mean, sd = like.pressure_moments(theta, pred)
        rep = rng.normal(mean, sd)
        p = min(1.0, 2.0 * min(np.mean(rep >= obs.pressure_pa), np.mean(rep <= obs.pressure_pa)))
        checks["pressure_predictive"] = {"observed_pa": obs.pressure_pa, "replicated_median_pa": float(np.median(rep)), "p_value": float(p)}
        if p < 0.01:
            flags.append(f"the pressure is inconsistent with the forward model (posterior predictive p = {p:.3g})")
    if checks["state_probability_mean"] < 0.05:
        flags.append(
            f"the observed state '{obs.effective_state}' has posterior-mean probability {checks['state_probability_mean']:.3f} "
            "under the forward model: the data are inconsistent with it (or the state is misclassified)"
        )

    # Range flags: data outside the model, posterior piled at the edge of the model's range.
    dom = forward.domain()
    lo, hi = np.quantile(samples["fvk"], [0.05, 0.95])
    if hi > dom.fvk_max / 1.25 and np.mean(samples["fvk"] > dom.fvk_max / 1.25) > 0.2:
        flags.append(f"posterior piles up at the thin-shell edge of the forward model (gamma <= {dom.fvk_max:g}); the shell may be thinner than the model covers")
    if lo < dom.fvk_min * 1.25 and np.mean(samples["fvk"] < dom.fvk_min * 1.25) > 0.2:
        flags.append(f"posterior piles up at the thick-shell edge of the forward model (gamma >= {dom.fvk_min:g}); the shell may be thicker than the model covers")
    if obs.dv_over_v is not None and obs.dv_over_v > dom.dv_over_v_max:
        flags.append(f"dV/V = {obs.dv_over_v:g} is beyond the forward model's range (<= {dom.dv_over_v_max:g}, self-contact)")
    folds_range = getattr(forward, "folds_window", None)
    if obs.uses_folds and folds_range is not None:
        dv_med = float(np.median(samples["dv_over_v"]))
        if not (folds_range[0] <= dv_med <= folds_range[1]):
            flags.append(
                f"the W law was fitted for {folds_range[0]} <= dV/V <= {folds_range[1]}; at dV/V ~ {dv_med:.2f} it is "
                "extrapolated with a widened scatter"
            )
    if problem.effective_priors.truncated_poisson:
        flags.append(f"the nu prior was cut to the forward model's domain {list(problem.effective_priors.poisson)}")
    frac_post, frac_prior = float(np.mean(samples["poisson"] < -0.8)), float(np.mean(prior["poisson"] < -0.8))
    if frac_post > max(0.05, 1.5 * frac_prior):
        flags.append("part of the posterior lies at nu < -0.8, where the paper did not check its laws (extrapolation)")

    checks["consistent"] = not any(("inconsistent" in f) or ("piles up" in f) for f in flags)
    return Posterior(
        problem=problem,
        run=run,
        samples=samples,
        prior_samples=prior,
        identified=identified,
        reasons=reasons,
        folds_replicated=folds_rep,
        checks=checks,
        diagnostics=diag,
        flags=tuple(flags),
        seed=seed,
        sampler_settings=settings,
        versions=_versions(),
    )
