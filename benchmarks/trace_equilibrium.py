"""Trace the Newton iterations of one equilibrium, continued from a deflation checkpoint.

    python benchmarks/trace_equilibrium.py DIR/checkpoint.npz [--step S] [--start tangent|secant|last]
                                           [--debug] [--model] [--set NAME=VALUE ...]

A diagnostic, not a test: it rebuilds the run's model and solver state from the checkpoint
(solver/checkpoint.py), predicts the next equilibrium as the deflation would (tangent predictor by
default, or the secant / the last state), solves it and prints per iteration the residual (max
force density / DeltaP_Landau), the energy, where the largest residual sits (vertex, its polar
angle from the dimple axis against the rim's, whether it is one of the icosphere's 12 five-fold
vertices) and the share of the squared residual on the 20 worst vertices, and per damped step the
longest proposed move (edges) and the fraction of it taken by the line search. ``--set`` overrides
NewtonSettings fields (e.g. ``krylov=true``), ``--debug`` adds Newton's own log (inertia, shifts).
``--model`` adds per damped step the quadratic model's predicted energy change (r.d + d.A.d / 2 on
the free DOFs, A the Lagrangian's Hessian) against the energy change at imposed volume, for the full
step and the fraction taken, how many vertices move more than 0.05 edge, and the share of the step
(squared norm) that is a rigid motion (least-squares translation + infinitesimal rotation).
Gives the measurements quoted in docs/solver.md ("Slow post-buckling equilibria at high fvk",
"Deep equilibria").
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from shellinfer.solver.checkpoint import load_checkpoint
from shellinfer.solver.deflate import observe
from shellinfer.solver.material import Material
from shellinfer.solver.mesh import axis_frame
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import NewtonSettings, NewtonSolver, find_equilibrium, tangent_predictor
from shellinfer.solver.state import restore_solver

from overrides import parse_pairs


class TracingSolver(NewtonSolver):
    """NewtonSolver that records each stationarity evaluation and each damped step (with
    ``model_check``, the Newton model's quality for that step: ``_model_quality``)."""

    def __init__(self, model, settings, polar, model_check=False):
        super().__init__(model, settings)
        self.polar = polar
        self.trace = []
        self._areas = model.geometry.vertex_areas()
        self.model_check = model_check
        self._lin = None

    def linearise(self, x, cons, hessian=True):
        lin = super().linearise(x, cons, hessian)
        if hessian:
            self._lin = lin
        return lin

    def _model_quality(self, x, d, x_new, cons) -> dict:
        """Predicted (quadratic model on the free DOFs) and actual (energy at imposed volume)
        changes for the full step d and for the step taken, the vertices moving > 0.05 edge and
        the step's rigid share."""
        lin, m = self._lin, self.model
        A = sp.csc_matrix((lin.a_data, m.hess_indices, m.hess_indptr), shape=(m.n_dof, m.n_dof))
        dv = self._free(d.ravel())
        slope, curv = float(lin.r @ dv), float(dv @ (A @ dv))
        e0 = self._energy_at_volume(x, cons)[0]
        n = np.linalg.norm(d, axis=1)
        f = float(np.linalg.norm(x_new - x, axis=1).max() / n.max()) if n.max() > 0 else 0.0
        rigid = np.zeros((x.size, 6))
        for j, e in enumerate(np.eye(3)):
            rigid[j::3, j] = 1.0
            rigid[:, 3 + j] = np.cross(e, x).ravel()
        fit = rigid @ np.linalg.lstsq(rigid, d.ravel(), rcond=None)[0]
        return dict(pred_full=slope + 0.5 * curv, act_full=self._energy_at_volume(x + d, cons)[0] - e0,
                    pred_taken=f * slope + 0.5 * f * f * curv, act_taken=self._energy_at_volume(x_new, cons)[0] - e0,
                    moving=int((n > 0.05 * self.h).sum()), rigid_share=float(fit @ fit / (d.ravel() @ d.ravel())))

    def _stationarity(self, x, gE, V, gV1, cons):
        out = super()._stationarity(x, gE, V, gV1, cons)
        dens = np.linalg.norm(out.r.reshape(-1, 3), axis=1) / self._areas / self.model.material.landau_pressure
        worst = np.argsort(-dens)[:20]
        self.trace.append(dict(kind="eval", res=out.res, energy=self.model.energy(x), vertex=int(worst[0]),
                               polar=float(self.polar[worst[0]]), share20=float(np.sum(dens[worst] ** 2) / np.sum(dens ** 2))))
        return out

    def _damped_step(self, x, d, cons, trust):
        x_new, trust_new, ok = super()._damped_step(x, d, cons, trust)
        proposed = float(np.linalg.norm(d, axis=1).max())
        taken = float(np.linalg.norm(x_new - x, axis=1).max())
        row = dict(kind="step", proposed_edges=proposed / self.h, fraction=taken / proposed if proposed else 0.0, ok=ok)
        if self.model_check and self._lin is not None:
            row.update(self._model_quality(x, d, x_new, cons))
        self.trace.append(row)
        return x_new, trust_new, ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--step", type=float, help="volume step (default: the checkpoint's next step)")
    ap.add_argument("--start", choices=("tangent", "secant", "last"), default="tangent")
    ap.add_argument("--debug", action="store_true", help="also Newton's own debug log (saddles, shifts, extended steps)")
    ap.add_argument("--model", action="store_true",
                    help="per damped step: the quadratic model's predicted energy change against the actual one")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="NewtonSettings fields to override (numbers or true/false), e.g. creep_iterations=1000")
    args = ap.parse_args(argv)
    if args.debug:
        logging.basicConfig(format="%(name)s %(message)s")
        logging.getLogger("shellinfer.solver.newton").setLevel(logging.DEBUG)
    c = load_checkpoint(args.checkpoint)
    fp = c.fingerprint
    model = build_model(Material(fp["fvk"], fp["poisson"]), fp["vertices"], fp["bending"])
    ob = observe(model, c.x_last)
    axis = np.asarray(ob.axis, float)
    polar = np.arccos(np.clip(model.geometry.x0 @ axis, -1.0, 1.0))
    newton = NewtonSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in fp["settings"]["newton"].items()})
    newton = replace(newton, **parse_pairs(args.set))
    solver = TracingSolver(model, newton, polar, model_check=args.model)
    v0 = model.volume0
    v_last = v0 * (1.0 - c.dvs[-1])
    cont = restore_solver(solver, np.random.default_rng(0), c.state, v_last).continuation
    solver.trace.clear()  # the refactorisation's own evaluation
    dv_new = c.dvs[-1] + (args.step if args.step else c.step)
    v_t = v0 * (1.0 - dv_new)
    if args.start == "tangent":
        x = tangent_predictor(solver, cont, c.x_last, v_t)
    elif args.start == "secant" and c.x_prev is not None:
        x = c.x_last + (dv_new - c.dvs[-1]) / (c.dvs[-1] - c.dvs[-2]) * (c.x_last - c.x_prev)
    else:
        x = c.x_last
    x = solver.project(c.x_last if x is None else x, v_t, cont.hold)
    print(f"fvk {fp['fvk']:g}, nu {fp['poisson']:g}, {fp['vertices']} vertices; from step {c.k} (dV/V {c.dvs[-1]:.4f}, "
          f"{ob.state}, W {ob.folds}, rim at {ob.rim_angle_rad:.3f} rad) to dV/V {dv_new:.4f}, start: {args.start} "
          f"(moves {np.linalg.norm(x - c.x_last, axis=1).max() / model.geometry.mean_edge_length:.2f} edges)")
    before = solver.counters.as_dict()  # a restored solver continues the run's counters
    t0 = time.perf_counter()
    eq, _ = find_equilibrium(solver, x, v_t, cont, np.random.default_rng(0))
    wall = time.perf_counter() - t0
    n = 0
    for row in solver.trace:
        if row["kind"] == "eval":
            n += 1
            five = " (five-fold)" if row["vertex"] < 12 else ""
            print(f"eval {n:3d} res {row['res']:.2e} E {row['energy']:.8f} worst v{row['vertex']}{five} "
                  f"polar {row['polar']:.3f} top-20 share {row['share20']:.2f}")
        else:
            print(f"    damped step: proposed {row['proposed_edges']:.3f} edges, taken {row['fraction']:.3f}, ok {row['ok']}")
            if "pred_full" in row:
                print(f"      model: full step predicted {row['pred_full']:.3e} actual {row['act_full']:.3e}; taken "
                      f"predicted {row['pred_taken']:.3e} actual {row['act_taken']:.3e}; {row['moving']} vertices "
                      f"> 0.05 edge, rigid share {row['rigid_share']:.2f}")
    print(f"converged {eq.converged}, stable {eq.stable}, {eq.iterations} iterations, "
          f"{solver.counters.factorizations - before['factorizations']} factorisations, DeltaP/DeltaP_L {-eq.lam / model.material.landau_pressure:.6f}, "
          f"E {model.energy(eq.x):.8f}, {wall:.1f} s")
    k = {name: v - before[name] for name, v in solver.counters.as_dict().items()}
    if k["krylov_solves"]:
        print(f"Krylov steps {k['krylov_solves']} ({k['krylov_iterations']} preconditioner applications, "
              f"{k['krylov_fallbacks']} fell back, {k['krylov_seconds']:.1f} s)")


if __name__ == "__main__":
    main()
