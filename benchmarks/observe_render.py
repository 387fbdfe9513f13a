"""Renders of deflated shells for checking the mesh observer's fold count W by eye (docs/observe.md).

Each mesh (a solver PLY, or an npz with ``vertices`` and optionally ``faces``; icosphere faces are
rebuilt from the vertex count when absent) is drawn three ways, orthographic, painter's order:
1. along the observed dimple axis, faces coloured by their mean curvature (white the sphere's
   2/R, blue less: the inverted cap, red more: the rim's ridge) under Lambert shading: the
   concave inverted cap's tips are the s-cones;
2. along the axis, grey, light 50 deg off the axis (what a reflected-light micrograph shows);
3. 40 deg off the axis, grey.
With ``--label`` the observer's reading (state, W, folds_sd, p_polygonal) is written in the title
and its corner azimuths are ticked outside the rim on panel 1; without it (the default) the panels
carry only the file name, so that the eye count is made first.

Run: python benchmarks/observe_render.py --out DIR [--label] [--rest REST.ply] MESH [...]
"""

from __future__ import annotations

import argparse
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from shellinfer.solver.energy import bending  # noqa: E402
from shellinfer.solver.mesh import axis_frame, build_reference, connectivity  # noqa: E402
from shellinfer.solver.observe import observe_shape  # noqa: E402

#: The colour map is centred on the sphere's mean curvature (white: undeformed) and saturates at
#: +-CURVATURE_SPAN from it (times 1/R): the inverted cap (-2/R) full blue, the rim's ridge red.
CURVATURE_CENTRE = 2.0
CURVATURE_SPAN = 4.0
#: Tilt of the third panel's view from the dimple axis, and of the grey panels' light.
OFF_AXIS_DEG = 40.0
LIGHT_DEG = 50.0


def load_mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    if path.endswith(".npz"):
        d = np.load(path, allow_pickle=False)
        x = d["vertices"].astype(float)
        faces = d["faces"].astype(np.int64) if "faces" in d.files else build_reference(len(x)).faces
        return x, faces
    import trimesh

    m = trimesh.load(path, process=False)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def observe_frame(x, faces, x_rest=None):
    """Centred, scaled (volume-equivalent radius 1) positions, face curvature, and the observation."""
    _, stencil, edges = connectivity(faces)
    xs = x - x.mean(0)
    a, b, c = xs[faces[:, 0]], xs[faces[:, 1]], xs[faces[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    rv = (3 * vol / (4 * np.pi)) ** (1 / 3)
    xs = xs / rv
    xr = None if x_rest is None else (x_rest - x_rest.mean(0)) / rv
    curv = bending.mean_curvature(xs, stencil, faces)
    ob = observe_shape(xs, faces, edges, d_over_r=0.0, face_curvature=curv, x_rest=xr)
    return xs, curv, ob


def _view(xs, faces, view, up, colours, ax, extent):
    """Orthographic projection along -view (the viewer at +view), back faces culled, far first."""
    e1 = np.cross(up, view)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(view, e1)
    tri = xs[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    front = n @ view > 0
    depth = (tri.mean(1) @ view)[front]
    order = np.argsort(depth)
    t = tri[front][order]
    poly = np.stack([t @ e1, t @ e2], axis=-1)
    ax.add_collection(PolyCollection(poly, facecolors=colours[front][order], edgecolors="none", antialiased=False))
    extent = 1.04 * float(np.abs(poly).max()) if extent is None else extent
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.axis("off")
    return e1, e2


def render(path, out_dir, label=False, x_rest=None, size_in=3.2):
    x, faces = load_mesh(path)
    xs, curv, ob = observe_frame(x, faces, x_rest)
    axis = np.asarray(ob.axis) if ob.state != "spherical" else np.array([0.0, 0.0, 1.0])
    axis, f1, _ = axis_frame(axis)
    tri = xs[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    light_t = np.radians(LIGHT_DEG)
    light = np.cos(light_t) * axis + np.sin(light_t) * f1
    lam = np.clip(n @ light, 0.0, 1.0)
    cmap = plt.get_cmap("coolwarm")
    coloured = cmap(0.5 + 0.5 * np.clip((curv - CURVATURE_CENTRE) / CURVATURE_SPAN, -1, 1))
    coloured[:, :3] *= (0.35 + 0.65 * np.clip(n @ axis, 0, 1))[:, None]
    grey = np.repeat((0.08 + 0.92 * lam)[:, None], 3, axis=1)
    grey = np.column_stack([grey, np.ones(len(grey))])
    fig, axes = plt.subplots(1, 3, figsize=(3 * size_in, size_in + 0.4), dpi=110)
    up = f1
    ext = None  # each panel its projection's extent
    e1, e2 = _view(xs, faces, axis, up, coloured, axes[0], ext)
    _view(xs, faces, axis, up, grey, axes[1], ext)
    off = np.radians(OFF_AXIS_DEG)
    _view(xs, faces, np.cos(off) * axis + np.sin(off) * np.cross(axis, f1), up, grey, axes[2], ext)
    name = os.path.splitext(os.path.basename(path))[0]
    title = name
    if label:
        title += (f"\nobserve: {ob.state} W={ob.folds} (cand {ob.folds_candidate}, sd {ob.folds_sd:.2f}, "
                  f"p_poly {ob.p_polygonal:.2f})")
        _, a1, a2 = axis_frame(axis)
        for phi in ob.corner_azimuths:
            d = np.cos(phi) * a1 + np.sin(phi) * a2
            u, v = d @ e1, d @ e2
            r0 = ob.rim_radius_over_r * ob.sphere_radius
            axes[0].plot([u * (r0 + 0.04), u * (r0 + 0.14)], [v * (r0 + 0.04), v * (r0 + 0.14)], "k-", lw=1.5)
    fig.suptitle(title, fontsize=8)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.88, wspace=0.02)
    os.makedirs(out_dir, exist_ok=True)
    png = os.path.join(out_dir, name + ("_labelled" if label else "") + ".png")
    fig.savefig(png)
    plt.close(fig)
    return png, ob


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("meshes", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--label", action="store_true", help="write the observer's reading and tick its corners")
    ap.add_argument("--rest", help="the rest mesh (same vertices): material depression criterion")
    args = ap.parse_args()
    x_rest = load_mesh(args.rest)[0] if args.rest else None
    for path in args.meshes:
        png, ob = render(path, args.out, args.label, x_rest)
        print(f"{png}\t{ob.state}\tW={ob.folds}\tcand={ob.folds_candidate}\tsd={ob.folds_sd:.2f}\t"
              f"p_poly={ob.p_polygonal:.2f}\trim={ob.rim_radius_over_r:.3f}")


if __name__ == "__main__":
    main()
