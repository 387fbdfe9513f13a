"""Benchmark of the forward solver (not a test): full deflations, timed, new and old side by side.

    python benchmarks/bench_solver.py [--vertices 10242] [--fvk 9330] [--poisson 0.3] [--dv-max 0.8]
                                      [--bending koiter|cotangent|cotangent-perp] [--seed 0]
                                      [--old-python PATH] [--rounds 1] [--only new|old]
                                      [--out DIR] [--resume] [--krylov] [--keep DIR]
                                      [--set NAME=VALUE ...]

Each deflation runs in its own process (its peak memory is its own): with ``--old-python`` (the
interpreter of another install of shellinfer, e.g. a virtual environment whose package points at a
``git worktree`` of an earlier commit) the old and the new solver alternate, ``--rounds`` times
(the order flips each round: the machine is shared and noisy), and one table prints both. Per run:
wall time, equilibria, Newton iterations, factorisations (and analyses), the time in
factorisations and in derivatives, the rest, peak memory (max RSS), the buckling points, W and the
three costliest equilibria; then whether the two trajectories agree (same equilibria, states, W,
largest relative pressure and energy difference). Targets (issue 20): <= 60 s and <= 2 GB at 10,242
vertices on 2 cores; <= 10 min and <= 6 GB at 40,962.

``--keep DIR``: each run's trajectory and summary copied to DIR (the scratch folders are removed).
``--krylov``: the new solver with its Krylov steps (``NewtonSettings(krylov=True)``, off by default;
docs/solver.md). ``--only new --out DIR --resume``: one run of the new solver writing its trajectory, summary and
checkpoint to DIR, continued from DIR's checkpoint when there is one (long runs, e.g. 40,962
vertices, in the background).
"""

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from overrides import split_overrides


def child(args):
    """One timed deflation in this process; prints one JSON line (the last line of stdout)."""
    from shellinfer.solver import simulate
    import shellinfer.solver.newton as newton

    # Compile the numba kernels outside the timed region (cached on disk afterwards).
    simulate(1000, 0.3, vertices=42, dv_max=0.002, bending=args.bending)
    out = Path(args.out)
    resume = bool(args.resume and (out / "checkpoint.npz").exists())
    newton_settings = None
    if args.krylov:
        from shellinfer.solver.newton import NewtonSettings

        newton_settings = NewtonSettings(krylov=True)
    if args.set:
        _override_deflation_settings(args.set)
    t0 = time.perf_counter()
    res = simulate(args.fvk, args.poisson, vertices=args.vertices, dv_max=args.dv_max, seed=args.seed,
                   out_dir=out, bending=args.bending, resume=resume, final_mesh=False, mesh_dv=(),
                   newton=newton_settings)
    wall = time.perf_counter() - t0
    s, tr = res.summary, res.trajectory
    c = s["counters"]
    per = tr["wall_seconds"].diff().fillna(tr["wall_seconds"].iloc[0])
    kry = _checkpoint_counters(out)
    top = per.sort_values(ascending=False).index[:3]
    print(json.dumps(dict(
        code=str(Path(newton.__file__).parent), settings_set=args.set, vertices=s["vertices"], equilibria=s["steps"],
        dv_reached=s["dv_reached"], stop_reason=s["stop_reason"], resumed=resume,
        wall_s=wall, run_wall_s=s["wall_seconds"], newton_iterations=c["newton_iterations"],
        factorizations=c["factorizations"], analyses=c.get("analyses"), gradient_checks=c.get("gradient_checks"),
        factor_s=c["factor_seconds"], derivatives_s=c["derivative_seconds"], escapes=c["escapes"],
        krylov_steps=kry.get("krylov_solves"), krylov_iterations=kry.get("krylov_iterations"),
        krylov_fallbacks=kry.get("krylov_fallbacks"), krylov_s=kry.get("krylov_seconds"),
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        buckle1_dv_over_v=s["buckle1_dv_over_v"], buckle1_pressure_over_landau=s["buckle1_pressure_over_landau"],
        buckle1_theory=s["theory"]["buckle1_dv_over_v"], buckle2_dv_over_v=s["buckle2_dv_over_v"],
        folds_deflated=s["folds_deflated"], trajectory=str(out / "trajectory.csv"),
        slowest=[f"dV/V {tr.dv_over_v[i]:.4f}: {per[i]:.1f} s, {int(tr.newton_iterations[i])} its" for i in top])))


def _override_deflation_settings(pairs):
    """The child's DeflationSettings with ``--set NAME=VALUE`` fields (numbers, true/false, or
    comma-separated tuples; ``newton.NAME`` for NewtonSettings fields) in place of their defaults:
    simulate() builds its settings through this."""
    import dataclasses
    import importlib

    simulate_module = importlib.import_module("shellinfer.solver.simulate")  # the package exports simulate()

    deflation, newton = split_overrides(pairs)
    base = simulate_module.DeflationSettings

    def settings(**kw):
        s = base(**kw)
        return dataclasses.replace(s, newton=dataclasses.replace(s.newton, **newton), **deflation)

    simulate_module.DeflationSettings = settings


def _checkpoint_counters(out: Path) -> dict:
    """The work counters as the run's final checkpoint holds them (all of linalg.WorkCounters; the
    summary lists only some): empty when there is none."""
    import numpy as np

    try:
        with np.load(out / "checkpoint.npz") as z:
            return json.loads(np.asarray(z["meta"], dtype=np.uint8).tobytes().decode())["counters"]
    except (OSError, KeyError, ValueError):
        return {}


def run_one(python, args, out, krylov=False, overrides=()):
    """One child run with the given interpreter, writing to ``out`` (cwd outside the repository:
    its root would shadow the installed package); returns its JSON record. ``krylov``: the new
    solver with its Krylov steps on (NewtonSettings.krylov; an old install has no such setting);
    ``overrides``: DeflationSettings fields as NAME=VALUE (the new solver's ``--set``)."""
    cmd = [python, os.path.abspath(__file__), "--child", "--vertices", str(args.vertices), "--fvk", str(args.fvk),
           "--poisson", str(args.poisson), "--dv-max", str(args.dv_max), "--seed", str(args.seed),
           "--bending", args.bending, "--out", str(out)] + (["--resume"] if args.resume else []) + (
           ["--krylov"] if krylov else []) + (["--set", *overrides] if overrides else [])
    proc = subprocess.run(cmd, cwd=tempfile.gettempdir(), capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"bench_solver: the run with {python} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def agreement(new: dict, old: dict) -> dict:
    """How far the two trajectories are apart."""
    import numpy as np
    import pandas as pd

    a, b = pd.read_csv(new["trajectory"]), pd.read_csv(old["trajectory"])
    n = min(len(a), len(b))
    def rel(col):  # over the rows where the old value is not zero to rounding (the undeformed sphere)
        x, y = a[col][:n].to_numpy(), b[col][:n].to_numpy()
        keep = np.abs(y) > 1e-9 * np.abs(y).max()
        return float(np.max(np.abs(x[keep] - y[keep]) / np.abs(y[keep])))

    return dict(same_equilibria=len(a) == len(b), same_states=bool((a.state[:n] == b.state[:n]).all()),
                same_w=bool((a.folds[:n] == b.folds[:n]).all()), same_stable=bool((a.stable[:n] == b.stable[:n]).all()),
                same_iterations=bool((a.newton_iterations[:n] == b.newton_iterations[:n]).all()),
                pressure_max_rel_diff=rel("pressure_over_landau"), energy_max_rel_diff=rel("energy_total"),
                differ=[f"dV/V {a.dv_over_v[i]:.4f}: {a.state[i]} W {a.folds[i]} / {b.state[i]} W {b.folds[i]}"
                        for i in range(n) if a.state[i] != b.state[i] or a.folds[i] != b.folds[i]])


ROWS = ("wall_s", "equilibria", "newton_iterations", "factorizations", "analyses", "gradient_checks", "factor_s",
        "derivatives_s", "krylov_steps", "krylov_iterations", "krylov_fallbacks", "krylov_s",
        "other_s", "peak_rss_mb", "buckle1_dv_over_v", "buckle1_pressure_over_landau",
        "buckle2_dv_over_v", "folds_deflated", "dv_reached", "stop_reason")


def show(runs):
    """One table: a column per run."""
    for r in runs:
        r["other_s"] = r["wall_s"] - r["factor_s"] - r["derivatives_s"] - (r.get("krylov_s") or 0.0)
    names = [f"{r['label']}#{r['round']}" for r in runs]
    print(f"{'':>30}  " + "  ".join(f"{n:>14}" for n in names))
    for key in ROWS:
        cells = []
        for r in runs:
            v = r.get(key)
            cells.append(f"{v:>14.4g}" if isinstance(v, float) else f"{str(v)[:14]:>14}")
        print(f"{key:>30}  " + "  ".join(cells))
    for r, n in zip(runs, names):
        print(f"{n}: {r['code']}; slowest: " + "; ".join(r["slowest"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=10242)
    ap.add_argument("--fvk", type=float, default=9330.0)
    ap.add_argument("--poisson", type=float, default=0.3)
    ap.add_argument("--dv-max", type=float, default=0.8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bending", choices=("koiter", "cotangent", "cotangent-perp"), default="koiter")
    ap.add_argument("--old-python", help="interpreter of the old solver's install (side by side)")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--only", choices=("new", "old"))
    ap.add_argument("--out", help="--only: keep the run's trajectory, summary and checkpoint here")
    ap.add_argument("--resume", action="store_true", help="--only with --out: continue from its checkpoint")
    ap.add_argument("--krylov", action="store_true",
                    help="the new solver with NewtonSettings(krylov=True) (Krylov steps on an earlier factorisation)")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="the new solver with these DeflationSettings fields, or NewtonSettings fields as newton.NAME "
                         "(e.g. newton.predictor_fractions=1,0.5)")
    ap.add_argument("--keep", help="copy each run's trajectory.csv and summary.json here (LABEL_ROUND_*)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    pythons = {"new": sys.executable}
    if args.old_python:
        pythons["old"] = args.old_python
    labels = [args.only] if args.only else list(pythons)
    print(f"machine: {platform.machine()} cores={os.cpu_count()}, load {os.getloadavg()[0]:.1f}; "
          f"{args.vertices} vertices, fvk {args.fvk:g}, nu {args.poisson:g}, dV/V to {args.dv_max}", flush=True)
    runs, scratch = [], []
    for k in range(1 if args.only else args.rounds):
        for label in (labels if k % 2 == 0 else labels[::-1]):
            out = args.out if args.only and args.out else tempfile.mkdtemp(prefix="bench_solver_")
            if out != args.out:
                scratch.append(out)
            r = run_one(pythons[label], args, out, krylov=args.krylov and label == "new",
                        overrides=args.set if label == "new" else ())
            r.update(label=label, round=k + 1, load_after=os.getloadavg()[0])
            print(f"  {label} round {k + 1}: {r['wall_s']:.1f} s, load {r['load_after']:.1f}; {json.dumps(r)}", flush=True)
            runs.append(r)
            if args.keep:
                Path(args.keep).mkdir(parents=True, exist_ok=True)
                for name in ("trajectory.csv", "summary.json"):
                    shutil.copy(Path(out) / name, Path(args.keep) / f"{label}_{k + 1}_{name}")
    show(runs)
    if "old" in labels and "new" in labels:
        new = next(r for r in runs if r["label"] == "new")
        old = next(r for r in runs if r["label"] == "old")
        print("agreement new vs old:", json.dumps(agreement(new, old)))
    print(json.dumps(runs))
    for d in scratch:
        shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
