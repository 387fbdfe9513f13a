"""Benchmark of the forward solver (not a test): one full deflation, timed.

    python benchmarks/bench_solver.py [--vertices 10242] [--fvk 9330] [--poisson 0.3] [--dv-max 0.8]
                                      [--bending koiter|cotangent|cotangent-perp] [--out DIR]

Prints wall time, time per equilibrium, Newton iterations, factorisations and their time,
derivative time, the rest, the three costliest equilibria and peak memory (max RSS). Target (issue 2): <= 60 s and <= 2 GB at 10,242
vertices on 2 cores; <= 5 min at 40,962. Surface Evolver on the same problem (fvk 9330, nu 0.5,
measured by the project): 18.7 s per pre-buckling equilibrium at 10,242 vertices (docs/solver.md,
"Surface Evolver comparisons").
"""

import argparse
import json
import platform
import resource
import tempfile
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=10242)
    ap.add_argument("--fvk", type=float, default=9330.0)
    ap.add_argument("--poisson", type=float, default=0.3)
    ap.add_argument("--dv-max", type=float, default=0.8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bending", choices=("koiter", "cotangent", "cotangent-perp"), default="koiter")
    ap.add_argument("--out", help="keep the run's trajectory, summary and meshes here (default: a temporary directory)")
    args = ap.parse_args()
    from shellinfer.solver import simulate
    import numba
    from shellinfer.solver.linalg import backend_name

    # Compile the numba kernels outside the timed region (cached on disk afterwards).
    simulate(1000, 0.3, vertices=42, dv_max=0.002, bending=args.bending)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = simulate(args.fvk, args.poisson, vertices=args.vertices, dv_max=args.dv_max, seed=args.seed,
                       out_dir=args.out or tmp, bending=args.bending)
        wall = time.perf_counter() - t0
    s = res.summary
    c = s["counters"]
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = {
        "machine": f"{platform.machine()} {platform.processor() or ''} cores={__import__('os').cpu_count()}",
        "linear_solver": backend_name(), "numba": numba.__version__,
        "bending": args.bending, "vertices": s["vertices"], "fvk": args.fvk, "poisson": args.poisson,
        "dv_reached": s["dv_reached"], "stop_reason": s["stop_reason"],
        "equilibria": s["steps"], "wall_s": round(wall, 1), "s_per_equilibrium": round(wall / max(1, s["steps"]), 2),
        "newton_iterations": c["newton_iterations"], "factorizations": c["factorizations"],
        "analyses": c.get("analyses"), "gradient_checks": c.get("gradient_checks"),
        "factor_s": round(c["factor_seconds"], 1), "derivatives_s": round(c["derivative_seconds"], 1),
        "escapes": c["escapes"], "peak_rss_mb": round(peak_mb),
        "buckle1_dv_over_v": s["buckle1_dv_over_v"], "buckle1_theory": s["theory"]["buckle1_dv_over_v"],
        "buckle1_pressure_over_landau": s["buckle1_pressure_over_landau"],
        "buckle2_dv_over_v": s["buckle2_dv_over_v"], "folds_deflated": s["folds_deflated"],
    }
    out["other_s"] = round(wall - c["factor_seconds"] - c["derivative_seconds"], 1)
    # The costliest equilibria (a reorganisation of the folds can take a fifth of a run).
    tr = res.trajectory
    per = tr["wall_seconds"].diff().fillna(tr["wall_seconds"].iloc[0])
    top = per.sort_values(ascending=False).index[:3]
    out["slowest_equilibria"] = "; ".join(
        f"dV/V {tr.dv_over_v[i]:.4f}: {per[i]:.1f} s, {int(tr.newton_iterations[i])} its" for i in top)
    for k, v in out.items():
        print(f"{k:>30}: {v}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
