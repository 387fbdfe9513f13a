"""`shellinfer infer`: posterior of d/R, nu (and Y3D with a pressure) from W, dV/V, state, pressure.

Writes DIR/summary.json, DIR/report.html and DIR/chain.npz. The options shared with `analyse` are
defined here (add_inference_arguments / problem_from_args / write_outputs).
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger(__name__)


def add_inference_arguments(p, *, measured: bool = False) -> None:
    """Options common to infer and analyse. With ``measured``, data options override the image's."""
    from ..forward import DEFAULT_FORWARD, FORWARD_CHOICES
    from ..inference.observation import STATES

    over = " (overrides the measured value)" if measured else ""
    g = p.add_argument_group("observation")
    g.add_argument("--folds", type=float, metavar="W", help="observed fold count W (s-cones)" + over)
    g.add_argument("--folds-sd", type=float, metavar="S", help="measurement sd of W (default: exact count)" + over)
    g.add_argument("--dv-over-v", type=float, metavar="X", help="relative volume change DeltaV/V" + over)
    g.add_argument("--dv-sd", type=float, metavar="S", help="sd of DeltaV/V (default 0.03 when a value is given)" + over)
    g.add_argument("--state", choices=STATES, help="shape state (default: polygonal if W > 0)" + over)
    g.add_argument("--radius-um", type=float, metavar="R", help="capsule radius in micrometres (gives the thickness d)" + over)
    g.add_argument("--radius-sd-um", type=float, metavar="S", help="sd of the radius in micrometres" + over)
    g.add_argument("--pressure-pa", type=float, metavar="P", help="pressure difference P_ext - P_int in Pa (identifies Y3D)")
    g.add_argument("--pressure-sd-pa", type=float, metavar="S", help="sd of the pressure in Pa")
    g = p.add_argument_group("model and priors")
    g.add_argument("--forward", choices=FORWARD_CHOICES, default=None, help=f"forward model (default: {DEFAULT_FORWARD})")
    g.add_argument("--table", metavar="PATH", help="lookup table manifest or folder for --forward tables (default: the shipped table)")
    g.add_argument("--poisson-range", type=float, nargs=2, metavar=("A", "B"), default=(-0.9, 0.5), help="uniform prior on nu (default -0.9 0.5; within (-1, 0.5])")
    g.add_argument("--d-over-r-range", type=float, nargs=2, metavar=("A", "B"), help="log-uniform prior range of d/R (default: the forward model's range)")
    g.add_argument("--young-range-pa", type=float, nargs=2, metavar=("A", "B"), default=(1e3, 1e11), help="log-uniform prior range of Y3D in Pa (default 1e3 1e11)")
    g.add_argument("--pressure-model-rel-sd", type=float, default=0.10, metavar="S", help="extra relative model uncertainty of the pressure (default 0.10)")
    g.add_argument("--state-error", type=float, default=0.02, metavar="EPS", help="state misclassification rate (default 0.02)")
    g = p.add_argument_group("sampler and output")
    g.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g.add_argument("--walkers", type=int, default=32, help="emcee walkers (default 32)")
    g.add_argument("--max-steps", type=int, default=10000, help="longest chain (default 10000)")
    g.add_argument("--resume", metavar="CHAIN", help="continue (or re-plot) the chain in this chain.npz")
    g.add_argument("--no-report", action="store_true", help="write summary.json and the chain only")
    g.add_argument("--out", required=True, metavar="DIR", help="output folder")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "infer",
        help="posterior of d/R, nu (and Y3D) from a fold count, dV/V, state, pressure",
        description="Bayesian inversion of one capsule's observations with the paper's laws (with the refined "
                    "solver's fold count by default, or the paper's fold law) or the lookup tables.",
    )
    add_inference_arguments(p)
    p.set_defaults(func=run)


def observation_from_args(args, base: dict | None = None):
    """An Observation from the CLI options, over ``base`` (measured values) where given."""
    from ..inference import Observation

    values = dict(base or {})
    for key, attr in (
        ("folds", "folds"),
        ("folds_sd", "folds_sd"),
        ("dv_over_v", "dv_over_v"),
        ("dv_over_v_sd", "dv_sd"),
        ("state", "state"),
        ("radius_um", "radius_um"),
        ("radius_sd_um", "radius_sd_um"),
        ("pressure_pa", "pressure_pa"),
        ("pressure_sd_pa", "pressure_sd_pa"),
    ):
        v = getattr(args, attr, None)
        if v is not None:
            values[key] = v
    return Observation(**values)


def problem_from_args(args, observation):
    from ..errors import InputError
    from ..forward import make_forward
    from ..inference import LikelihoodSettings, Priors, Problem

    if not (0 <= args.state_error < 1):
        raise InputError(f"--state-error must lie in [0, 1), got {args.state_error}")
    if args.pressure_model_rel_sd < 0:
        raise InputError(f"--pressure-model-rel-sd must be >= 0, got {args.pressure_model_rel_sd}")
    priors = Priors(
        d_over_r_range=tuple(args.d_over_r_range) if args.d_over_r_range else None,
        poisson_range=tuple(args.poisson_range),
        young_range_pa=tuple(args.young_range_pa),
    )
    return Problem(observation, make_forward(args.forward, args.table), priors, LikelihoodSettings(args.state_error, args.pressure_model_rel_sd))


def prepare_out(path) -> str:
    from ..errors import InputError

    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(f"--out {path} exists and is not a folder")
    os.makedirs(path, exist_ok=True)
    return path


def sample_from_args(args, problem):
    from ..inference import SamplerSettings, infer, load_chain

    settings = SamplerSettings(nwalkers=args.walkers, max_steps=args.max_steps, min_steps=min(1000, args.max_steps))
    previous = load_chain(args.resume, problem) if args.resume else None
    return infer(problem, seed=args.seed, settings=settings, previous=previous)


def write_outputs(args, post, *, out: str | None = None, quiet: bool = False, extra: dict | None = None,
                  report_kw: dict | None = None) -> None:
    """summary.json (+ ``extra`` top-level keys), chain.npz, report.html in ``out`` (default --out);
    one summary line per quantity on stdout unless ``quiet``."""
    from ..inference import write_json

    out = out or args.out
    doc = post.to_json_dict()
    doc.update(extra or {})
    post.save_chain(os.path.join(out, "chain.npz"))
    write_json(os.path.join(out, "summary.json"), doc)
    if not args.no_report:
        from ..report import write_report

        write_report(os.path.join(out, "report.html"), post, **(report_kw or {}))
    if quiet:
        return
    for name in ("d_over_r", "poisson", "young_pa", "thickness_um"):
        q = doc["parameters"][name]
        if q["identified"]:
            print(f"{name:13s} {q['median']:.4g}  (90 %: {q['q05']:.4g} .. {q['q95']:.4g}) {q['unit'] if q['unit'] != '1' else ''}")
        else:
            print(f"{name:13s} not identified ({q['reason']})")
    for flag in post.flags:
        print(f"warning: {flag}")
    print(f"wrote {out}/summary.json, chain.npz" + ("" if args.no_report else ", report.html"))


def run(args) -> int:
    observation = observation_from_args(args)
    problem = problem_from_args(args, observation)
    prepare_out(args.out)
    post = sample_from_args(args, problem)
    write_outputs(args, post, report_kw={"title": "shellinfer infer"})
    return 0
