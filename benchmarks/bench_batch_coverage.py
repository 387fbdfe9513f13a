"""Calibration and shrinkage of the joint thickness d over batches of capsules (a figure, not a test).

For each seed: truth d log-uniform on [0.3, 0.5] um and nu uniform on [-0.5, 0.45]; 16 capsules drawn
from the 'laws' forward model itself (shellinfer.inference.batch.simulate_batch: R_i log-uniform on
5-50 um, true dV/V_i uniform on 0.53-0.76, W_i by the model's own scatter given W >= 3, observed
dV/V +- 0.03). The nested batches of the first 1, 2, 4, 8, 16 capsules are inverted jointly (each
capsule's own fit computed once and passed in). Printed per batch size: coverage of the truth by the
90 % and 68 % intervals of d, the median width of the 90 % interval (in ln d and relative), the
median joint-run wall time, and how often the batch was called consistent.

    .venv/bin/python benchmarks/bench_batch_coverage.py [--seeds 12] [--sizes 1 2 4 8 16] [--spread]
"""

from __future__ import annotations

import argparse
import logging
import platform
import time

import numpy as np

from shellinfer.forward import LawsForward
from shellinfer.inference import Problem, SamplerSettings, infer
from shellinfer.inference.batch import infer_batch, simulate_batch

JOINT = SamplerSettings(nwalkers=16, min_steps=600, max_steps=1500, chunk=300, prior_draws=1000)
SINGLE = SamplerSettings(nwalkers=16, min_steps=400, max_steps=400, chunk=400, prior_draws=500)


def one_seed(seed: int, sizes, spread: bool) -> list:
    rng = np.random.default_rng(1000 + seed)
    d, nu = float(np.exp(rng.uniform(np.log(0.3), np.log(0.5)))), float(rng.uniform(-0.5, 0.45))
    forward = LawsForward()
    obs = simulate_batch(rng, forward, d, nu, max(sizes))
    t0 = time.perf_counter()
    singles = [infer(Problem(o, forward), seed=seed * 100 + k, settings=SINGLE) for k, o in enumerate(obs)]
    single_s = (time.perf_counter() - t0) / len(obs)
    rows = []
    for n in sizes:
        t0 = time.perf_counter()
        post = infer_batch(obs[:n], forward, seed=seed, settings=JOINT, capsule_posteriors=singles[:n], population_spread=spread)
        wall = time.perf_counter() - t0
        q05, q16, q84, q95 = np.quantile(post.samples["thickness_um"], [0.05, 0.16, 0.84, 0.95])
        rows.append({
            "n": n, "cover90": q05 <= d <= q95, "cover68": q16 <= d <= q84, "width90_ln": float(np.log(q95 / q05)),
            "wall_s": wall, "single_s": single_s, "consistent": post.consistent, "converged": post.diagnostics.converged,
        })  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    ap.add_argument("--spread", action="store_true", help="invert with population_spread=True")
    args = ap.parse_args()
    logging.disable(logging.WARNING)  # per-chain convergence warnings of the short single fits
    t0 = time.perf_counter()
    rows = [r for s in range(args.seeds) for r in one_seed(s, args.sizes, args.spread)]
    print(f"machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}; "
          f"{args.seeds} seeds; joint {JOINT.nwalkers} walkers x {JOINT.min_steps}-{JOINT.max_steps} steps; "
          f"population_spread={args.spread}")  # fmt: skip
    print(f"{'N':>3} {'cover90':>8} {'cover68':>8} {'width90 ln d':>13} {'(x of d)':>9} {'joint s':>8} {'consistent':>11} {'converged':>10}")
    for n in args.sizes:
        r = [x for x in rows if x["n"] == n]
        w = np.median([x["width90_ln"] for x in r])
        print(
            f"{n:>3} {np.mean([x['cover90'] for x in r]):>8.2f} {np.mean([x['cover68'] for x in r]):>8.2f} {w:>13.3f} "
            f"{np.exp(w):>9.2f} {np.median([x['wall_s'] for x in r]):>8.1f} {np.mean([x['consistent'] for x in r]):>11.2f} "
            f"{np.mean([x['converged'] for x in r]):>10.2f}"
        )
    print(f"single-capsule fit (16 x 400 steps): {np.median([x['single_s'] for x in rows]):.1f} s each; total wall {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
