"""Pack the meshes of `shellinfer simulate` runs into aligned, compressed npz files for the corpus.

Run: python benchmarks/image_corpus/pack_meshes.py --fvk G --poisson NU RUN_DIR [--out meshes/]
     python benchmarks/image_corpus/pack_meshes.py --fvk G --poisson NU --files MESH... (icosphere runs)
     python benchmarks/image_corpus/pack_meshes.py --recount PACKED.npz...  (the examiner's count again)
Each RUN_DIR/meshes/step*_dv*.ply becomes fvk{G}_nu{NU}_v{N}_dv{X}.npz holding float32 vertices (R = 1,
sphere centre at the origin, depression axis +z: geometry.align_mesh, then the normal of the crest's
plane: truth.rim_plane_axis), int32 faces, dv_over_v (from the
enclosed volume against RUN_DIR/meshes/rest.ply, whose vertices also pick the undeformed side), the sphere radius before scaling, fvk, nu, and the examiner's count (truth.count_folds: truth_state,
truth_folds, truth_folds_curvature, truth_rim_radius, truth_modulation). --recount rewrites only those
truth fields of packed files (after a change of the examiner; the vertices, and so the corpus's images,
stay as they are) and prints the counts that changed.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

import geometry as G  # noqa: E402
import truth as T  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
UNCOUNTED_DV = 0.05  # a volume deficit this large with no crest found: the count failed (not used)
LOPSIDED = 0.33  # a crest radius varying by more than +-33 %: a dimple not seen along its axis (not used)


def icosphere(n_vertices):
    """trimesh's icosphere with n_vertices = 10 4^k + 2 (the solver's: same vertex order and faces)."""
    return trimesh.creation.icosphere(subdivisions=int(round(np.log((n_vertices - 2) / 10) / np.log(4))))


def icosphere_rest(faces, n_vertices):
    """The rest mesh of a solver run without its rest.ply, checked by the faces."""
    ico = icosphere(n_vertices)
    if not np.array_equal(np.asarray(ico.faces), np.asarray(faces)):
        raise SystemExit("pack_meshes: faces differ from the icosphere's: pass the run's rest mesh")
    return np.asarray(ico.vertices)


def load_any(path):
    if path.endswith(".npz"):
        d = np.load(path)
        v = d["vertices"]
        return v, d["faces"] if "faces" in d.files else icosphere(len(v)).faces
    m = trimesh.load(path, process=False)
    return m.vertices, m.faces


def pack_run(run_dir, fvk, nu, out_dir, tag=""):
    rest = trimesh.load(os.path.join(run_dir, "meshes", "rest.ply"), process=False)
    paths = sorted(glob.glob(os.path.join(run_dir, "meshes", "step*_dv*.ply")))
    return pack_files(paths, fvk, nu, out_dir, rest.vertices, tag)


def pack_files(paths, fvk, nu, out_dir, rest_vertices=None, tag=""):
    written = []
    for path in paths:
        verts, faces = load_any(path)
        rest = icosphere_rest(faces, len(verts)) if rest_vertices is None else rest_vertices
        v, f, radius, dv, dimple = G.align_mesh(verts, faces, rest, path)
        if dimple:
            v = T.rim_plane_axis(v, f).astype(np.float32)
        name = f"fvk{fvk:g}_nu{nu:g}{tag}_v{len(v)}_dv{dv:.3f}.npz"
        np.savez_compressed(os.path.join(out_dir, name), vertices=v, faces=f, dv_over_v=dv,
                            radius=radius, fvk=fvk, nu=nu, source=os.path.basename(path), **truth_fields(v, f, dv))
        written.append(name)
    return written


def truth_fields(v, f, dv):
    """The examiner's count of an aligned mesh as the packed file's truth_* fields."""
    c = T.count_folds(v, f, subdivide=T.SUBDIVIDE)
    failed = (c.state == "spherical" and dv > UNCOUNTED_DV) or c.modulation > LOPSIDED
    return dict(truth_state="uncounted" if failed else c.state, truth_folds=c.folds,
                truth_folds_curvature=c.folds_curvature, truth_rim_radius=c.rim_radius,
                truth_modulation=c.modulation)


def recount(path):
    """Rewrite a packed file's truth_* fields with the examiner's count; returns (old, new) (state, W)."""
    with np.load(path) as d:
        fields = {k: d[k] for k in d.files}
    old = (str(fields["truth_state"]), int(fields["truth_folds"]))
    fields.update(truth_fields(fields["vertices"], fields["faces"], float(fields["dv_over_v"])))
    np.savez_compressed(path, **fields)
    return old, (str(fields["truth_state"]), int(fields["truth_folds"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run_dir", nargs="+", help="a simulate run folder, or (with --files) mesh files (PLY/npz)")
    ap.add_argument("--files", action="store_true", help="run_dir are mesh files of an icosphere run")
    ap.add_argument("--tag", default="", help="added to the names after nu (e.g. _cotangent)")
    ap.add_argument("--recount", action="store_true", help="run_dir are packed files: recount their truth")
    ap.add_argument("--fvk", type=float)
    ap.add_argument("--poisson", type=float)
    ap.add_argument("--out", default=os.path.join(HERE, "meshes"))
    args = ap.parse_args()
    if args.recount:
        for path in args.run_dir:
            old, new = recount(path)
            print(os.path.basename(path), *old, "->", *new, "(changed)" if old != new else "")
        return
    if args.fvk is None or args.poisson is None:
        ap.error("--fvk and --poisson are required to pack")
    os.makedirs(args.out, exist_ok=True)
    if args.files:
        names = pack_files(args.run_dir, args.fvk, args.poisson, args.out, tag=args.tag)
    else:
        names = [n for d in args.run_dir for n in pack_run(d, args.fvk, args.poisson, args.out, args.tag)]
    for name in names:
        print(name)


if __name__ == "__main__":
    main()
