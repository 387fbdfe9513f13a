"""``shellinfer simulate``: one in-silico deflation (the forward solver)."""

from __future__ import annotations

import logging
import math
import os
import sys

from ..errors import ConvergenceError, InputError

log = logging.getLogger(__name__)


def register(subparsers):
    p = subparsers.add_parser(
        "simulate", help="deflate a triangulated elastic shell at imposed volume",
        description="Deflate a spherical shell of Foppl-von Karman number G and Poisson ratio NU from "
                    "DeltaV/V = 0 to DV-MAX, equilibrium after equilibrium (Quilliet 2012). Writes "
                    "DIR/trajectory.csv, DIR/summary.json, PLY meshes under DIR/meshes/ and "
                    "DIR/checkpoint.npz (for --resume).")
    p.add_argument("--fvk", type=float, required=True, metavar="G", help="Foppl-von Karman number Y2D R^2 / kappa")
    p.add_argument("--poisson", type=float, required=True, metavar="NU", help="Poisson ratio, in (-1, 1)")
    p.add_argument("--vertices", type=int, default=None, metavar="N",
                   help="mesh size, rounded to the nearest icosphere (642, 2562, 10242, 40962, ...); "
                        "default from fvk: 10242 up to fvk ~ 1e5, 40962 beyond")
    p.add_argument("--dv-max", type=float, default=0.8, metavar="X", help="final DeltaV/V (default 0.8)")
    p.add_argument("--step-max", type=float, default=0.02, metavar="S", help="largest volume step (default 0.02)")
    p.add_argument("--seed", type=int, default=0, help="seed of the symmetry-breaking perturbation")
    p.add_argument("--mesh-at", type=float, nargs="*", default=None, metavar="DV",
                   help="DeltaV/V values at which to export meshes (default 0.05 0.1 0.2 ... 0.8)")
    p.add_argument("--fold-probes", type=float, nargs="*", default=(), metavar="DV",
                   help="DeltaV/V values at which, once polygonal, caps with W+1..W+3 folds are relaxed at "
                        "the same volume and the lowest-energy state is continued (fold-branch selection; "
                        "default: none, strict quasi-static continuation). E.g. 0.3 0.4 0.5 0.6 0.7")
    p.add_argument("--hold-release", type=float, default=None, metavar="F",
                   help="re-solve without the dimple hold (and re-anchor it) whenever its reaction exceeds F "
                        "times |DeltaP| (e.g. 0.05; default: never)")
    p.add_argument("--bending", choices=("koiter", "koiter-tan", "cotangent", "cotangent-perp"), default="koiter",
                   help="minimised bending energy: koiter (midedge discrete Koiter, default), koiter-tan (the "
                        "same with tan(theta/2) hinges: a fold of the mesh costs unbounded energy), cotangent (the "
                        "paper's vertex form on the cotangent mean-curvature vector) or cotangent-perp (its "
                        "normal part only, Surface Evolver's star_perp form: has spurious mesh modes)")
    p.add_argument("--stop-when-folded", action="store_true",
                   help="end at the first equilibrium with faces folded past 90 deg onto each other (the mesh "
                        "no longer resolves the shape there; table runs do this)")
    p.add_argument("--refine", nargs="+", choices=("hinge", "dimple"), default=None, metavar="RULE",
                   help="refine the mesh locally between equilibria after the first buckling, where RULE "
                        "marks faces: hinge (hinges turning more than --refine-hinge-deg), dimple (the inverted "
                        "cap and its rim); the equilibrium is re-solved on the refined mesh (default: no refinement)")
    p.add_argument("--refine-hinge-deg", type=float, default=None, metavar="DEG",
                   help="hinge rule's bound in degrees (default: the resolution bound, 20)")
    p.add_argument("--refine-max-levels", type=int, default=None, metavar="L",
                   help="times a region may be refined (default 1)")
    p.add_argument("--refine-max-vertices", type=int, default=None, metavar="N",
                   help="no refinement whose mesh would have more vertices (default 40962)")
    p.add_argument("--refine-min-edge", type=float, default=None, metavar="E",
                   help="no face refined whose longest rest edge is below E (units of R; default 0)")
    p.add_argument("--linear-solver", choices=("auto", "scipy"), default="auto",
                   help="auto: MKL PARDISO when installed (fast, with inertia), else scipy SuperLU")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in DIR from its checkpoint (DIR/checkpoint.npz, saved every "
                        "30 s of computing and on an interrupt); the other arguments must be the "
                        "interrupted run's, except --dv-max, which may be larger (a finished run continued deeper)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=run)


def _validate(args):
    if not (math.isfinite(args.fvk) and args.fvk > 0):
        raise InputError(f"--fvk must be a positive number, got {args.fvk}")
    if not (-1.0 < args.poisson < 1.0):
        raise InputError(f"--poisson must lie in (-1, 1), got {args.poisson}")
    if not (0.0 < args.dv_max < 1.0):
        raise InputError(f"--dv-max must lie in (0, 1), got {args.dv_max}")
    if not (0.0 < args.step_max <= 0.05):
        raise InputError(f"--step-max must lie in (0, 0.05], got {args.step_max}")
    if args.hold_release is not None and not args.hold_release > 0:
        raise InputError(f"--hold-release must be positive, got {args.hold_release}")
    if any(not (0.0 < v < 1.0) for v in args.fold_probes):
        raise InputError(f"--fold-probes values must lie in (0, 1), got {list(args.fold_probes)}")
    if args.refine is None and any(v is not None for v in (args.refine_hinge_deg, args.refine_max_levels,
                                                           args.refine_max_vertices, args.refine_min_edge)):
        raise InputError("--refine-hinge-deg, --refine-max-levels, --refine-max-vertices and --refine-min-edge "
                         "need --refine")
    if args.refine is not None and args.fold_probes:
        raise InputError("--refine and --fold-probes cannot be combined (the probes need icospheres)")
    if args.vertices is not None and not (12 <= args.vertices <= 200000):
        raise InputError(f"--vertices must lie in [12, 200000], got {args.vertices}")
    out = os.path.abspath(args.out)
    try:
        os.makedirs(out, exist_ok=True)
        probe = os.path.join(out, ".write-test")
        with open(probe, "w"):
            pass
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"cannot write to output directory {args.out}: {exc.strerror or exc}") from None
    return out


def run(args) -> int:
    out = _validate(args)
    from ..solver import simulate
    from ..solver.newton import NewtonSettings
    from ..solver.checkpoint import CheckpointError
    from ..solver.simulate import DEFAULT_MESH_DV

    refine = None
    if args.refine is not None:
        from ..solver.refine import RefineSettings

        given = dict(hinge_deg=args.refine_hinge_deg, max_levels=args.refine_max_levels,
                     max_vertices=args.refine_max_vertices, min_edge=args.refine_min_edge)
        try:
            refine = RefineSettings(rules=tuple(dict.fromkeys(args.refine)),
                                    **{k: v for k, v in given.items() if v is not None})
        except ValueError as exc:
            raise InputError(f"--refine: {exc}") from None
    mat_note = 12 * (1 - args.poisson**2) / args.fvk
    if args.poisson > 0.5 or mat_note > 0.01:
        log.warning("outside the thin isotropic shell range (nu <= 1/2, 12(1-nu^2)/fvk << 1): "
                    "the surface model then describes no isotropic thin shell (Quilliet 2012, sec. 2)")
    try:
        res = simulate(args.fvk, args.poisson, vertices=args.vertices, dv_max=args.dv_max, seed=args.seed,
                       out_dir=out, progress=not args.no_progress and sys.stderr.isatty(),
                       mesh_dv=tuple(args.mesh_at) if args.mesh_at is not None else DEFAULT_MESH_DV,
                       newton=NewtonSettings(backend=args.linear_solver), step_max=args.step_max,
                       fold_probe_dv=tuple(args.fold_probes), hold_release=args.hold_release,
                       bending=args.bending, resume=args.resume, stop_when_folded=args.stop_when_folded,
                       refine=refine)
    except CheckpointError as exc:
        raise InputError(f"cannot resume: {exc}" if args.resume else str(exc)) from None
    except KeyboardInterrupt:
        sys.stderr.write(f"shellinfer: interrupted; the equilibria finished so far are in {out}/trajectory.csv; "
                         f"continue with the same command and --resume\n")
        return 130
    s = res.summary
    fmt = lambda v: "none" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))  # noqa: E731
    mesh = s["mesh"]
    ended = (f", refined {sum(r['outcome'] == 'refined' for r in mesh['refinements'])} times to {mesh['vertices']}"
             if mesh["refined"] else "")
    print(f"{s['steps']} equilibria to dV/V = {s['dv_reached']:.3f} on {s['vertices']} vertices{ended} "
          f"in {s['wall_seconds']:.1f} s ({s['stop_reason']})")
    print(f"first buckling dV/V = {fmt(s.get('buckle1_dv_over_v'))} (theory {s['theory']['buckle1_dv_over_v']:.4g}), "
          f"DeltaP/DeltaP_L = {fmt(s.get('buckle1_pressure_over_landau'))} "
          f"(theory {s['theory']['buckle1_pressure_over_landau']:.4g})")
    print(f"second buckling dV/V = {fmt(s.get('buckle2_dv_over_v'))}, W_deflated = {fmt(s.get('folds_deflated'))}, "
          f"min DeltaP/DeltaP_L after buckling = {fmt(s.get('pressure_min_over_landau'))}")
    print(f"results in {out}")
    if s["stop_reason"] != "reached dv_max":
        raise ConvergenceError(f"deflation stopped early: {s['stop_reason']} (results so far in {out})")
    return 0
