"""A row of states of one run seen along the dimple axis, faces coloured by mean curvature
(observe_render.py's colours), the observer's reading above each (docs/observe_figures/).

Run: python benchmarks/observe_figure.py REST.ply OUT.png MESH.ply [...]   (meshes of one `shellinfer
simulate` run: DIR/meshes/rest.ply and DIR/meshes/step*.ply; REST '-': no rest mesh, e.g. for npz
meshes of several runs)
"""
import sys
sys.path.insert(0, "/work/main/benchmarks")
import numpy as np, matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import observe_render as OR
from shellinfer.solver.mesh import axis_frame
rest = None if sys.argv[1] == "-" else OR.load_mesh(sys.argv[1])[0]
out = sys.argv[2]; paths = sys.argv[3:]
fig, axes = plt.subplots(1, len(paths), figsize=(1.9 * len(paths), 2.2), dpi=90)
for ax, p in zip(axes, paths):
    x, f = OR.load_mesh(p)
    xs, curv, ob = OR.observe_frame(x, f, rest)
    axis, f1, _ = axis_frame(np.asarray(ob.axis))
    col = plt.get_cmap("coolwarm")(0.5 + 0.5 * np.clip((curv - OR.CURVATURE_CENTRE) / OR.CURVATURE_SPAN, -1, 1))
    # Enlarged to the rim (1 R) unless the rim reaches past 0.8 R (deep states: the whole projection).
    OR._view(xs, f, axis, f1, col, ax, 1.0 if rest is not None and ob.rim_radius_over_r < 0.8 else None)
    dv = p.split("_dv")[-1][:5]
    read = {"polygonal": f"W {ob.folds}", "multi": f"multi W {ob.folds}"}.get(
        ob.state, ob.state[:5] + ".")
    ax.set_title(f"dV/V {dv}\nobserve: {read}, p_poly {ob.p_polygonal:.2f}", fontsize=7)
fig.subplots_adjust(left=0, right=1, bottom=0, top=0.8, wspace=0.03)
fig.savefig(out); print(out)
