"""Midedge hinge kernels, old (sympy-generated, commit c2c578b) against new (hand-written), in
one run on the 10,242-vertex icosphere: every (face, edge) pair stacked as bending.py does.

Run:  python benchmarks/bench_kernels.py [--repeat 9] [--vertices 10242]
Prints the best time per call, single thread, after a warm-up call that compiles the kernels,
for value + gradient + Hessian and for value + gradient, and the largest relative difference.
The old kernels are read from git history into a temporary module (needs the git checkout).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from shellinfer.solver.energy import _hinge_kernels as new
from shellinfer.solver.energy.bending import _stacked
from shellinfer.solver.mesh import build_reference

#: The last commit with the generated kernels, and their paths there.
OLD_COMMIT = "c2c578b"
OLD_PATHS = {"sin": "solver/energy/_midedge_numba.py", "tan": "solver/energy/_midedge_tan_numba.py"}
REPO = Path(__file__).resolve().parents[1]


def load_old(form, tmp):
    """The generated module of ``form`` at OLD_COMMIT, imported from a file under ``tmp``."""
    src = subprocess.run(["git", "show", f"{OLD_COMMIT}:{OLD_PATHS[form]}"], cwd=REPO,
                         check=True, capture_output=True, text=True).stdout
    path = Path(tmp) / f"old_midedge_{form}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def best_times(fns, repeat):
    """Best wall time of each function over ``repeat`` rounds, after a warm-up call of each that
    compiles (or loads the cache of) its kernel; the rounds interleave the functions so that a
    busy machine slows them alike."""
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    for _ in range(repeat):
        for fn, t in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
    return [min(t) for t in times]


def rel_diff(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=10242)
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args(argv)
    import numba
    numba.set_num_threads(1)
    geom = build_reference(args.vertices)
    rng = np.random.default_rng(0)
    x = geom.x0 * (1 + 0.02 * rng.standard_normal((len(geom.x0), 1)))
    X = np.ascontiguousarray(_stacked(x, geom.stencil))
    n = len(X)
    print(f"{args.vertices} vertices, {n} hinges, best of {args.repeat}, one thread")
    with tempfile.TemporaryDirectory() as tmp:
        for form, code in (("sin", new.SIN), ("tan", new.TAN)):
            old = load_old(form, tmp)
            out_old = np.empty(n), np.empty((n, 12)), np.empty((n, 12, 12))
            out_new = np.empty(n), np.empty((n, 12)), np.empty((n, 12, 12))
            t_old, t_new, tg_old, tg_new = best_times([
                lambda: old._kernel(X, *out_old), lambda: new.hinge_kernel(X, code, *out_new),
                lambda: old._kernel_grad(X, *out_old[:2]), lambda: new.hinge_kernel_grad(X, code, *out_new[:2])],
                args.repeat)
            old._kernel(X, *out_old)
            new.hinge_kernel(X, code, *out_new)
            diffs = ", ".join(f"{k} {rel_diff(a, b):.1e}" for k, a, b in zip(("s", "grad", "hess"), out_new, out_old))
            print(f"{form}: value+grad+Hessian  old {1e3 * t_old:7.1f} ms  new {1e3 * t_new:7.1f} ms   "
                  f"value+grad  old {1e3 * tg_old:6.1f} ms  new {1e3 * tg_new:6.1f} ms   (new - old: {diffs})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
