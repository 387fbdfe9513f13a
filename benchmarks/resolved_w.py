"""Resolved fold count, part (a) of issue 23 (docs/resolved_w.md): one deflated state refined
level by level and relaxed at the same volume.

    python benchmarks/resolved_w.py                # every level not stored yet, up to --levels
    python benchmarks/resolved_w.py --levels 3     # up to level 3
    python benchmarks/resolved_w.py --table        # the stored levels only
    python benchmarks/resolved_w.py --reobserve    # read the stored levels again with this observer
    python benchmarks/resolved_w.py --series area  # the same state again, into resolved_w/area/
    python benchmarks/resolved_w.py --start 5      # a W = 5 start, into resolved_w/start_w5/
    python benchmarks/resolved_w.py --starts       # the table of every start's levels
    python benchmarks/resolved_w.py --start 8 --retry 3   # continue a stopped level 3
    python benchmarks/resolved_w.py --fvk 14900 --deflate # another fvk's deflation (resolved_w/fvk14900/)
    python benchmarks/resolved_w.py --start 4 --release 2 # level 2 of the W 4 start without the dimple hold
    python benchmarks/resolved_w.py --released     # the held and free states side by side

Level 0: the deflation of the 2,562-vertex icosphere at fvk 6.06e4 (d/R 0.0122; or --fvk),
nu 0.5, to dV/V 0.6 (``simulate`` into benchmarks/resolved_w/deflation/, resumed from its
checkpoint when interrupted), its last equilibrium re-solved on the labelled copy of the same mesh
(refine.adaptive_mesh: the same triangles) to read its inertia. Level L >= 1: the faces of level
L - 1's state marked by RefineSettings(max_levels=L) (refine.deflation_marks: hinges turning more
than the resolution bound, and the dimple's inverted cap and rim), refined (refine.refine), the
state carried over (Hermite-lifted midpoints) and relaxed by Newton at the same dV/V of the fine
mesh's own rest volume (deflate.relax_refined, the path a refining deflation takes; the dimple
hold re-anchored about the deflation's axis).

Each level runs in its own process (its peak RSS is its own) under a time limit (--level-timeout,
20 min: the machine's budget for one run). Its relaxation has a wall budget (--budget, default the
limit less BUDGET_MARGIN_S; solver/budget.py): when it passes, Newton stops at the start of its
next iteration and the level is stored with that iterate, the volume and the dimple hold's targets
(``converged: false``, ``stop_reason: "wall budget"``); the next ``--levels`` run or ``--retry L``
continues it under the same constraints in a new process, and the level's JSON keeps every
attempt (``attempts``) and their totals. A level that does not finish within the limit all the
same is recorded as such and ends the study. A finished level is stored as ``levelL.npz``
(positions, and the faces marked on level L - 1's mesh, from which the mesh chain is rebuilt:
refine.refine is deterministic) and ``levelL.json`` (the figures, the npz's sha256, seed,
versions, settings); a stored level whose npz does not match its checksum is refused, not used.

A series is one start and its levels, stored in one folder: the deflation's state in
resolved_w/ itself (the first series, marked with the observer of solver 0.8.0) or in a named
subfolder (``--series NAME``: the same state refined again with the installed observer's marks);
``--fvk F`` puts another Foppl-von Karman number's deflation and series under resolved_w/fvkF/
(the default fvk's stay in resolved_w/); ``--start W`` (folder start_wW): level 0 is a Pogorelov
cap of the same volume with its opening angle modulated into W lobes (protocol.pogorelov_cap,
amplitude --amplitude, about the deflation's hold axis) relaxed on the 2,562-vertex mesh with the
dimple held there, and each level L >= 1 refines that start's own level L - 1 by the same rules.

A stored level's state and W are those of the observer at the time it ran; ``--reobserve`` reads
every stored level's positions again with the installed observer and stores that reading beside
the original one (``reobserved`` in the level's JSON, with the solver version and date); the table
shows the latest reading.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import logging
import os
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent / "resolved_w"
#: FVK is the default Foppl-von Karman number, whose series are stored in resolved_w/ itself; another
#: one's (--fvk) under resolved_w/fvkF/ (deflation and series alike).
FVK, NU, VERTICES, DV = 6.06e4, 0.5, 2562, 0.6
SEED = 0
#: Seconds a level process keeps, after its relaxation's wall budget, for the Newton iteration under
#: way (the budget is checked at the start of one; 10-60 s on ~80,000 vertices at load 3-9), the
#: observer and the files, so that a stopped level is stored before the process limit.
BUDGET_MARGIN_S = 150.0
#: Lobe amplitude of a W start's opening angle, theta0 (1 + a cos(W phi)) (tests/solver/test_fold_probe.py's).
START_AMPLITUDE = 0.06

log = logging.getLogger("resolved_w")


def fvk_root(fvk: float) -> Path:
    """The folder of one fvk's deflation and series: resolved_w/ for FVK, resolved_w/fvkF/ else."""
    return HERE if fvk == FVK else HERE / f"fvk{fvk:g}"


@dataclass(frozen=True)
class Series:
    """One start and the folder its levels are stored in: ``start`` None is the deflation's state,
    W a Pogorelov cap with W lobes of amplitude ``amplitude``; ``name`` "" the first series
    (the fvk's folder itself)."""

    name: str = ""
    start: int | None = None
    amplitude: float = START_AMPLITUDE
    fvk: float = FVK

    @property
    def folder(self) -> Path:
        root = fvk_root(self.fvk)
        return root / self.name if self.name else root

    def args(self) -> list[str]:
        """The command-line options that name this series (for a level's own process)."""
        out = ["--series", self.name] if self.name else []
        out += [] if self.fvk == FVK else ["--fvk", repr(self.fvk)]
        return out + ([] if self.start is None else ["--start", str(self.start), "--amplitude", repr(self.amplitude)])


def start_series(fvk: float = FVK) -> list[Series]:
    """Every W start stored at one fvk (its folders start_wW), by W."""
    folders = sorted(fvk_root(fvk).glob("start_w*"), key=lambda p: int(p.name[len("start_w"):]))
    return [Series(f.name, int(f.name[len("start_w"):]), fvk=fvk) for f in folders]


def series_of(name: str | None, start: int | None, amplitude: float, fvk: float = FVK) -> Series:
    """The series the command line names (a start's default folder start_wW)."""
    if start is not None and start < 3:
        raise SystemExit("--start: W >= 3 (the paper's polygonal states)")
    return Series(name if name is not None else ("" if start is None else f"start_w{start}"), start, amplitude, fvk)


# -- stored levels ------------------------------------------------------------------------------
def _paths(level: int, series: Series = Series()) -> tuple[Path, Path]:
    return series.folder / f"level{level}.npz", series.folder / f"level{level}.json"


def stored(level: int, series: Series = Series()) -> dict | None:
    """The stored figures of a level (None: not run), its npz checked against the checksum."""
    npz, js = _paths(level, series)
    if not js.exists():
        return None
    meta = json.loads(js.read_text())
    if meta.get("finished"):
        digest = hashlib.sha256(npz.read_bytes()).hexdigest() if npz.exists() else None
        if digest != meta["npz_sha256"]:
            raise RuntimeError(f"{npz}: sha256 {digest} does not match {js} ({meta['npz_sha256']})")
    return meta


def _save(level: int, arrays: dict, meta: dict, series: Series = Series()):
    """The level's npz, then its JSON with the npz's checksum, each written atomically (a kill
    between the two leaves the new npz under the old JSON: ``stored`` then refuses the level)."""
    npz, js = _paths(level, series)
    _write_json(js, dict(meta, finished=True, npz=npz.name, npz_sha256=_write_npz(npz, arrays)))


def _write_npz(path: Path, arrays: dict) -> str:
    """``arrays`` as a compressed npz, written atomically; returns its sha256 (for the JSON beside it)."""
    from shellinfer.fileio import atomic_write_bytes

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())
    return hashlib.sha256(buf.getvalue()).hexdigest()


def _write_json(path: Path, meta: dict):
    from shellinfer.fileio import atomic_write_bytes

    atomic_write_bytes(path, (json.dumps(meta, indent=1) + "\n").encode())


def _load_arrays(level: int, series: Series = Series()) -> dict:
    stored(level, series)  # checksum
    with np.load(_paths(level, series)[0]) as z:
        return {k: np.array(z[k]) for k in z.files}


# -- level 0: the deflation -------------------------------------------------------------------------
def deflated_state(fvk: float = FVK):
    """The deflation's state at dV/V 0.6 (run or resumed here when not finished: simulate
    checkpoints every equilibrium and stops at a safe point on SIGTERM, so a deflation longer
    than one process resumes, e.g. under ``timeout 1100 python resolved_w.py --fvk F --deflate``)."""
    from shellinfer.solver import simulate
    from shellinfer.solver.checkpoint import load_checkpoint

    out = fvk_root(fvk) / "deflation"
    summary = out / "summary.json"
    done = summary.exists() and json.loads(summary.read_text()).get("stop_reason") == "reached dv_max"
    if not done:
        simulate(fvk, NU, vertices=VERTICES, dv_max=DV, seed=SEED, out_dir=out, mesh_dv=(),
                 resume=(out / "checkpoint.npz").exists())
        if json.loads(summary.read_text()).get("stop_reason") != "reached dv_max":
            raise SystemExit(f"{out}: the deflation stopped before dV/V {DV} (run again to resume)")
    return load_checkpoint(out / "checkpoint.npz").state, json.loads(summary.read_text())


def mesh_chain(level: int, series: Series = Series()):
    """The labelled mesh of every level up to ``level`` (rebuilt from the series' stored marks)."""
    from shellinfer.solver.mesh import build_reference
    from shellinfer.solver.refine import adaptive_mesh, refine

    meshes = [adaptive_mesh(build_reference(VERTICES))]
    for lv in range(1, level + 1):
        a = _load_arrays(lv, series)
        marked = np.unpackbits(a["marked"], count=len(meshes[-1].geometry.faces)).astype(bool)
        meshes.append(refine(meshes[-1], marked).fine)
        if meshes[-1].n_vertices != len(a["x"]):
            raise RuntimeError(f"level {lv}: rebuilt mesh has {meshes[-1].n_vertices} vertices, stored "
                               f"positions {len(a['x'])}")
    return meshes


def _figures(model, eq, solver, ob_record) -> dict:
    """What the table reports of one relaxed state."""
    from shellinfer.solver.refine import min_rest_edge

    g = model.geometry
    c = solver.counters.as_dict()
    r = ob_record
    return dict(vertices=int(g.n_vertices), faces=int(len(g.faces)), min_edge_over_r=min_rest_edge(g),
                mean_edge_over_r=g.mean_edge_length,
                min_edge_over_sqrt_dr=min_rest_edge(g) / np.sqrt(model.material.d_over_r),
                energy_total=r.energy_total, energy_stretch=r.energy_stretch, energy_koiter=r.energy_koiter,
                pressure_over_landau=r.pressure_over_landau, converged=bool(eq.converged),
                stable=None if eq.stable is None else bool(eq.stable),
                n_negative=None if eq.n_negative is None else int(eq.n_negative), residual=float(eq.residual),
                hold_force=float(eq.hold_force), state=r.state, folds=int(r.folds), folds_candidate=int(r.folds_candidate),
                fold_snr=float(r.fold_snr), folds_sd=float(r.folds_sd), p_polygonal=float(r.p_polygonal),
                rim_angle_rad=r.rim_angle_rad, depth_over_r=r.depth_over_r,
                hinge_angle_max_deg=r.hinge_angle_max_deg, folded_edges=int(r.folded_edges),
                newton_iterations=int(eq.iterations), escapes=int(eq.escapes),
                factorizations=int(c["factorizations"]), factor_seconds=float(c["factor_seconds"]))


def _solver(model, settings, budget):
    """Newton's workspace for a level: budgeted (budget.BudgetedSolver) when ``budget`` is given."""
    from shellinfer.solver.budget import BudgetedSolver
    from shellinfer.solver.newton import NewtonSolver

    return NewtonSolver(model, settings.newton) if budget is None else BudgetedSolver(model, settings.newton,
                                                                                       budget=budget)


def _relax_level0(mat, mesh, state0, series: Series, settings, rng, budget=None):
    """Level 0 on the 2,562-vertex mesh: the deflation's last equilibrium re-solved (its inertia),
    or a W start (deflate.lobed_start) relaxed with the dimple held about the deflation's hold axis."""
    from shellinfer.solver.deflate import lobed_start
    from shellinfer.solver.model import model_on
    from shellinfer.solver.newton import Continuation, find_equilibrium

    model = model_on(mat, mesh.geometry)
    solver = _solver(model, settings, budget)
    v_t = model.volume0 * (1.0 - state0.dv)
    axis = None if state0.hold_axis is None else np.asarray(state0.hold_axis, float)
    if series.start is None:
        x = state0.x_last
    else:
        x = lobed_start(model, axis, series.start, series.amplitude, v_t)
    hold = None if axis is None else solver.hold_at(x, axis)
    eq, _ = find_equilibrium(solver, x, v_t, Continuation(hold=hold), rng)
    return model, solver, eq


def _coarse_state(level: int, series: Series, state0):
    """The positions a level starts from: level L - 1's relaxed state (the first series' level 1
    starts from the deflation's own equilibrium, as when it ran)."""
    if level == 1 and series.start is None and not series.name:
        return state0.x_last
    return _load_arrays(level - 1, series)["x"]


def _stopped_arrays(stopped) -> dict:
    """What a retry needs of a level stopped by its wall budget, beside its positions: the volume
    it was solved at and the dimple hold's axis and targets (kept, not re-anchored)."""
    out = dict(v_target=np.array(stopped.v_target))
    if stopped.hold is not None:
        out.update(hold_axis=np.asarray(stopped.hold.axis, float), hold_targets=np.asarray(stopped.hold.targets, float))
    return out


def _stored_iterate(arrays: dict):
    """The budget.StoppedIterate of a level stored by its wall budget (None: a level stored by
    Newton's own stop, which has no v_target)."""
    from shellinfer.solver.budget import StoppedIterate
    from shellinfer.solver.newton import DimpleHold

    if "v_target" not in arrays:
        return None
    hold = DimpleHold(arrays["hold_axis"], arrays["hold_targets"]) if "hold_targets" in arrays else None
    return StoppedIterate(arrays["x"], float(arrays["v_target"]), hold, 0)


def _retry_level(mat, level: int, series: Series, state0, settings, rng, budget=None):
    """Newton again from a stored unconverged level's iterate, on its own mesh (rebuilt from the
    stored marks): from a wall-budget stop under the stopped solve's own constraints
    (budget.continue_from); from a Newton stop with the dimple hold re-anchored there about the
    deflation's hold axis and the volume projected (as before the budget existed)."""
    from shellinfer.solver.budget import continue_from
    from shellinfer.solver.model import model_on
    from shellinfer.solver.newton import Continuation, find_equilibrium

    mesh = mesh_chain(level, series)[level]
    model = model_on(mat, mesh.geometry)
    solver = _solver(model, settings, budget)
    arrays = _load_arrays(level, series)
    stopped = _stored_iterate(arrays)
    if stopped is not None:
        eq, _ = continue_from(solver, stopped, rng)
        return model, solver, eq, mesh
    x = arrays["x"]
    v_t = model.volume0 * (1.0 - state0.dv)
    hold = None if state0.hold_axis is None else solver.hold_at(x, np.asarray(state0.hold_axis, float))
    eq, _ = find_equilibrium(solver, model.project_volume(x, v_t), v_t, Continuation(hold=hold), rng)
    return model, solver, eq, mesh


def _stopped_equilibrium(model, settings, stopped, iterations: int):
    """An unconverged newton.Equilibrium at a stopped iterate (its residual, multiplier and hold
    reaction from one gradient evaluation), for the level's figures."""
    from shellinfer.solver.newton import Equilibrium, NewtonSolver

    plain = NewtonSolver(model, settings.newton)
    lin = plain.linearise(stopped.x, plain.constraints(stopped.v_target, stopped.hold), hessian=False)
    return Equilibrium(stopped.x, lin.lam, False, None, None, iterations, 0, lin.res, lin.hold_force, lin.pin_reaction)


#: A level's figures of one attempt, kept in its JSON under ``attempts`` (every process that worked
#: on the level: the first, each continuation of a wall-budget stop, each --retry).
ATTEMPT_FIELDS = ("stop_reason", "converged", "newton_iterations", "factorizations", "factor_seconds", "residual",
                  "energy_total", "relax_seconds", "wall_seconds", "peak_rss_mb", "load_average_start",
                  "load_average_end", "commit")


def _attempt_total(meta: dict, key: str):
    """``key`` summed over a stored level's attempts (levels stored before the totals were kept
    included)."""
    return sum(a.get(key) or 0 for a in (meta.get("attempts") or _legacy_attempts(meta)))


def _legacy_attempts(meta: dict) -> list[dict]:
    """The attempts of a level stored before ``attempts`` was kept: its ``first_attempt`` (a
    --retry of that time kept the first attempt's figures there), then the level itself."""
    first = [{k: meta["first_attempt"].get(k) for k in ATTEMPT_FIELDS}] if "first_attempt" in meta else []
    return first + [{k: meta.get(k) for k in ATTEMPT_FIELDS}]


def _attempts(previous: dict | None, meta: dict) -> dict:
    """``attempts`` (the earlier ones of a stored level, then this one) and their totals."""
    earlier = [] if previous is None else previous.get("attempts") or _legacy_attempts(previous)
    attempts = earlier + [{k: meta.get(k) for k in ATTEMPT_FIELDS}]
    total = lambda k: sum(a.get(k) or 0 for a in attempts)  # noqa: E731
    return dict(attempts=attempts, total_newton_iterations=total("newton_iterations"),
                total_factorizations=total("factorizations"), total_relax_seconds=total("relax_seconds"),
                total_wall_seconds=total("wall_seconds"))


def _new_level(level, series, state0, mat, meshes, rs, settings, rng, budget, meta):
    """Level L >= 1 from level L - 1: marked and refined here (the marks also into ``meta``);
    returns the marks and the relaxation to run (relax_refined: carried over and relaxed), which
    returns (fine model, its solver, equilibrium)."""
    from shellinfer.solver.deflate import observe, relax_refined
    from shellinfer.solver.model import model_on
    from shellinfer.solver.newton import NewtonSolver
    from shellinfer.solver.refine import deflation_marks, refine

    x_prev = _coarse_state(level, series, state0)
    coarse = model_on(mat, meshes[-1].geometry)
    state = replace(state0, x_last=x_prev, x_prev=None, continuation=None, mesh=meshes[-1])
    masks = deflation_marks(meshes[-1], x_prev, rs, observe(coarse, x_prev))
    marked = np.logical_or.reduce(list(masks.values()))
    step = refine(meshes[-1], marked)
    meta.update(marked={k: int(v.sum()) for k, v in masks.items()}, max_generation=int(step.fine.generation.max()))
    if step.fine.n_vertices > rs.max_vertices:
        raise SystemExit(f"level {level}: {step.fine.n_vertices} vertices > --max-vertices {rs.max_vertices}")

    def relax():
        fine, fine_solver, _, eq, _ = relax_refined(coarse, NewtonSolver(coarse, settings.newton), state, step,
                                                    settings, rng, budget)
        return fine, fine_solver, eq
    return marked, relax


def run_level(level: int, max_vertices: int, series: Series = Series(), retry: bool = False,
              budget_s: float | None = None):
    """Compute one level of a series in this process and store it. ``retry``: a stored level that
    did not converge, again from its last iterate (``attempts`` in its JSON keeps every attempt's
    figures and their totals). ``budget_s``: seconds from this process's start after which the
    relaxation stops at its next Newton iteration and the level is stored with its iterate
    (``converged: false``, ``stop_reason: "wall budget"``), for a retry to continue."""
    from shellinfer.solver.budget import WallBudget, WallBudgetReached
    from shellinfer.solver.deflate import DeflationSettings, _record
    from shellinfer.solver.material import Material
    from shellinfer.solver.refine import RefineSettings

    t0 = time.perf_counter()
    load0 = os.getloadavg()
    budget = None if budget_s is None else WallBudget(t0 + budget_s)
    state0, summary = deflated_state(series.fvk)
    mat = Material(series.fvk, NU)
    rng = np.random.default_rng(SEED)
    rs = RefineSettings(max_levels=max(level, 1), max_vertices=max_vertices)
    settings = DeflationSettings(dv_max=DV, seed=SEED, refine=rs)
    meta = _level_meta(level, series, state0, summary, mat, settings, budget_s)
    previous = stored(level, series) if retry else None
    marked, relax, pre_linearisations = _relaxation(level, series, state0, mat, settings, rng, budget, meta,
                                                    previous, retry)
    t1 = time.perf_counter()
    try:
        model, solver, eq = relax()
        stopped = None
    except WallBudgetReached as stop:
        stopped, solver = stop.stopped, stop.solver
        model = solver.model
        eq = _stopped_equilibrium(model, settings, stopped, stopped.linearisations - pre_linearisations)
    relax_s = time.perf_counter() - t1
    record = _record(model, state0.k, state0.dv, eq, "", time.perf_counter() - t0)
    meta.update(_figures(model, eq, solver, record), relax_seconds=relax_s)
    meta["stop_reason"] = "converged" if eq.converged else "wall budget" if stopped is not None else "newton stopped"
    arrays = dict(x=eq.x)
    if marked is not None:
        arrays["marked"] = np.packbits(marked)
    if stopped is not None:
        arrays.update(_stopped_arrays(stopped))
        meta["note"] = "stopped by its wall budget: the iterate is stored for --retry (or --levels) to continue"
    elif not eq.converged:
        meta["note"] = "not converged: stored for inspection, not a result"
    meta.update(wall_seconds=time.perf_counter() - t0,
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                load_average_start=load0[0], load_average_end=os.getloadavg()[0])
    meta.update(_attempts(previous, meta))
    _save(level, arrays, meta, series)
    print(json.dumps({k: meta[k] for k in ("level", "series", "vertices", "energy_total", "folds", "stable",
                                          "stop_reason", "newton_iterations", "total_newton_iterations",
                                          "relax_seconds", "total_relax_seconds", "peak_rss_mb")}))


def _level_meta(level, series, state0, summary, mat, settings, budget_s) -> dict:
    """A level's provenance: series, start, hold, material, settings, versions, commit, budget."""
    from shellinfer.solver.simulate import versions

    return dict(level=level, series=series.name, start_folds=series.start,
                start_amplitude=None if series.start is None else series.amplitude,
                hold_axis=None if state0.hold_axis is None else [float(v) for v in state0.hold_axis],
                fvk=series.fvk, poisson=NU, d_over_r=mat.d_over_r, dv_over_v=state0.dv, seed=SEED,
                bending="koiter", refine=asdict(settings.refine), newton=asdict(settings.newton),
                versions=versions(), commit=_commit(), deflation_steps=len(state0.records),
                deflation_wall_seconds=summary["wall_seconds"], budget_seconds=budget_s)


def _relaxation(level, series, state0, mat, settings, rng, budget, meta, previous, retry):
    """What a level's attempt relaxes: (the marked faces or None, a callable returning (model, solver,
    equilibrium), the Hessian linearisations made before Newton's first iteration). A stored
    unconverged level is continued from its iterate; level 0 is re-solved on the 2,562-vertex mesh;
    a new level refines the one below."""
    meshes = mesh_chain(max(level - 1, 0), series)
    if previous is not None and previous.get("finished") and not previous.get("converged"):
        packed = _load_arrays(level, series).get("marked")
        marked = None if packed is None else np.unpackbits(packed, count=len(meshes[-1].geometry.faces)).astype(bool)
        meta.update({k: previous.get(k) for k in ("marked", "max_generation") if k in previous})
        return marked, lambda: _retry_level(mat, level, series, state0, settings, rng, budget)[:3], 0
    if retry:
        raise SystemExit(f"level {level}: no stored unconverged level to retry")
    if level == 0:
        return None, lambda: _relax_level0(mat, meshes[0], state0, series, settings, rng, budget), 0
    marked, relax = _new_level(level, series, state0, mat, meshes, settings.refine, settings, rng, budget, meta)
    return marked, relax, 1  # restore_solver refactorises the predictor at the mapped state


# -- the free state: the dimple hold released ---------------------------------------------------
#: What a level's ``released`` entry keeps of the free equilibrium (beside its cost and files).
RELEASED_FIELDS = ("energy_total", "pressure_over_landau", "converged", "stable", "n_negative", "residual", "state",
                   "folds", "folds_sd", "hinge_angle_max_deg", "folded_edges", "newton_iterations", "factorizations")


def release_level(level: int, series: Series, budget_s: float):
    """Re-solve a stored, converged level without the dimple hold (Newton from its positions at
    the same volume, the hold's constraint removed) and store the free equilibrium beside it:
    ``levelL_free.npz`` (positions) and ``released`` in ``levelL.json`` (its figures, how far the
    vertices moved in mean edges, the held state's energy and hold reaction, cost, commit). A held
    state is an equilibrium of the constrained problem; its hold reaction is the force that keeps
    the dimple in place, so the free state is the one to compare across W when that is not a
    lattice force. Not stored when Newton does not converge within ``budget_s``."""
    from shellinfer.solver.budget import WallBudget, WallBudgetReached
    from shellinfer.solver.deflate import DeflationSettings, _record
    from shellinfer.solver.material import Material
    from shellinfer.solver.model import model_on
    from shellinfer.solver.newton import Continuation, find_equilibrium

    t0 = time.perf_counter()
    load0 = os.getloadavg()
    meta = stored(level, series)
    if meta is None or not meta.get("finished") or not meta.get("converged"):
        raise SystemExit(f"resolved_w: level {level} of {series.folder}: no converged level stored to release")
    state0, _ = deflated_state(series.fvk)
    mat = Material(series.fvk, NU)
    settings = DeflationSettings(dv_max=DV, seed=SEED)
    model = model_on(mat, mesh_chain(level, series)[level].geometry)
    solver = _solver(model, settings, WallBudget(t0 + budget_s))
    x_held = _load_arrays(level, series)["x"]
    v_t = model.volume0 * (1.0 - state0.dv)
    try:
        eq, _ = find_equilibrium(solver, x_held, v_t, Continuation(hold=None), np.random.default_rng(SEED))
    except WallBudgetReached:
        raise SystemExit(f"resolved_w: level {level}: the free solve did not finish within {budget_s:.0f} s "
                         "(nothing stored)")
    if not eq.converged:
        raise SystemExit(f"resolved_w: level {level}: the free solve did not converge (nothing stored)")
    figures = _figures(model, eq, solver, _record(model, state0.k, state0.dv, eq, "", 0.0))
    npz = series.folder / f"level{level}_free.npz"
    sha = _write_npz(npz, dict(x=eq.x))
    released = {k: figures[k] for k in RELEASED_FIELDS}
    released.update(moved_edges=float(np.linalg.norm(eq.x - x_held, axis=1).max() / model.geometry.mean_edge_length),
                    held_energy_total=meta["energy_total"], held_hold_force=meta["hold_force"],
                    wall_seconds=time.perf_counter() - t0,
                    peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                    load_average_start=load0[0], load_average_end=os.getloadavg()[0], commit=_commit(),
                    npz=npz.name, npz_sha256=sha)
    _write_json(_paths(level, series)[1], dict(meta, released=released))
    print(json.dumps(dict(level=level, series=series.name, **{k: released[k] for k in (
        "energy_total", "held_energy_total", "folds", "stable", "moved_edges", "newton_iterations", "wall_seconds")})))


RELEASED_COLUMNS = (("start W", "start_folds", "d"), ("level", "level", "d"), ("vertices", "vertices", "d"),
                    ("hold (P_L)", "hold_force", ".4f"), ("E held", "energy_total", ".3f"),
                    ("E free", "free_energy_total", ".3f"), ("free - held (kappa)", "free_change", "+.3f"),
                    ("W held", "folds", "d"), ("W free", "free_folds", "d"), ("stable free", "free_stable", ""),
                    ("n_neg free", "free_n_negative", ""), ("moved (edges)", "moved_edges", ".2f"),
                    ("Newton it.", "free_newton_iterations", "d"), ("wall (s)", "free_wall_seconds", ".0f"),
                    ("load", "free_load_average_start", ".1f"))


def released_table(max_level: int, fvk: float = FVK) -> str:
    """Markdown table of every released level at one fvk (the first series, then the starts):
    the held and the free state side by side."""
    rows = ["| " + " | ".join(c[0] for c in RELEASED_COLUMNS) + " |", "|" + " --- |" * len(RELEASED_COLUMNS)]
    for series in [Series(fvk=fvk)] + start_series(fvk):
        for lv in range(max_level + 1):
            m = stored(lv, series)
            if m is None or "released" not in m:
                continue
            r = m["released"]
            row = dict(latest(m), start_folds=series.start, **{f"free_{k}": v for k, v in r.items()},
                       moved_edges=r["moved_edges"], free_change=r["energy_total"] - m["energy_total"])
            rows.append("| " + " | ".join("-" if row.get(k) is None else (format(row[k], fmt) if fmt else str(row[k]))
                                          for _, k, fmt in RELEASED_COLUMNS) + " |")
    return "\n".join(rows)


def _commit() -> str | None:
    """The checkout's commit (the live tree's: uncommitted edits are not in it)."""
    try:
        return subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


OBSERVED_FIELDS = ("state", "folds", "folds_candidate", "fold_snr", "rim_angle_rad", "depth_over_r",
                   "folds_sd", "p_polygonal")


def reobserve(max_level: int, series: Series = Series()):
    """Read every stored, finished level of a series up to ``max_level`` with the installed
    observer and store the reading in its JSON under ``reobserved`` (the run's own reading is kept)."""
    from shellinfer.solver import __version__
    from shellinfer.solver.deflate import observe
    from shellinfer.solver.material import Material
    from shellinfer.solver.model import model_on

    levels = [lv for lv in range(max_level + 1) if (stored(lv, series) or {}).get("finished")]
    if not levels:
        return
    meshes = mesh_chain(max(levels), series)
    mat = Material(series.fvk, NU)
    for lv in levels:
        ob = observe(model_on(mat, meshes[lv].geometry), _load_arrays(lv, series)["x"])
        reading = {k: (v if isinstance(v, str) else float(v) if isinstance(v, float) else int(v))
                   for k, v in ((k, getattr(ob, k)) for k in OBSERVED_FIELDS)}
        js = _paths(lv, series)[1]
        meta = json.loads(js.read_text())
        meta["reobserved"] = dict(reading, solver_version=__version__, date=time.strftime("%Y-%m-%d"))
        _write_json(js, meta)
        print(f"level {lv}: {reading['state']} W {reading['folds']} (run: {meta['state']} W {meta['folds']}), "
              f"rim {reading['rim_angle_rad']:.2f} rad, depth {reading['depth_over_r']:.2f} R")


# -- the table --------------------------------------------------------------------------------------
COLUMNS = (("level", "level", "d"), ("vertices", "vertices", "d"), ("min edge/sqrt(dR)", "min_edge_over_sqrt_dr", ".2f"),
           ("E (kappa)", "energy_total", ".3f"), ("dE/E", "energy_change", "+.2%"),
           ("P/P_L", "pressure_over_landau", ".4f"), ("stable", "stable", ""), ("n_neg", "n_negative", ""),
           ("state", "state", ""), ("W", "folds", "d"), ("max hinge (deg)", "hinge_angle_max_deg", ".1f"),
           ("folded edges", "folded_edges", "d"), ("Newton it.", "newton_iterations", "d"),
           ("factorisations", "factorizations", "d"), ("relax (s)", "relax_seconds", ".0f"),
           ("wall (s)", "wall_seconds", ".0f"), ("peak RSS (MB)", "peak_rss_mb", ".0f"),
           ("load", "load_average_start", ".1f"), ("resolved", "resolved", ""))


def table(levels: list[dict]) -> str:
    """Markdown table of the stored levels; dE/E and "resolved" (refine.Resolution: no folded
    faces, hinges below the bound, energy within 1 % and W unchanged one level up) against the
    next level."""
    levels = [latest(m) for m in levels]
    rows = []
    for i, m in enumerate(levels):
        m = dict(m)
        if not m.get("finished"):
            rows.append(f"| {m['level']} | did not finish within {m.get('timeout_s')} s |" + " |" * (len(COLUMNS) - 2))
            continue
        prev = levels[i - 1] if i else None
        m["energy_change"] = (m["energy_total"] / prev["energy_total"] - 1) if prev and prev.get("finished") else None
        nxt = levels[i + 1] if i + 1 < len(levels) and levels[i + 1].get("finished") else None
        m["resolved"] = resolved_cell(m, nxt)
        cells = []
        for _, key, fmt in COLUMNS:
            v = m.get(key)
            cells.append("-" if v is None else (format(v, fmt) if fmt else str(v)))
        rows.append("| " + " | ".join(cells) + " |")
    head = "| " + " | ".join(c[0] for c in COLUMNS) + " |\n|" + " --- |" * len(COLUMNS)
    return head + "\n" + "\n".join(rows)


def resolved_cell(m: dict, nxt: dict | None) -> str:
    """"yes"/"no" of refine.Resolution for level ``m`` against the same state one level up
    (``nxt``, its latest reading); "?" without a converged level above."""
    from shellinfer.solver.refine import RESOLVED_HINGE_DEG, Resolution

    if nxt is None or not nxt.get("converged", True):
        return "?"
    res = Resolution(m["folded_edges"], m["hinge_angle_max_deg"], RESOLVED_HINGE_DEG,
                     abs(nxt["energy_total"] / m["energy_total"] - 1), m["folds"], nxt["folds"])
    return "yes" if res.ok else "no"


def latest(meta: dict) -> dict:
    """A level's figures with its latest observer reading (a re-observation where there is one)."""
    return dict(meta, **{k: v for k, v in meta.get("reobserved", {}).items() if k in OBSERVED_FIELDS})


START_COLUMNS = (("start W", "start_folds", "d"), ("level", "level", "d"), ("vertices", "vertices", "d"),
                 ("E (kappa)", "energy_total", ".2f"), ("dE/E", "energy_change", "+.2%"),
                 ("P/P_L", "pressure_over_landau", ".4f"), ("state", "state", ""), ("W", "folds", "d"),
                 ("W sd", "folds_sd", ".2f"), ("stable", "stable", ""), ("n_neg", "n_negative", ""), ("max hinge (deg)", "hinge_angle_max_deg", ".1f"),
                 ("folded edges", "folded_edges", "d"), ("hold", "hold_force", ".3f"),
                 ("Newton it.", "newton_iterations", "d"), ("factorisations", "factorizations", "d"),
                 ("relax (s)", "relax_seconds", ".0f"), ("peak RSS (MB)", "peak_rss_mb", ".0f"),
                 ("load", "load_average_start", ".1f"), ("resolved", "resolved", ""), ("commit", "commit", ""))


def starts_table(max_level: int, fvk: float = FVK) -> str:
    """Markdown table of every start's stored levels at one fvk (folders start_w*), a row per
    level: the W read back, the stability, the dimple hold's reaction ("hold", DeltaP_Landau) and
    the cost (Newton iterations and relax seconds over all attempts: ``attempts`` in the JSON);
    dE/E against the start's level before and "resolved" (refine.Resolution) against the level
    after; a level whose Newton did not converge has "not converged" (or "stopped (wall budget)":
    to be continued) for its stability and no dE/E."""
    rows = ["| " + " | ".join(c[0] for c in START_COLUMNS) + " |", "|" + " --- |" * len(START_COLUMNS)]
    for series in start_series(fvk):
        metas = [stored(lv, series) for lv in range(max_level + 2)]  # one above, for "resolved"
        prev = None
        for lv in range(max_level + 1):
            m = metas[lv]
            if m is None:
                break
            if not m.get("finished"):
                rows.append(f"| {series.start} | {lv} | did not finish within {m.get('timeout_s')} s |"
                            + " |" * (len(START_COLUMNS) - 3))
                break
            nxt = metas[lv + 1] if metas[lv + 1] is not None and metas[lv + 1].get("finished") else None
            m = dict(latest(m), start_folds=series.start,
                     resolved=resolved_cell(latest(m), None if nxt is None else latest(nxt)))
            m["energy_change"] = None if prev is None or not m["converged"] else m["energy_total"] / prev - 1
            if not m["converged"]:
                m["stable"] = "stopped (wall budget)" if m.get("stop_reason") == "wall budget" else "not converged"
            m.update({k: m.get(f"total_{k}", _attempt_total(m, k))
                      for k in ("newton_iterations", "factorizations", "relax_seconds")})
            cells = ["-" if m.get(k) is None else (format(m[k], fmt) if fmt else str(m[k])) for _, k, fmt in START_COLUMNS]
            rows.append("| " + " | ".join(cells) + " |")
            prev = m["energy_total"] if m["converged"] else None
    return "\n".join(rows)


def _level_command(level: int, series: Series, max_vertices: int, timeout: float, budget: float,
                   retry: bool) -> list[str]:
    """The command line of one level's own process (``retry``: continue its stored iterate); it gets
    the timeout as well, against which it checks the budget."""
    return ([sys.executable, __file__, "--level", str(level), "--max-vertices", str(max_vertices),
             "--level-timeout", repr(timeout), "--budget", repr(budget)]
            + (["--retry", str(level)] if retry else []) + series.args())


def run_levels(levels: int, series: Series, max_vertices: int, timeout: float, budget: float):
    """Every level of a series not stored yet, each in its own process whose relaxation stops
    after ``budget`` seconds and stores its iterate; a level so stored is continued from it (one
    attempt per call: run the command again to go on). A level that does not finish within
    ``timeout`` all the same is recorded as such and ends the series, as does one whose Newton did
    not converge (stored for inspection; ``--retry``)."""
    series.folder.mkdir(parents=True, exist_ok=True)
    for level in range(levels + 1):
        meta = stored(level, series)
        if meta is not None and meta.get("converged"):
            continue
        again = meta is not None and meta.get("stop_reason") == "wall budget"
        if meta is not None and not again:
            return  # did not fit, or no equilibrium: the series stops there
        try:
            rc = subprocess.run(_level_command(level, series, max_vertices, timeout, budget, again), timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            if not again:  # a continued level keeps its stored iterate
                _write_json(_paths(level, series)[1], dict(level=level, finished=False, timeout_s=timeout,
                                                           load_average=os.getloadavg()[0]))
            print(f"level {level} did not finish within {timeout:.0f} s: the series stops there")
            return
        if rc:
            raise SystemExit(f"resolved_w: level {level}'s process exited with status {rc}")
        if not stored(level, series).get("converged"):
            print(f"level {level} stored unconverged ({stored(level, series).get('stop_reason')}): the series "
                  f"stops there")
            return


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, default=3, help="highest level to compute (default 3)")
    ap.add_argument("--level-timeout", type=float, default=1200.0, help="seconds allowed per level (default 1200)")
    ap.add_argument("--budget", type=float, default=None,
                    help="seconds after which a level's relaxation stops and stores its iterate for a retry "
                         f"(default: the level timeout less {BUDGET_MARGIN_S:g})")
    ap.add_argument("--fvk", type=float, default=FVK, help=f"Foppl-von Karman number (default {FVK:g}; another is "
                                                           "stored under resolved_w/fvkF/)")
    ap.add_argument("--deflate", action="store_true", help="only run (or resume) the fvk's deflation to dV/V 0.6")
    ap.add_argument("--max-vertices", type=int, default=200000, help="no level with more vertices (default 200000)")
    ap.add_argument("--series", default=None, help="store the levels in resolved_w/SERIES (default: resolved_w/, "
                                                   "or start_wW with --start)")
    ap.add_argument("--start", type=int, default=None, metavar="W", help="level 0 a W-lobed Pogorelov cap at dV/V 0.6")
    ap.add_argument("--amplitude", type=float, default=START_AMPLITUDE, help="lobe amplitude of --start")
    ap.add_argument("--table", action="store_true", help="print the stored levels only")
    ap.add_argument("--starts", action="store_true", help="print the table of every start's stored levels")
    ap.add_argument("--reobserve", action="store_true",
                    help="read the stored levels again with the installed observer, then print the table")
    ap.add_argument("--retry", type=int, default=None, metavar="L",
                    help="Newton again from stored level L's iterate when it did not converge")
    ap.add_argument("--release", type=int, default=None, metavar="L",
                    help="re-solve stored level L without the dimple hold and store the free state beside it")
    ap.add_argument("--released", action="store_true", help="print the table of the held and free states")
    ap.add_argument("--level", type=int, default=None, help=argparse.SUPPRESS)  # one level, in this process
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    for name in ("shellinfer.solver.newton", "shellinfer.solver.linalg"):
        logging.getLogger(name).setLevel(logging.INFO if args.retry is not None else logging.WARNING)
    series = series_of(args.series, args.start, args.amplitude, args.fvk)
    budget = args.level_timeout - BUDGET_MARGIN_S if args.budget is None else args.budget
    if not 0 < budget < args.level_timeout:
        raise SystemExit(f"resolved_w: --budget {budget:g} s must lie between 0 and --level-timeout "
                         f"({args.level_timeout:g} s)")
    if args.deflate:
        fvk_root(args.fvk).mkdir(parents=True, exist_ok=True)
        _, summary = deflated_state(args.fvk)
        print(f"fvk {args.fvk:g}: deflation to dV/V {DV}: {summary['steps']} equilibria, this process "
              f"{summary['wall_seconds']:.0f} s")
        return
    if args.level is not None:
        run_level(args.level, args.max_vertices, series, retry=args.retry is not None, budget_s=args.budget)
        return
    if args.retry is not None:
        cmd = _level_command(args.retry, series, args.max_vertices, args.level_timeout, budget, retry=True)
        try:
            rc = subprocess.run(cmd, timeout=args.level_timeout).returncode
        except subprocess.TimeoutExpired:
            raise SystemExit(f"resolved_w: the retry of level {args.retry} did not finish within "
                             f"{args.level_timeout:g} s (its stored iterate is kept)")
        if rc:
            raise SystemExit(rc)
    if args.release is not None:
        release_level(args.release, series, budget)
        return
    if args.released:
        print(f"fvk {args.fvk:g}, nu {NU:g}, dV/V {DV}: held and free states (seed {SEED})")
        print(released_table(args.levels, args.fvk))
        return
    if args.starts:
        print(f"fvk {args.fvk:g}, nu {NU:g}, dV/V {DV}, W starts of amplitude {args.amplitude:g} (seed {SEED})")
        print(starts_table(args.levels, args.fvk))
        return
    if args.reobserve:
        reobserve(args.levels, series)
    elif not args.table and args.retry is None:
        run_levels(args.levels, series, args.max_vertices, args.level_timeout, budget)
    levels = [m for m in (stored(lv, series) for lv in range(args.levels + 1)) if m is not None]
    print(f"fvk {args.fvk:g}, nu {NU:g}, dV/V {DV}, from {VERTICES} vertices (seed {SEED}), series "
          f"{series.name or '(first)'}, start {'the deflation' if series.start is None else f'W {series.start}'}")
    print(table(levels))


if __name__ == "__main__":
    main()
