"""``simulate``: one in-silico deflation with its provenance, written as it goes.

Outputs (when ``out_dir`` is given): ``trajectory.csv`` (rewritten atomically after every
equilibrium, so an interrupted run keeps what it finished), ``summary.json`` and PLY meshes
of chosen steps under ``meshes/`` (readable by ParaView, MeshLab, trimesh).
"""

from __future__ import annotations

import json
import logging
import os
import platform
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .deflate import DeflationSettings, EquilibriumRecord, deflate, transitions
from .linalg import backend_name
from .material import Material
from .mesh import default_vertices, icosphere_subdivisions, ICOSPHERE_VERTICES
from .model import BENDING_FORMS, build_model
from .newton import NewtonSettings

log = logging.getLogger(__name__)

DEFAULT_MESH_DV = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


@dataclass
class SimulationResult:
    trajectory: "object"  # pandas.DataFrame
    summary: dict
    final_positions: np.ndarray
    faces: np.ndarray


def _atomic_write(path: Path, data: bytes):
    """Temporary file + fsync + os.replace (the solver does not import shellinfer.fileio:
    it needs nothing from the rest of the package)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def export_mesh(path: Path, x: np.ndarray, faces: np.ndarray):
    """PLY (binary) of the current shape, via trimesh."""
    import trimesh

    data = trimesh.Trimesh(vertices=x, faces=faces, process=False).export(file_type="ply")
    _atomic_write(path, data if isinstance(data, bytes) else data.encode())


def versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version(), "shellinfer_solver": __version__}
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
             bending: str = "koiter") -> SimulationResult:
    """Deflate a shell of Foppl-von Karman number ``fvk`` and Poisson ratio ``poisson``
    from DeltaV/V = 0 to ``dv_max``; see deflate.py for the protocol. ``bending``: the
    minimised bending energy, 'koiter' (midedge Koiter, default), 'cotangent' (the paper's
    vertex form) or 'cotangent-perp' (its star_perp variant; model.CotangentShellModel).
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
    t0 = time.perf_counter()
    model = build_model(material, vertices, bending)
    settings = DeflationSettings(dv_max=dv_max, seed=seed, step_max=step_max, newton=newton or NewtonSettings(),
                                 fold_probe_dv=tuple(fold_probe_dv), hold_release=hold_release)
    out = Path(out_dir) if out_dir is not None else None
    rows = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(dv_max * 1000), unit="‰ dV/V", desc=f"fvk={fvk:g} nu={poisson:g}", leave=True)
    pending_mesh = sorted(v for v in mesh_dv if v <= dv_max + 1e-9)
    faces = model.geometry.faces
    last_x = [model.geometry.x0]

    def summary_dict(recs, stop, wall, solver):
        s = dict(
            fvk=fvk, poisson=poisson, d_over_r=material.d_over_r, vertices=vertices, vertices_requested=requested,
            edge_length_over_r=model.geometry.mean_edge_length, elastic_length_over_r=material.elastic_length,
            edge_over_sqrt_dr=model.geometry.mean_edge_length / np.sqrt(material.d_over_r),
            steps=len(recs), dv_reached=recs[-1].dv_over_v if recs else 0.0, stop_reason=stop,
            wall_seconds=wall, seed=seed, thin_shell_valid=material.thin_shell_valid,
            theory=dict(buckle1_dv_over_v=material.buckle1_dv_theory,
                        buckle1_pressure_over_landau=material.buckle1_pressure_theory,
                        buckle2_dv_over_v=(8470 * fvk**-1.085 if fvk >= 4170 else None),
                        folds_deflated=0.940 * material.d_over_r**-0.5),
            solver_version=__version__, versions=versions(), linear_solver=backend_name(settings.newton.backend),
            settings=dict(asdict(settings), mesh="icosphere (trimesh)", bending=bending,
                          energy="CST Green-strain stretching + " + BENDING_FORMS[bending]),
        )
        s.update(transitions(recs, material) if recs else {})
        if solver is not None:
            s["counters"] = dict(newton_iterations=solver.iterations, factorizations=solver.factorizations,
                                 analyses=solver.analyses,
                                 factor_seconds=solver.factor_seconds, derivative_seconds=solver.derivative_seconds,
                                 gradient_checks=solver.gradient_checks,
                                 escapes=solver.escapes, eigen_checks=solver.eig_checks,
                                 eigen_seconds=solver.eig_seconds)
        return s

    def on_eq(rec, x):
        rows.append(asdict(rec))
        last_x[0] = x
        if bar is not None:
            bar.n = round(rec.dv_over_v * 1000)
            bar.set_postfix(state=rec.state, W=rec.folds, P=f"{rec.pressure_over_landau:.3f}")
            bar.refresh()
        if out is not None:
            _atomic_write(out / "trajectory.csv", pd.DataFrame(rows).to_csv(index=False).encode())
            while pending_mesh and rec.dv_over_v >= pending_mesh[0] - 1e-9:
                export_mesh(out / "meshes" / f"step{rec.step:04d}_dv{rec.dv_over_v:.3f}.ply", x, faces)
                pending_mesh.pop(0)

    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    solver = None
    try:
        recs, stop, solver = deflate(model, settings, on_equilibrium=on_eq, t_start=t0)
    except KeyboardInterrupt:
        recs, stop = None, "interrupted"
    finally:
        if bar is not None:
            bar.close()
    recs = [EquilibriumRecord(**r) for r in rows]
    wall = time.perf_counter() - t0
    summary = summary_dict(recs, stop, wall, solver)
    if out is not None:
        if recs:
            export_mesh(out / "meshes" / f"final_step{recs[-1].step:04d}_dv{recs[-1].dv_over_v:.3f}.ply", last_x[0], faces)
        _atomic_write(out / "summary.json", json.dumps(summary, indent=2, default=_json_default).encode())
    if stop == "interrupted":
        raise KeyboardInterrupt
    return SimulationResult(pd.DataFrame(rows), summary, last_x[0], faces)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(type(o))
