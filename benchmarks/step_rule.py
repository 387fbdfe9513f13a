"""Continue a checkpointed deflation under a chosen step-control rule and print its cost.

    python benchmarks/step_rule.py CHECKPOINT --dv-max X [--grow N] [--shrink M] [--set NAME=VALUE ...]

A benchmark, not a test: it rebuilds the run's model from a deflation checkpoint (any solver
version: the state is taken as a starting point, not resumed as the same run) and deflates on to
``--dv-max`` with the step grown x 1.5 after an equilibrium of at most ``--grow`` Newton iterations
and shrunk x 0.6 above ``--shrink`` (deflate.DeflationSettings.step_grow_iterations /
step_shrink_iterations; solver 0.6.x used 15 and 30, 0.7.0 uses 30 and 80). Run two rules at the
same time (one thread each, ``OMP_NUM_THREADS=1 MKL_NUM_THREADS=1``) to compare wall times under
the same load; the iteration and factorisation counts do not depend on the load. Prints one line
per equilibrium (dV/V, step, iterations, state, W, pressure) and a summary line. ``--set`` overrides
DeflationSettings fields (``step_max=0.01``) and, prefixed ``newton.``, NewtonSettings fields
(``newton.predictor_fractions=1,0.5``, ``newton.krylov=true``). Gives the comparisons quoted in
docs/solver.md ("Step control at high fvk", "The deep W 4 branch").
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from shellinfer.solver.checkpoint import load_checkpoint, run_fingerprint
from shellinfer.solver.deflate import DeflationSettings, deflate
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSettings

from overrides import split_overrides


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--dv-max", type=float, required=True)
    ap.add_argument("--grow", type=int, default=DeflationSettings.step_grow_iterations)
    ap.add_argument("--shrink", type=int, default=DeflationSettings.step_shrink_iterations)
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="DeflationSettings fields, or NewtonSettings fields as newton.NAME, to override")
    args = ap.parse_args(argv)
    set_deflation, set_newton = split_overrides(args.set)
    c = load_checkpoint(args.checkpoint)
    fp = c.fingerprint
    model = build_model(Material(fp["fvk"], fp["poisson"]), fp["vertices"], fp["bending"])
    known = {f.name for f in dataclasses.fields(DeflationSettings)}
    kept = {k: (tuple(v) if isinstance(v, list) else v) for k, v in fp["settings"].items()
            if k in known and k != "newton"}
    newton_known = {f.name for f in dataclasses.fields(NewtonSettings)}
    newton = NewtonSettings(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in fp["settings"]["newton"].items()
                               if k in newton_known})
    newton = dataclasses.replace(newton, **set_newton)
    settings = DeflationSettings(**{**kept, "dv_max": args.dv_max, "step_grow_iterations": args.grow,
                                    "step_shrink_iterations": args.shrink, "newton": newton, **set_deflation})
    # The same state as a starting point of this rule: the fingerprint is this run's.
    start = dataclasses.replace(c, fingerprint=run_fingerprint(model, settings))
    print(f"fvk {fp['fvk']:g}, nu {fp['poisson']:g}, {fp['vertices']} vertices, from dV/V {c.dvs[-1]:.4f} "
          f"(step {c.step:.4f}) to {args.dv_max}; grow <= {args.grow}, shrink > {args.shrink} iterations; "
          f"set {' '.join(args.set) or 'nothing'}")
    t0 = time.perf_counter()
    last = [t0, c.dvs[-1]]

    def on_eq(rec, x):
        now = time.perf_counter()
        print(f"dV/V {rec.dv_over_v:.4f} step {rec.dv_over_v - last[1]:.4f} its {rec.newton_iterations:3d} "
              f"{rec.state:12s} W {rec.folds} stable {rec.stable} P {rec.pressure_over_landau:.7f} "
              f"E {rec.energy_total:.6f} {now - last[0]:6.1f} s", flush=True)
        last[0], last[1] = now, rec.dv_over_v

    before = dict(c.counters)
    records, stop, solver = deflate(model, settings, on_equilibrium=on_eq, resume=start,
                                    t_start=time.perf_counter())
    wall = time.perf_counter() - t0
    cnt = solver.counters.as_dict()
    new = records[len(start.records):]
    print(f"{stop}: {len(new)} equilibria, {cnt['iterations'] - before['iterations']} Newton iterations, "
          f"{cnt['factorizations'] - before['factorizations']} factorisations, {wall:.0f} s "
          f"({wall / max(len(new), 1):.1f} s per equilibrium); W {sorted(set(r.folds for r in new))}, "
          f"states {sorted(set(r.state for r in new))}, energy at the end {new[-1].energy_total if new else np.nan:.4f}")


if __name__ == "__main__":
    main()
