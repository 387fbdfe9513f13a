"""`shellinfer tables build|laws|info`: sweep the solver into lookup tables, fit the paper's laws, describe."""

from __future__ import annotations

import argparse
import logging

log = logging.getLogger(__name__)


def _floats(text):
    """Numbers of one command-line word; '1e3,1e4' and the quoted '1e3 1e4' of older scripts also work."""
    try:
        return tuple(float(x) for x in text.replace(",", " ").split())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from exc


class _Numbers(argparse.Action):
    """A list option given the usual way (``--fvk 800 1500``): the words' numbers, flattened."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, tuple(x for word in values for x in word))


def register(subparsers):
    parser = subparsers.add_parser("tables", help="build, fit and describe the solver's lookup tables",
                                   description=__doc__)
    sub = parser.add_subparsers(dest="tables_command", metavar="ACTION")
    parser.set_defaults(func=_no_action)

    b = sub.add_parser("build", help="run the solver over an (fvk, nu) grid (resumable) and assemble the table")
    b.add_argument("--store", help="run store directory (default: <lookup_tables>/runs)")
    b.add_argument("--out", help="table output directory (default: the lookup_tables package directory)")
    b.add_argument("--name", default="sweep", help="table name (files <name>.*; default: sweep, the one load_table() reads)")
    b.add_argument("--fvk-min", type=float, default=8e2)
    b.add_argument("--fvk-max", type=float, default=5e5)
    b.add_argument("--n-fvk", type=int, default=12, help="log-spaced fvk values (default 12)")
    b.add_argument("--fvk", type=_floats, nargs="+", action=_Numbers, metavar="G",
                   help="explicit fvk values instead of log spacing, e.g. --fvk 1e3 1e4")
    b.add_argument("--poisson", type=_floats, nargs="+", action=_Numbers, default=(-0.8, -0.5, 0.0, 0.3, 0.5),
                   metavar="NU", help="Poisson ratios (default -0.8 -0.5 0 0.3 0.5)")
    b.add_argument("--seeds", type=int, default=3, help="seeds per point where W scatters (fvk >= 4170)")
    b.add_argument("--seeds-below-buckle2", type=int, default=1, help="seeds per point below fvk 4170")
    b.add_argument("--vertices", type=int, help="force one icosphere for every run (default: edge <= 0.4 sqrt(dR), >= 10242)")
    b.add_argument("--dv-max", type=float, default=0.8, help="deflate down to this dV/V (default 0.8)")
    b.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    b.add_argument("--threads-per-run", type=int, default=1, help="BLAS threads per local worker (default 1)")
    b.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786 (needs dask[distributed])")
    b.add_argument("--max-runs", type=int, help="compute at most this many runs now (resume later)")
    b.add_argument("--no-assemble", action="store_true", help="only run the sweep, do not write the table")
    b.add_argument("--dry-run", action="store_true", help="print the plan (runs, meshes, done/to do) and stop")
    b.add_argument("--run-fn", help=argparse.SUPPRESS)  # module:function, for the machinery's tests only
    b.add_argument("--allow-test-double", action="store_true", help=argparse.SUPPRESS)
    b.set_defaults(func=run_build)

    law = sub.add_parser("laws", help="fit the paper's master curves to a table -> DIR/laws.json + figures")
    law.add_argument("--table", help="table manifest or directory (default: the shipped table)")
    law.add_argument("--out", required=True, help="output directory")
    law.add_argument("--no-figures", action="store_true")
    law.add_argument("--allow-test-double", action="store_true", help=argparse.SUPPRESS)
    law.set_defaults(func=run_laws)

    info = sub.add_parser("info", help="what a table covers, by which solver version; progress of a run store")
    info.add_argument("--table", help="table manifest or directory (default: the shipped table)")
    info.add_argument("--store", help="also report the runs of this run store")
    info.add_argument("--allow-test-double", action="store_true", help=argparse.SUPPRESS)
    info.set_defaults(func=run_info)


def _no_action(args):
    from ..errors import InputError

    raise InputError("tables needs an action: build, laws or info (see `shellinfer tables -h`)")


def _grid(args):
    from ..tables import GridSpec

    return GridSpec(fvk_min=args.fvk_min, fvk_max=args.fvk_max, n_fvk=args.n_fvk, poisson=tuple(args.poisson),
                    seeds=args.seeds, seeds_below_buckle2=args.seeds_below_buckle2, vertices=args.vertices,
                    dv_max=args.dv_max, fvk_values=args.fvk)


def _load_run_fn(text):
    import importlib

    from ..errors import InputError

    module, _, name = text.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"cannot import run function {text!r}: {exc}") from exc


def run_build(args) -> int:
    from pathlib import Path

    from ..sweep import plan, run_sweep
    from ..tables import RunStore, assemble, edge_over_sqrt_dr, shipped_tables_dir

    grid = _grid(args)
    specs = grid.runs()
    out = Path(args.out) if args.out else shipped_tables_dir()
    store = RunStore(args.store if args.store else out / "runs")
    if args.dry_run:
        done, corrupt, missing = plan(specs, store)
        print(f"{len(specs)} runs in the grid ({len(grid.fvk_grid())} fvk x {len(grid.poisson)} nu, seeds "
              f"{grid.seeds_below_buckle2}/{grid.seeds}); store {store.root}: {len(done)} done, "
              f"{len(corrupt)} corrupt, {len(missing)} to compute")
        for fvk in grid.fvk_grid():
            meshes = sorted({(s.poisson, s.vertices) for s in specs if s.fvk == fvk})
            text = ", ".join(f"nu={nu:g}: {v} (edge/sqrt(dR)={edge_over_sqrt_dr(v, fvk, nu):.2f})" for nu, v in meshes)
            print(f"  fvk={fvk:.4g}: {text}")
        return 0
    run_fn = _load_run_fn(args.run_fn) if args.run_fn else None
    report = run_sweep(specs, store, run_fn=run_fn, workers=args.workers, dask=args.dask,
                       threads_per_run=args.threads_per_run, max_runs=args.max_runs)
    print(f"sweep ({report.executor}): {len(report.computed)} computed, {len(report.already_done)} already done, "
          f"{len(report.discarded)} corrupt recomputed, {len(report.failed)} failed, {len(report.pending)} pending; "
          f"{report.wall_seconds:.1f} s")
    for run_id, error in report.failed:
        print(f"  failed {run_id}: {error}")
    if not args.no_assemble:
        manifest = assemble(store, specs, out, name=args.name, allow_test_double=args.allow_test_double)
        print(f"table written: {manifest}")
    return 0 if not report.failed else 1


def run_laws(args) -> int:
    from ..tables import load_table
    from ..tables.laws import write_laws

    table = load_table(args.table, allow_test_double=args.allow_test_double)
    path = write_laws(table, args.out, figures=not args.no_figures)
    import json

    laws = json.loads(path.read_text())
    for key in ("folds_exponent", "folds_prefactor_fixed_exponent", "buckle1_ratio_median", "buckle2_prefactor",
                "buckle2_exponent", "pressure_min_prefactor_fixed"):
        value = laws.get(key)
        print(f"{key}: {'n/a' if value is None else f'{value:.4g}'}")
    print(f"laws written: {path}")
    return 0


def run_info(args) -> int:
    from ..errors import TableError
    from ..tables import RunStore, load_table

    status = 0
    try:
        print(load_table(args.table, allow_test_double=args.allow_test_double).describe())
    except TableError as exc:
        if not args.store:
            raise
        print(f"table: {exc}")
        status = 1
    if args.store:
        store = RunStore(args.store)
        done = store.finished()
        versions = {}
        for spec in done:
            v = store.read(spec).record.get("solver_version")
            versions[v] = versions.get(v, 0) + 1
        print(f"run store {store.root}: {len(done)} verified run(s); solver versions {versions or '-'}")
        from ..tables import GridSpec

        default = GridSpec().runs()
        n_default = sum(store.is_done(s) for s in default)
        print(f"  default grid (`shellinfer tables build` without grid options): {n_default}/{len(default)} runs done")
        fvks = sorted({s.fvk for s in done})
        for fvk in fvks:
            nus = sorted({(s.poisson, s.vertices) for s in done if s.fvk == fvk})
            print(f"  fvk={fvk:.4g}: " + ", ".join(f"nu={nu:g}/{v}v" for nu, v in nus))
        for c in store.inflight():
            if "error" in c:
                print(f"  in flight {c['run_id']}: unreadable checkpoint ({c['error']})")
            else:
                print(f"  in flight {c['run_id']}: checkpoint at dV/V {c['dv_over_v']:.4f}, {c['equilibria']} "
                      f"equilibria, {c['elapsed_seconds'] / 60:.1f} min computed (solver {c['solver_version']}, "
                      f"{c['resumes']} resume(s)); `tables build` continues it")
        status = 0
    return status
