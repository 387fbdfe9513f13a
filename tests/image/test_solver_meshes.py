"""Renders of a real solver equilibrium (not a procedural shape): the axisymmetric bowl of
gamma = 9330, nu = 0.5 at dV/V = 0.10 on 2,562 vertices, exported by `shellinfer simulate`
(tests/data/solver_meshes/). Its crest, measured on the mesh (highest point per azimuth in
the dimple frame), lies at rho = 0.68-0.71 R.

Known gap (issue 3): the image module misplaces this rim (0.91 R under Lambert and bright
field, not found under specular and fluorescence shading), so the test is an expected failure
until the rim detector handles the smooth fold of a real bowl."""

from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from shellinfer.image import measure_image, synthetic as syn  # noqa: E402
from shellinfer.solver.energy import bending  # noqa: E402
from shellinfer.solver.mesh import build_reference  # noqa: E402
from shellinfer.solver.observe import _fit_sphere, observe_shape  # noqa: E402

MESH = Path(__file__).resolve().parents[1] / "data" / "solver_meshes" / "fvk9330_nu0.5_v2562_dv0.100.ply"


def _face_on(x, faces):
    g = build_reference(len(x))
    ob = observe_shape(x, faces, g.edges, d_over_r=0.031, face_curvature=bending.mean_curvature(x, g.stencil, faces))
    a = np.asarray(ob.axis)
    v, c = np.cross(a, [0, 0, 1.0]), a[2]
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    rot = np.eye(3) + K + K @ K / (1 + c)
    r = np.linalg.norm(x - x.mean(0), axis=1)
    cen, R = _fit_sphere(x[r > np.quantile(r, 0.6)])
    return ((x - cen) / R) @ rot.T, ob


def test_solver_mesh_rim_on_the_mesh():
    m = trimesh.load(MESH, process=False)
    xr, ob = _face_on(np.asarray(m.vertices), np.asarray(m.faces))
    assert ob.state == "axisymmetric"
    assert ob.rim_radius_over_r == pytest.approx(0.70, abs=0.03)


@pytest.mark.xfail(reason="issue 3: rim of a real (solver) bowl misplaced or missed by the image module", strict=False)
@pytest.mark.parametrize("shading", ["lambert", "specular", "brightfield", "fluorescence"])
def test_solver_mesh_render_measured(tmp_path, shading):
    import cv2

    m = trimesh.load(MESH, process=False)
    faces = np.asarray(m.faces)
    xr, ob = _face_on(np.asarray(m.vertices), faces)
    rng = np.random.default_rng(1)
    nm = syn.rasterize([(syn.place(xr, (200, 200), 150), faces)], (400, 400), supersample=2)
    img = syn.acquire(syn.downsample(syn.shade(nm, shading), 2), syn.Camera(blur_px=1.0), rng)
    path = tmp_path / f"bowl_{shading}.png"
    cv2.imwrite(str(path), img)
    (meas,) = measure_image(path)
    assert meas.state == "axisymmetric"
    assert meas.rim_radius_px / meas.capsule_radius_px == pytest.approx(ob.rim_radius_over_r, abs=0.05)
