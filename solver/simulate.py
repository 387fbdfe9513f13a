"""``simulate``: one in-silico deflation with its provenance, written as it goes.

Outputs (when ``out_dir`` is given): ``trajectory.csv`` (rewritten atomically after every
equilibrium, so an interrupted run keeps what it finished), ``summary.json`` and PLY meshes
of chosen steps under ``meshes/`` (readable by ParaView, MeshLab, trimesh). A run that refines
its mesh writes the rest shell of every mesh it used (``meshes/rest.ply`` the initial one,
``meshes/rest_step<k>_v<N>.ply`` each refined one, from step k on), so that every exported
state has its rest mesh vertex for vertex; ``summary.json`` "mesh" says which file is which.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..laws import FVK_BUCKLE2_MIN, buckle2_volume, folds_deflated
from ._version import __version__
from ._io import atomic_write, json_default
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .deflate import DeflationSettings, deflate, transitions
from .records import EquilibriumRecord
from .interrupt import deferred_stop
from .linalg import backend_name
from .material import Material
from .mesh import default_vertices, icosphere_subdivisions, ICOSPHERE_VERTICES
from .model import BENDING_FORMS, build_model
from .newton import NewtonSettings
from .refine import RefineSettings, min_rest_edge

log = logging.getLogger(__name__)

DEFAULT_MESH_DV = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


@dataclass
class SimulationResult:
    trajectory: "object"  # pandas.DataFrame
    summary: dict
    final_positions: np.ndarray
    faces: np.ndarray


def export_mesh(path: Path, x: np.ndarray, faces: np.ndarray):
    """PLY (binary) of the current shape, via trimesh."""
    import trimesh

    data = trimesh.Trimesh(vertices=x, faces=faces, process=False).export(file_type="ply")
    atomic_write(path, data if isinstance(data, bytes) else data.encode())


def versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version(), "shellinfer_solver": __version__,
           "mkl_cbwr": os.environ.get("MKL_CBWR")}  # MKL's reproducibility mode (linalg.py)
    for pkg in ("numpy", "scipy", "trimesh", "numba", "pypardiso", "mkl", "pandas"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def simulate(fvk: float, poisson: float, *, vertices: int | None = None, dv_max: float = 0.8, seed: int = 0,
             out_dir=None, progress: bool = False, mesh_dv=DEFAULT_MESH_DV,
             newton: NewtonSettings | None = None, step_max: float = 0.02,
             fold_probe_dv: tuple = (), hold_release: float | None = None,
             bending: str = "koiter", resume: bool = False,
             checkpoint_every_s: float | None = 30.0, final_mesh: bool = True,
             stop_when_folded: bool = False, refine: RefineSettings | None = None) -> SimulationResult:
    """Deflate a shell of Foppl-von Karman number ``fvk`` and Poisson ratio ``poisson``
    from DeltaV/V = 0 to ``dv_max``; see deflate.py for the protocol. ``bending``: the
    minimised bending energy, 'koiter' (midedge Koiter, default), 'cotangent' (the paper's
    vertex form) or 'cotangent-perp' (its star_perp variant; model.CotangentShellModel).

    With ``out_dir``, the loop's state is saved to ``out_dir/checkpoint.npz`` after an
    equilibrium when ``checkpoint_every_s`` seconds have passed since the last save (0: after
    every one; None: never), and at the end or on an interrupt. ``resume=True`` continues the
    run from that checkpoint (same model and settings; ``dv_max`` may be larger than the
    checkpointed run's), CheckpointError if there is none or it belongs to another run.
    ``stop_when_folded``: end at the first equilibrium with faces folded past 90 deg (the mesh no
    longer resolves the shape; DeflationSettings.stop_when_folded). ``final_mesh``: also export the
    last equilibrium's mesh (``meshes/final_step*.ply``). With any
    mesh export the rest shell is written too (``meshes/rest.ply``, same vertices and faces).
    ``refine``: refine the mesh locally between equilibria (refine.RefineSettings,
    deflate.refine_mesh); the summary's "mesh" then records the mesh the run ended with (vertices,
    faces, largest face generation, shortest rest edge) and every refinement, and ``faces`` of the
    result are the final mesh's.
    """
    if bending not in BENDING_FORMS:
        raise ValueError(f"bending must be one of {tuple(BENDING_FORMS)}, got {bending!r}")
    import pandas as pd

    material = Material(fvk, poisson)
    if not 0.0 < dv_max < 1.0:
        raise ValueError(f"dv_max must lie in (0, 1), got {dv_max}")
    requested = vertices
    vertices = default_vertices(fvk) if vertices is None else vertices
    vertices = ICOSPHERE_VERTICES[icosphere_subdivisions(vertices)]
    out = Path(out_dir) if out_dir is not None else None
    ckpt_path = out / "checkpoint.npz" if out is not None else None
    start = None
    if resume:
        if ckpt_path is None:
            raise ValueError("resume needs out_dir (the run directory holding checkpoint.npz)")
        if not ckpt_path.exists():
            raise CheckpointError(f"{ckpt_path}: no checkpoint to resume from")
        start = load_checkpoint(ckpt_path)
    t0 = time.perf_counter() - (start.elapsed_seconds if start is not None else 0.0)
    model = build_model(material, vertices, bending)
    settings = DeflationSettings(dv_max=dv_max, seed=seed, step_max=step_max, newton=newton or NewtonSettings(),
                                 fold_probe_dv=tuple(fold_probe_dv), hold_release=hold_release,
                                 stop_when_folded=stop_when_folded, refine=refine)
    # A resumed checkpoint's fingerprint and dV/V are checked by deflate, before it writes anything.
    if start is None and ckpt_path is not None and ckpt_path.exists() and checkpoint_every_s is not None:
        # Starting over would overwrite it at the first equilibrium: a lost multi-hour state.
        raise CheckpointError(f"{ckpt_path} holds the checkpoint of an earlier run: resume it (--resume), "
                              "or remove it or choose another output directory to start over")
    rows = [asdict(r) for r in start.records] if start is not None else []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(dv_max * 1000), unit="‰ dV/V", desc=f"fvk={fvk:g} nu={poisson:g}", leave=True)
    done_dv = start.dvs[-1] if start is not None else -1.0
    pending_mesh = sorted(v for v in mesh_dv if done_dv + 1e-9 < v <= dv_max + 1e-9)
    # The rest mesh of the current state (a refined run's changes; deflate's on_mesh) and the
    # rest files written for each one.
    mesh_now = [start.state.mesh if start is not None else None]
    rest_files = [dict(step=0, vertices=vertices, file="meshes/rest.ply")]
    if start is not None:
        rest_files += [dict(step=r["step"] + 1, vertices=r["vertices"], file=_rest_name(r["step"] + 1, r["vertices"]))
                       for r in start.state.refinements if r.get("outcome") == "refined"]
    faces_now = lambda: model.geometry.faces if mesh_now[0] is None else mesh_now[0].geometry.faces  # noqa: E731
    last_x = [start.x_last if start is not None else model.geometry.x0]
    latest = [None, True]  # last checkpoint handed over by deflate, and whether it is saved
    saved_at = [-np.inf]

    def summary_dict(recs, stop, wall, solver):
        s = dict(
            fvk=fvk, poisson=poisson, d_over_r=material.d_over_r, vertices=vertices, vertices_requested=requested,
            edge_length_over_r=model.geometry.mean_edge_length, elastic_length_over_r=material.elastic_length,
            edge_over_sqrt_dr=model.geometry.mean_edge_length / np.sqrt(material.d_over_r),
            steps=len(recs), dv_reached=recs[-1].dv_over_v if recs else 0.0, stop_reason=stop,
            wall_seconds=wall, seed=seed, thin_shell_valid=material.thin_shell_valid,
            theory=dict(buckle1_dv_over_v=material.buckle1_dv_theory,
                        buckle1_pressure_over_landau=material.buckle1_pressure_theory,
                        buckle2_dv_over_v=(float(buckle2_volume(material.d_over_r, poisson))
                                           if fvk >= FVK_BUCKLE2_MIN else None),
                        folds_deflated=float(folds_deflated(material.d_over_r))),
            solver_version=__version__, versions=versions(), linear_solver=backend_name(settings.newton.backend),
            settings=dict(asdict(settings), mesh="icosphere (trimesh)", bending=bending,
                          energy="CST Green-strain stretching + " + BENDING_FORMS[bending]),
        )
        s.update(transitions(recs, material) if recs else {})
        final = model.geometry if mesh_now[0] is None else mesh_now[0].geometry
        refinements = list(latest[0].state.refinements) if latest[0] is not None else []
        s["mesh"] = dict(vertices=int(final.n_vertices), faces=int(len(final.faces)),
                         max_generation=0 if mesh_now[0] is None else int(mesh_now[0].generation.max()),
                         min_edge_over_r=min_rest_edge(final), mean_edge_over_r=final.mean_edge_length,
                         refined=mesh_now[0] is not None, refinements=refinements, rest_files=list(rest_files))
        if solver is not None:
            c = solver.counters.as_dict()
            s["counters"] = dict(newton_iterations=c["iterations"], factorizations=c["factorizations"],
                                 analyses=c["analyses"], factor_seconds=c["factor_seconds"],
                                 derivative_seconds=c["derivative_seconds"], gradient_checks=c["gradient_checks"],
                                 escapes=c["escapes"], eigen_checks=c["eig_checks"], eigen_seconds=c["eig_seconds"],
                                 krylov_steps=c["krylov_solves"], krylov_iterations=c["krylov_iterations"],
                                 krylov_fallbacks=c["krylov_fallbacks"], krylov_seconds=c["krylov_seconds"])
        # Each resume: the step, dV/V and compute time at which the run was continued (checkpoint.py).
        s["resumes"] = list(latest[0].resumes) if latest[0] is not None else []
        return s

    def on_checkpoint(c):
        latest[0], latest[1] = c, False
        if checkpoint_every_s is not None and time.perf_counter() - saved_at[0] >= checkpoint_every_s:
            save_latest()

    def save_latest():
        if latest[0] is not None and not latest[1] and checkpoint_every_s is not None:
            save_checkpoint(ckpt_path, latest[0])
            latest[1] = True
            saved_at[0] = time.perf_counter()

    def on_eq(rec, x):
        rows.append(asdict(rec))
        last_x[0] = x
        if bar is not None:
            bar.n = round(rec.dv_over_v * 1000)
            bar.set_postfix(state=rec.state, W=rec.folds, P=f"{rec.pressure_over_landau:.3f}")
            bar.refresh()
        if out is not None:
            atomic_write(out / "trajectory.csv", pd.DataFrame(rows).to_csv(index=False).encode())
            while pending_mesh and rec.dv_over_v >= pending_mesh[0] - 1e-9:
                export_mesh(out / "meshes" / f"step{rec.step:04d}_dv{rec.dv_over_v:.3f}.ply", x, faces_now())
                pending_mesh.pop(0)

    def on_mesh(mesh, state):
        mesh_now[0] = mesh
        if any(r["vertices"] == mesh.n_vertices for r in rest_files):
            return  # a resumed run's mesh: written by the interrupted run (each refinement adds vertices)
        name = _rest_name(state.k, mesh.n_vertices)
        rest_files.append(dict(step=state.k, vertices=mesh.n_vertices, file=name))
        if out is not None and (pending_mesh or final_mesh):
            export_mesh(out / name, mesh.geometry.x0, mesh.geometry.faces)

    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if (pending_mesh or final_mesh) and not (out / "meshes" / "rest.ply").exists():
            # The rest shell, vertex for vertex: `shellinfer observe --rest` reads V0 and the
            # material depression criterion from it (observe.observe_surface).
            export_mesh(out / "meshes" / "rest.ply", model.geometry.x0, model.geometry.faces)
    solver = None
    try:
        # Signals during the deflation stop it at the next Newton iteration (interrupt.py), so that
        # the checkpoint below is saved even when the signal lands inside compiled code.
        with deferred_stop() as request:
            recs, stop, solver = deflate(model, settings, on_equilibrium=on_eq, t_start=t0, resume=start,
                                         on_checkpoint=on_checkpoint if out is not None else None, stop=request,
                                         on_mesh=on_mesh)
    except CheckpointError as e:
        raise CheckpointError(f"{ckpt_path}: {e}") from None
    except KeyboardInterrupt:
        recs, stop = None, "interrupted"
    finally:
        if bar is not None:
            bar.close()
        if out is not None:
            save_latest()  # the last equilibrium's state, also on an interrupt
    recs = [EquilibriumRecord(**r) for r in rows]
    wall = time.perf_counter() - t0
    summary = summary_dict(recs, stop, wall, solver)
    if out is not None:
        if recs and final_mesh:
            export_mesh(out / "meshes" / f"final_step{recs[-1].step:04d}_dv{recs[-1].dv_over_v:.3f}.ply", last_x[0],
                        faces_now())
        atomic_write(out / "summary.json", json.dumps(summary, indent=2, default=json_default).encode())
    if stop == "interrupted":
        raise KeyboardInterrupt
    return SimulationResult(pd.DataFrame(rows), summary, last_x[0], faces_now())


def _rest_name(step: int, vertices: int) -> str:
    """The rest mesh file of a refined mesh first used at ``step``."""
    return f"meshes/rest_step{step:04d}_v{vertices}.ply"
