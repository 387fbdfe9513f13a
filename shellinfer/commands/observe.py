"""``shellinfer observe MESH... --out shapes.csv``: state, fold count W, rim and DeltaV/V of deflated
shells given as triangle meshes (PLY, OBJ, STL, OFF, ... via trimesh) from any program, with the
observer the solver and the tables use (``shellinfer.solver.observe.observe_surface``)."""

from __future__ import annotations

import logging
import math
import sys
from dataclasses import asdict, fields
from pathlib import Path

log = logging.getLogger(__name__)


def register(subparsers):
    p = subparsers.add_parser(
        "observe", help="state, fold count W, rim and dV/V of deflated shells given as triangle meshes",
        description="Observe closed triangulated shells (one per file; PLY, OBJ, STL, OFF, ... read by "
                    "trimesh) from shellinfer simulate or any other program: state (spherical / "
                    "axisymmetric / polygonal / multi), fold count W, rim radius and angle, depth, "
                    "DeltaV/V, and how well the mesh resolves the shape (largest hinge angle, edges "
                    "folded past 90 deg). One CSV row per mesh.")
    p.add_argument("meshes", nargs="+", metavar="MESH", help="mesh files, one closed shell each")
    p.add_argument("--rest", type=Path, default=None, metavar="MESH",
                   help="the same mesh at rest (same vertices and faces, in the same order): gives V0 and "
                        "finds the depression materially, as the solver does (e.g. DIR/meshes/rest.ply "
                        "of shellinfer simulate)")
    p.add_argument("--radius", type=float, default=None, metavar="R0",
                   help="rest radius in the meshes' units (gives V0 = 4/3 pi R0^3); default: from --rest, "
                        "else the sphere fitted to the undeformed part")
    p.add_argument("--d-over-r", type=float, default=0.0, metavar="X",
                   help="the shells' thickness ratio d/R where known (a depression shallower than 2 d is "
                        "not one); default 0: the observer's floor of 0.02 R")
    p.add_argument("--out", type=Path, required=True, help="results CSV (written atomically)")
    p.set_defaults(func=run)


def load_surface(path, *, keep_order: bool = False):
    """(vertices, faces) of the single closed shell in ``path``; trimesh merges duplicated
    vertices (STL) and orients the faces outward unless ``keep_order`` (a rest mesh must match
    vertex for vertex). ValueError with the reason otherwise."""
    import numpy as np
    import trimesh

    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable or unknown files
        raise ValueError(f"cannot read a triangle mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("no triangles in the file")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError("vertex coordinates are not all finite numbers")
    if not keep_order:
        mesh.merge_vertices()  # STL and some exporters repeat a vertex in every face
        mesh.remove_unreferenced_vertices()
    bodies = mesh.body_count
    if bodies != 1:
        hint = (" (with --rest, vertices are not merged: use a format that shares them, PLY/OBJ/OFF, not STL)"
                if keep_order else "")
        raise ValueError(f"{bodies} separate surfaces; one shell per file{hint}")
    if not mesh.is_watertight:
        raise ValueError("not a closed surface (open edges or edges shared by more than two faces)")
    if not keep_order:
        trimesh.repair.fix_normals(mesh)  # consistent winding, outward
    x = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if keep_order and not mesh.is_winding_consistent:
        raise ValueError("faces not consistently oriented")
    if keep_order and mesh.volume < 0:
        f = f[:, ::-1].copy()
    return x, f


def run(args) -> int:
    import pandas as pd

    from ..errors import InputError
    from ..fileio import atomic_write_bytes
    from ..solver.observe import SurfaceObservation, observe_surface

    if args.radius is not None and not (math.isfinite(args.radius) and args.radius > 0):
        raise InputError(f"--radius must be a positive number, got {args.radius}")
    if not (math.isfinite(args.d_over_r) and 0 <= args.d_over_r < 1):
        raise InputError(f"--d-over-r must lie in [0, 1), got {args.d_over_r}")
    if args.rest is not None and args.radius is not None:
        raise InputError("give --rest or --radius, not both")
    rest = None
    if args.rest is not None:
        try:
            rest = load_surface(args.rest, keep_order=True)
        except ValueError as exc:
            raise InputError(f"{args.rest}: {exc}") from None
    blank = {f.name: None for f in fields(SurfaceObservation)}
    rows, failed = [], 0
    for path in args.meshes:
        try:
            x, faces = load_surface(path, keep_order=rest is not None)
            if rest is not None and (len(x) != len(rest[0]) or faces.shape != rest[1].shape
                                     or not (faces == rest[1]).all()):
                raise ValueError(f"its vertices or faces differ from the rest mesh {args.rest} "
                                 f"({len(x)} vs {len(rest[0])} vertices)")
            ob = observe_surface(x, faces, d_over_r=args.d_over_r, x_rest=None if rest is None else rest[0],
                                 radius=args.radius)
        except ValueError as exc:
            failed += 1
            sys.stderr.write(f"shellinfer: {path}: {exc}\n")
            rows.append({"file": str(path), "status": "error", "error": str(exc), **blank})
            continue
        row = {"file": str(path), "status": "ok", "error": "", **asdict(ob)}
        row["rim_radius_input"] = ob.rim_radius_over_r * ob.reference_radius_input
        row["depth_input"] = ob.depth_over_r * ob.reference_radius_input
        rows.append(row)
        log.info("%s: %s, W %d, dV/V %.4f (%s)", path, ob.state, ob.folds, ob.dv_over_v, ob.dv_source)
    atomic_write_bytes(args.out, pd.DataFrame(rows).to_csv(index=False).encode())
    log.info("%d row(s) written to %s", len(rows), args.out)
    return 1 if failed else 0
