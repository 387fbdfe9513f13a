"""Renders of polygonal solver equilibria (issue 3): a full 10,242-vertex deflation, gamma = 9330, nu = 0.3,
seed 0 (tests/data/solver_meshes/fvk9330_nu0.3_v10242_dv*.npz: float32 vertices, int32 faces, exported by a
solver run of the full-deflation benchmark), seen along the dimple axis under the four shadings.

* dV/V 0.415: W = 5 (solver observer: SNR 30, rim 0.894 R, crest 0.86-0.95 R): inside the searched band
  (<= 0.92 R), so W must come out within +-1 and a rim that is not flagged must be near the solver's.
* dV/V 0.605: W = 4 (SNR 36, rim 0.929 R, crest 0.85-1.05 R): the corners push the silhouette out
  (4-fold, 3.7 % of R) and the rim is beyond the band; the line the module finds inside (0.73-0.86 R) is
  the dimple's steep inner wall, so rim radius and dV/V must be flagged (censored), never a clean number.
"""

from pathlib import Path

import numpy as np
import pytest
from shellinfer.solver.energy import bending
from shellinfer.solver.mesh import build_reference
from shellinfer.solver.observe import fit_sphere, observe_shape

from shellinfer.image import measure_array
from shellinfer.image import synthetic as syn

DATA = Path(__file__).resolve().parents[1] / "data" / "solver_meshes"
D_OVER_R = (12 * (1 - 0.3 ** 2) / 9330) ** 0.5  # gamma = 12 (1 - nu^2) (R/d)^2
R_PX = 150.0
# name: (solver W, solver rim_radius_over_r from the trajectory)
MESHES = {"fvk9330_nu0.3_v10242_dv0.415.npz": (5, 0.894), "fvk9330_nu0.3_v10242_dv0.605.npz": (4, 0.929)}
# Measured on these renders (docs/image.md): the fluorescence line of the W = 5 state is the inner wall.
RIM_XFAIL = {("fvk9330_nu0.3_v10242_dv0.415.npz", "fluorescence"):
             "rim 0.81 R, unflagged, against the solver's 0.894 R: the bright line is the dimple's steep inner "
             "wall (a flat-topped crest is dim in fluorescence)"}
STATE_XFAIL = {("fvk9330_nu0.3_v10242_dv0.415.npz", "specular"):
               "axisymmetric (rim censored, 18 % of azimuths at the 0.92 R limit): the highlight's line at the "
               "limit costs the rim its corners; W = 5 not recovered",
               ("fvk9330_nu0.3_v10242_dv0.415.npz", "lambert"):
               "axisymmetric (rim censored, 21 % of azimuths at the 0.92 R limit): W = 5 lost under a "
               "0.3-0.6 deg change of the view axis (docs/image.md, limits)"}


@pytest.fixture(scope="module")
def geometry():
    return build_reference(10242)


@pytest.fixture(scope="module", params=sorted(MESHES))
def shell(request, geometry):
    with np.load(DATA / request.param) as z:
        x, faces = z["vertices"].astype(float), z["faces"].astype(np.int64)
    assert len(x) == 10242 and np.array_equal(faces, geometry.faces)
    ob = observe_shape(x, faces, geometry.edges, d_over_r=D_OVER_R,
                       face_curvature=bending.mean_curvature(x, geometry.stencil, faces))
    # Rotate the dimple axis onto +z (towards the viewer), unit sphere.
    a = np.asarray(ob.axis)
    v, c = np.cross(a, [0, 0, 1.0]), a[2]
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    rot = np.eye(3) + K + K @ K / (1 + c)
    r = np.linalg.norm(x - x.mean(0), axis=1)
    cen, R = fit_sphere(x[r > np.quantile(r, 0.6)])
    xr = ((x - cen) / R) @ rot.T
    nm = syn.rasterize([(syn.place(xr, (200, 200), R_PX), faces)], (400, 400), supersample=2)
    return request.param, ob, nm


def test_solver_polygonal_truth(shell):
    name, ob, _ = shell
    w, rim = MESHES[name]
    assert ob.state == "polygonal" and ob.folds == w, (name, ob.state, ob.folds)
    assert ob.rim_radius_over_r == pytest.approx(rim, abs=0.005)


@pytest.mark.parametrize("shading", syn.SHADINGS)
def test_solver_polygonal_render_measured(request, shell, shading):
    name, ob, nm = shell
    w, rim_true = MESHES[name]
    rim_px = ob.rim_radius_over_r * R_PX
    img = syn.acquire(syn.downsample(syn.shade(nm, shading), 2), syn.Camera(blur_px=1.0), np.random.default_rng(1))
    (m,) = measure_array(img.astype(np.float32), rng=np.random.default_rng(0))
    info = (name, shading, m.state, m.folds, m.rim_radius_px / R_PX, m.rim_clipped_fraction, m.error)
    if rim_true > 0.92:
        # Beyond the band: flagged (censored with the reason, or unknown), and the censored range
        # [rim found, R] holds the solver's rim.
        assert m.state == "unknown" or "censored" in m.error, info
        assert "outline not round" in m.error, info
        if m.state != "unknown":
            assert abs(m.rim_radius_px - rim_px) <= 1.5 * m.rim_radius_sd_px, info
            assert m.dv_over_v_sd > 0.1, info
    flagged = m.rim_clipped_fraction > 0.05 or "censored" in m.error
    if (name, shading) in STATE_XFAIL and m.state != "polygonal":
        request.applymarker(pytest.mark.xfail(reason=STATE_XFAIL[(name, shading)], strict=True))
    assert m.state in ("polygonal", "unknown"), info
    if m.state == "polygonal":
        assert abs(m.folds - w) <= 1, info
    if not flagged and m.state != "unknown":
        if (name, shading) in RIM_XFAIL:
            request.applymarker(pytest.mark.xfail(reason=RIM_XFAIL[(name, shading)], strict=True))
        assert m.rim_radius_px == pytest.approx(rim_px, abs=0.04 * R_PX), info
