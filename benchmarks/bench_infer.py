"""Benchmark: wall time of a full `shellinfer infer` and `shellinfer analyse` on one core.

Targets (issue 5): infer <= 10 s, analyse <= 20 s, report included. Each run is a fresh process
pinned to one CPU (taskset where available, BLAS/OpenMP threads = 1), so imports count as a user
would see them. Also prints the time of one vectorised forward-model call and of one log-posterior
evaluation for 32 walkers.

Run:  python benchmarks/bench_infer.py [--repeat N]
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
IMAGE = os.path.join(ROOT, "examples", "data", "capsule_polygonal.png")


def one_core_env():
    env = dict(os.environ)
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env[k] = "1"
    env.setdefault("MPLBACKEND", "Agg")
    return env


def timed(cmd):
    prefix = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    t = time.perf_counter()
    proc = subprocess.run(prefix + cmd, env=one_core_env(), capture_output=True, text=True)
    dt = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stderr}")
    return dt


def kernel_times():
    import numpy as np

    from shellinfer.forward import LawsForward
    from shellinfer.inference import Observation, Problem

    f = LawsForward()
    prob = Problem(Observation(folds=9, dv_over_v=0.6, dv_over_v_sd=0.03), f)
    eff, like = prob.effective_priors, prob.likelihood
    th = eff.draw(np.random.default_rng(0), 32, False)
    n = 2000
    t = time.perf_counter()
    for _ in range(n):
        f.predict(10 ** th[:, 0], th[:, 1], th[:, 2])
    t_pred = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for _ in range(n):
        prob.log_probability(th, eff, like)
    t_lp = (time.perf_counter() - t) / n
    return t_pred, t_lp


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    exe = [sys.executable, "-m", "shellinfer.cli"]
    out = tempfile.mkdtemp(prefix="bench-infer-")
    try:
        infer_cmd = exe + ["infer", "--folds", "9", "--folds-sd", "0.5", "--dv-over-v", "0.6", "--dv-sd", "0.03",
                           "--radius-um", "40", "--radius-sd-um", "2", "--out", os.path.join(out, "i")]
        press_cmd = infer_cmd[:-2] + ["--pressure-pa", "1000", "--pressure-sd-pa", "100", "--out", os.path.join(out, "p")]
        rows = [("infer (W, dV/V, R), laws", infer_cmd, 10.0), ("infer (+ pressure), laws", press_cmd, 10.0)]
        try:
            import shellinfer.image as image_pkg

            if hasattr(image_pkg, "measure_image") and os.path.exists(IMAGE):
                rows.append(("analyse bundled micrograph", exe + ["analyse", IMAGE, "--pixel-size-um", "0.25", "--out", os.path.join(out, "a")], 20.0))
        except ImportError:
            pass
        t_pred, t_lp = kernel_times()
        print(f"forward predict, 32 walkers: {t_pred * 1e6:.0f} us; log posterior, 32 walkers: {t_lp * 1e6:.0f} us")
        print(f"{'command':32s} {'best s':>7s} {'median s':>9s} {'target s':>9s}")
        for name, cmd, target in rows:
            times = sorted(timed(cmd) for _ in range(args.repeat))
            print(f"{name:32s} {times[0]:7.2f} {times[len(times) // 2]:9.2f} {target:9.1f}  {'ok' if times[len(times) // 2] <= target else 'SLOW'}")
    finally:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
