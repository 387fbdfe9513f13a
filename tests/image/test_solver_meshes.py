"""Renders of real solver equilibria (not procedural shapes): axisymmetric bowls of gamma = 9330,
nu = 0.5 at dV/V = 0.05, 0.10, 0.15 on 2,562 vertices, exported by `shellinfer simulate`
(tests/data/solver_meshes/). Their crest (the highest point per azimuth in the dimple frame, a
smooth curvature ridge some 0.1 R wide) lies at rho = 0.60, 0.68-0.71 and 0.77 R.

Issue 3: the image module used to place this rim at 0.91 R (Lambert, bright field) or miss it
(specular, fluorescence): its detector only knew sharp rim lines, and the icosahedral mesh's 0.4 %
five-fold rim texture would then have been read as W = 5 folds."""

from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from shellinfer.solver.energy import bending
from shellinfer.solver.mesh import build_reference
from shellinfer.solver.observe import fit_sphere, observe_shape

from shellinfer.image import measure_array
from shellinfer.image import synthetic as syn

DATA = Path(__file__).resolve().parents[1] / "data" / "solver_meshes"
MESHES = ("fvk9330_nu0.5_v2562_dv0.050.ply", "fvk9330_nu0.5_v2562_dv0.100.ply", "fvk9330_nu0.5_v2562_dv0.150.ply")


def _face_on(x, faces):
    g = build_reference(len(x))
    ob = observe_shape(x, faces, g.edges, d_over_r=0.031, face_curvature=bending.mean_curvature(x, g.stencil, faces))
    a = np.asarray(ob.axis)
    v, c = np.cross(a, [0, 0, 1.0]), a[2]
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    rot = np.eye(3) + K + K @ K / (1 + c)
    r = np.linalg.norm(x - x.mean(0), axis=1)
    cen, R = fit_sphere(x[r > np.quantile(r, 0.6)])
    return ((x - cen) / R) @ rot.T, ob


@pytest.fixture(scope="module", params=MESHES)
def bowl(request):
    m = trimesh.load(DATA / request.param, process=False)
    faces = np.asarray(m.faces)
    xr, ob = _face_on(np.asarray(m.vertices), faces)
    nm = syn.rasterize([(syn.place(xr, (200, 200), 150), faces)], (400, 400), supersample=2)
    return request.param, xr, ob, nm


def test_solver_mesh_rim_on_the_mesh(bowl):
    name, xr, ob, _ = bowl
    assert ob.state == "axisymmetric"
    # The crest (highest vertex per 10-degree sector) agrees with the observer's curvature-weighted rim.
    phi = np.arctan2(xr[:, 1], xr[:, 0])
    rho = np.hypot(xr[:, 0], xr[:, 1])
    sector = ((phi + np.pi) / (2 * np.pi) * 36).astype(int) % 36
    crest = [rho[np.argmax(np.where((sector == k) & (xr[:, 2] > 0) & (rho > 0.3), xr[:, 2], -9))] for k in range(36)]
    assert np.mean(crest) == pytest.approx(ob.rim_radius_over_r, abs=0.03), name


@pytest.mark.parametrize("shading", syn.SHADINGS)
def test_solver_mesh_render_measured(bowl, shading):
    name, _, ob, nm = bowl
    rng = np.random.default_rng(1)
    img = syn.acquire(syn.downsample(syn.shade(nm, shading), 2), syn.Camera(blur_px=1.0), rng)
    (meas,) = measure_array(img.astype(np.float32), rng=np.random.default_rng(0))
    assert meas.state == "axisymmetric", (name, shading, meas.state, meas.folds)
    # Measured on these renders: -0.017 .. -0.034 R (the crest, not the observer's curvature centroid).
    assert meas.rim_radius_px / meas.capsule_radius_px == pytest.approx(ob.rim_radius_over_r, abs=0.05), (name, shading)
    assert meas.rim_clipped_fraction == 0.0
