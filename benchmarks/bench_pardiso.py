"""PARDISO variants on one bordered Newton system of a deflation checkpoint (a benchmark, not a test).

    python benchmarks/bench_pardiso.py DIR/checkpoint.npz [--reps 6] [--jitter 0.02]

The system is the bordered (KKT) matrix of linalg.py at the checkpoint's last equilibrium (its
constraints: volume and, when held, the dimple), optionally moved by ``--jitter`` edges of seeded
noise (an iterate away from equilibrium). The variants are factorised and solved in turn, ``--reps``
times (the machine is shared: alternation puts them under the same load), and their medians printed:
(1) linalg.PARDISO_IPARM as shipped (no iterative refinement), (1b) the two-level parallel
factorisation (iparm(24) = 1: solves twice as fast, 4x the peak memory over a deflation), (2) the
same with MKL's default two refinement steps, (3) with symmetric scaling and weighted matching, (4)
the unbordered Hessian K factorised alone plus the k solves of the Schur complement S = -G^T K^-1 G
(Haynsworth: inertia of the bordered matrix = inertia(K) + inertia(S)). Per variant: factorisation and solve seconds, negative
pivots, perturbed pivots, refinement steps done, the solution's relative residual, the factor's
entries. Gives the figures of docs/solver.md ("PARDISO's parameters").
"""

import argparse
import json
import os
import time
import warnings

import numpy as np
import pypardiso
import scipy.sparse as sp

from shellinfer.solver.checkpoint import load_checkpoint
from shellinfer.solver.linalg import PARDISO_IPARM
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSolver

VARIANTS = {"shipped": {}, "two-level factorisation": {24: 1}, "refinement 2": {8: 2},
            "scaling + matching": {11: 1, 13: 1}}


def _pardiso(A, extra):
    ps = pypardiso.PyPardisoSolver(mtype=-2)
    for i, value in {**PARDISO_IPARM, 18: -1, **extra}.items():  # iparm(18) < 0: report the factor's entries
        ps.iparm[i - 1] = value
    ps._check_A(A)
    _call(ps, A, 12, np.zeros((A.shape[0], 1)))
    return ps


def _call(ps, A, phase, rhs):
    ps.set_phase(phase)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ps._call_pardiso(A, np.asfortranarray(rhs))


def _timed(f):
    t = time.perf_counter()
    out = f()
    return time.perf_counter() - t, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--reps", type=int, default=6)
    ap.add_argument("--jitter", type=float, default=0.02, help="seeded noise on the positions (edges)")
    args = ap.parse_args(argv)
    c = load_checkpoint(args.checkpoint)
    fp = c.fingerprint
    model = build_model(Material(fp["fvk"], fp["poisson"]), fp["vertices"], fp["bending"])
    solver = NewtonSolver(model)
    cons = solver.constraints(model.volume0 * (1.0 - c.dvs[-1]), c.state.continuation.hold)
    noise = np.random.default_rng(0).standard_normal(c.x_last.shape)
    lin = solver.linearise(c.x_last + args.jitter * model.geometry.mean_edge_length * noise, cons)
    n = model.n_dof
    K = solver.kkt_for(lin.k).pattern.assemble_upper(lin.a_data, lin.G, 0.0)
    Kn, G = K[:n, :n].tocsr(), K[:n, n:].toarray()
    Kn.sort_indices()
    b = np.concatenate([-lin.r, -lin.c])[:, None]
    sym = K + K.T - sp.diags(K.diagonal())  # K holds the upper triangle
    solvers = {name: _pardiso(K, extra) for name, extra in VARIANTS.items()}
    schur = _pardiso(Kn, {})
    times = {name: ([], []) for name in list(VARIANTS) + ["unbordered + Schur"]}
    info = {}
    for _ in range(args.reps):
        for name, ps in solvers.items():
            tf, _ = _timed(lambda: _call(ps, K, 22, np.zeros((n + lin.k, 1))))
            ts, x = _timed(lambda: _call(ps, K, 33, b))
            times[name][0].append(tf)
            times[name][1].append(ts)
            info[name] = dict(n_negative=int(ps.iparm[22]), perturbed=int(ps.iparm[13]),
                              refinement_steps=int(ps.iparm[6]), factor_entries=int(ps.iparm[17]),
                              rel_residual=float(np.linalg.norm(sym @ x - b) / np.linalg.norm(b)))
        tf, Z = _timed(lambda: (_call(schur, Kn, 22, np.zeros((n, 1))), _call(schur, Kn, 33, G))[1])
        S = -G.T @ Z
        times["unbordered + Schur"][0].append(tf)
        times["unbordered + Schur"][1].append(np.nan)
        w = np.linalg.eigvalsh(S)
        info["unbordered + Schur"] = dict(n_negative=int(schur.iparm[22]) + int((w < 0).sum()),
                                          n_negative_K=int(schur.iparm[22]), perturbed=int(schur.iparm[13]),
                                          factor_entries=int(schur.iparm[17]))
    print(f"{fp['vertices']} vertices, dV/V {c.dvs[-1]:.4f}, k {lin.k}, residual {lin.res:.3g} DeltaP_L, "
          f"load {os.getloadavg()[0]:.1f} (after)")
    for name, (tf, ts) in times.items():
        solve_s = None if np.all(np.isnan(ts)) else float(np.nanmedian(ts))
        print(json.dumps(dict(variant=name, factor_s=float(np.median(tf)), solve_s=solve_s, **info[name])))


if __name__ == "__main__":
    main()
