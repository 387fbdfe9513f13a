"""One derivative call of the Koiter shell (energy, gradient, volume, their Hessians: what Newton
asks for at every iteration), old and new package side by side, split into its parts.

Run:  python benchmarks/bench_derivatives.py --old-python /tmp/venv-old/bin/python
          [--vertices 2562 10242 40962] [--rounds 5] [--repeat 3] [--out results.json]

Each interpreter (this one: the new code; --old-python: an older install) runs a worker process
that builds the model once per size and times (wall and CPU seconds), on request, ``model.derivatives`` with and without
the Hessian and the parts of the per-term path of solver 0.9.0 (per-hinge kernel, face assembly,
stretching, volume, scatter of the local arrays, CSC construction; present in both) and, where it
exists, the one-pass kernel of energy/fused.py on one thread and on all of numba's. The driver
alternates the two workers for ``--rounds`` rounds so that a loaded machine slows both alike, and
reports the best time of each part. The state is the rest sphere with a mirror-buckled cap
(z > 0.6 reflected through the plane z = 0.6: the deflated shape of Quilliet 2012 sec. 3) and a
seeded smooth field of 1 % amplitude. The two workers' derivatives at that state must agree to
energy/fused.py's EQUAL_TO_ROUNDING (max |new - old| / max |old| per output).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: The mirror plane of the deflated cap and the smooth field's amplitude and seed.
CAP_PLANE, FIELD_AMPLITUDE, SEED = 0.6, 0.01, 0
OUTPUTS = ("E", "gE", "V", "gV", "HE", "HV")


def deformed(x0, seed=SEED):
    """The benchmark state (module docstring) on rest positions x0 (unit sphere)."""
    rng = np.random.default_rng(seed)
    x = x0.copy()
    cap = x[:, 2] > CAP_PLANE
    x[cap, 2] = 2 * CAP_PLANE - x[cap, 2]
    d = rng.standard_normal((4, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    field = sum(np.cos(3 * x0 @ di + k) for k, di in enumerate(d))
    return x * (1 + FIELD_AMPLITUDE * field)[:, None]


def best(fn, repeat):
    """(best wall time, best CPU time of the process, all its threads) of ``repeat`` calls; on a
    loaded machine the CPU time is the steadier of the two."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def _parts(model, x):
    """name -> zero-argument callable: the whole call and the parts of the per-term path."""
    import numba
    import scipy.sparse as sp

    from shellinfer.solver.energy import bending, stretching, volume
    from shellinfer.solver.model import _scatter_add

    g = model.geometry
    F = len(g.faces)
    X = np.ascontiguousarray(bending._stacked(x, g.stencil))
    s, gs, hs = bending.midedge_s_derivatives(X)
    sigma = np.einsum("fab,fb->fa", model.K_bend, s.reshape(F, 3) - model.s0)
    gb, hb = bending._assemble_faces(model.K_bend, sigma, gs, hs, bending._DOF)
    hs9 = stretching.energy_grad_hess(x, g.faces, model.alpha0, model.C_stretch)[2]
    hv = np.ascontiguousarray(volume.volume_grad_hess(x, g.faces)[2]).reshape(-1)
    face_scatter = np.ascontiguousarray(g.hess_scatter.reshape(F, 18, 18)[:, :9, :9]).ravel()
    nnz, dof = len(g.hess_indices), (3 * g.stencil[:, :, None] + np.arange(3)).reshape(F, 18)
    data = np.zeros(nnz)
    parts = {
        "total": lambda: model.derivatives(x),
        "gradient only": lambda: model.derivatives(x, hessian=False),
        "per-term: stack hinges": lambda: bending._stacked(x, g.stencil),
        "per-term: hinge kernel": lambda: bending.midedge_s_derivatives(X),
        "per-term: face assembly": lambda: bending._assemble_faces(model.K_bend, sigma, gs, hs, bending._DOF),
        "per-term: stretching": lambda: stretching.energy_grad_hess(x, g.faces, model.alpha0, model.C_stretch),
        "per-term: volume": lambda: volume.volume_grad_hess(x, g.faces),
        "per-term: add stretching block": lambda: hb[:, :9, :9] + hs9,
        "per-term: scatter gradients": lambda: np.bincount(dof.ravel(), weights=gb.ravel(), minlength=g.n_dof),
        "per-term: scatter H_E": lambda: _scatter_add(g.hess_scatter, hb.reshape(-1), nnz),
        "per-term: scatter H_V": lambda: _scatter_add(face_scatter, hv, nnz),
        "CSC construction (x2)": lambda: [sp.csc_matrix((data, g.hess_indices, g.hess_indptr), shape=(g.n_dof,) * 2)
                                          for _ in range(2)],
    }
    try:
        from shellinfer.solver.energy import fused
    except ImportError:
        return parts
    args = (x, g.stencil, model.alpha0, model.C_stretch, model.s0, model.K_bend, model.hinge, model.blocks, nnz)
    parts["fused pass, 1 thread"] = lambda: fused.shell_derivatives(*args, threads=1)
    parts[f"fused pass, {numba.get_num_threads()} threads"] = lambda: fused.shell_derivatives(*args)
    parts["fused pass, gradient only"] = lambda: fused.shell_derivatives(*args, hessian=False)
    return parts


def worker(sizes, repeat, dump_dir):
    """Build each size's model, dump its derivatives at the state to dump_dir, then answer each
    stdin line with one JSON line {size: {part: best seconds}}."""
    import numba

    import shellinfer.solver as solver
    from shellinfer.solver.material import Material
    from shellinfer.solver.model import build_model

    cases = {}
    for n in sizes:
        model = build_model(Material(9330.0, 0.3), n)
        x = deformed(model.geometry.x0)
        E, gE, V, gV, HE, HV = model.derivatives(x)
        np.savez(Path(dump_dir) / f"{n}.npz", E=E, gE=gE, V=V, gV=gV, HE=HE.data, HV=HV.data,
                 indptr=HE.indptr, indices=HE.indices)
        parts = _parts(model, x)
        for fn in parts.values():  # compile / load the caches
            fn()
        cases[n] = parts
    info = {"solver": solver.__version__, "path": solver.__file__, "numba": numba.__version__,
            "numpy": np.__version__, "threads": numba.get_num_threads()}
    print(json.dumps(info), flush=True)
    for _ in sys.stdin:
        out = {n: {k: best(fn, repeat) for k, fn in parts.items()} for n, parts in cases.items()}
        print(json.dumps(out), flush=True)


def rel_diffs(old, new):
    """max |new - old| / max |old| of each output (the patterns must be the same)."""
    assert np.array_equal(old["indptr"], new["indptr"]) and np.array_equal(old["indices"], new["indices"])
    return {k: float(np.abs(new[k] - old[k]).max() / np.abs(old[k]).max()) for k in OUTPUTS}


def start(python, sizes, repeat, dump_dir):
    env = dict(os.environ, PYTHONPATH="")
    cmd = [python, str(Path(__file__).resolve()), "--worker", "--repeat", str(repeat), "--dump", dump_dir,
           "--vertices", *map(str, sizes)]
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=tempfile.gettempdir())
    return p, json.loads(p.stdout.readline())


def ask(p):
    p.stdin.write("go\n")
    p.stdin.flush()
    return {int(k): v for k, v in json.loads(p.stdout.readline()).items()}


def table(sizes, best_old, best_new):
    def cell(v):
        return f"{'':>17s}" if v is None else f"{v[0]:8.4f} {v[1]:8.4f}"

    lines = []
    for n in sizes:
        lines.append(f"\n{n} vertices, best seconds per call  {'old: wall      cpu':>19s}  {'new: wall      cpu':>19s}")
        for k in dict.fromkeys([*best_old[n], *best_new[n]]):
            lines.append(f"  {k:34s} {cell(best_old[n].get(k))}   {cell(best_new[n].get(k))}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, nargs="+", default=[2562, 10242, 40962])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--old-python", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--dump", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.vertices, args.repeat, args.dump)
    with tempfile.TemporaryDirectory() as tmp:
        dirs = {"new": Path(tmp) / "new", "old": Path(tmp) / "old"}
        pythons = {"new": sys.executable, **({"old": args.old_python} if args.old_python else {})}
        workers, info = {}, {}
        for name, py in pythons.items():
            dirs[name].mkdir()
            workers[name], info[name] = start(py, args.vertices, args.repeat, str(dirs[name]))
            print(f"{name}: {info[name]}", flush=True)
        rounds = {name: [] for name in workers}
        for r in range(args.rounds):
            order = list(workers) if r % 2 == 0 else list(workers)[::-1]
            for name in order:
                rounds[name].append(ask(workers[name]))
            print(f"round {r + 1}/{args.rounds} done, load {os.getloadavg()[0]:.1f}", flush=True)
        for p in workers.values():
            p.stdin.close()
            p.wait()
        bests = {name: {n: {k: [min(rd[n][k][i] for rd in rs) for i in (0, 1)] for k in rs[0][n]}
                         for n in args.vertices} for name, rs in rounds.items()}
        diffs = {}
        if "old" in workers:
            for n in args.vertices:
                diffs[n] = rel_diffs(np.load(dirs["old"] / f"{n}.npz"), np.load(dirs["new"] / f"{n}.npz"))
                print(f"{n} vertices, new - old: " + ", ".join(f"{k} {v:.1e}" for k, v in diffs[n].items()))
    print(table(args.vertices, bests.get("old", {n: {} for n in args.vertices}), bests["new"]))
    if args.out:
        Path(args.out).write_text(json.dumps({"info": info, "best": bests, "rounds": rounds, "rel_diff": diffs,
                                              "settings": vars(args)}, indent=1))
    from shellinfer.solver.energy.fused import EQUAL_TO_ROUNDING

    bad = {n: d for n, d in diffs.items() if max(d.values()) > EQUAL_TO_ROUNDING}
    if bad:
        print(f"differences above {EQUAL_TO_ROUNDING:g}: {bad}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
