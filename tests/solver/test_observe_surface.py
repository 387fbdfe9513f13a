"""Observing shells given as arbitrary triangle meshes (observe.observe_surface, `shellinfer observe`):
the solver's own exported states, and procedural polygonal depressions on a triangulation that is
not an icosphere, in other units and frames, written as STL (duplicated vertices) or PLY."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh
from scipy.spatial import ConvexHull

from shellinfer.solver.mesh import build_reference
from shellinfer.solver.observe import observe_surface

DATA = Path(__file__).resolve().parents[1] / "data" / "solver_meshes"
D_OVER_R = (12 * (1 - 0.3**2) / 9330) ** 0.5
# Stored states of the full-deflation benchmark run (gamma 9330, nu 0.3, 10,242 vertices): the
# solver's observer read W 5 and 4 there (tests/image/test_solver_polygonal.py).
STATES = {"fvk9330_nu0.3_v10242_dv0.415.npz": (0.415, 5), "fvk9330_nu0.3_v10242_dv0.605.npz": (0.605, 4)}


# The 2,562-vertex deflation at fvk 6.06e4, nu 0.5 (seed 0, Koiter bending; vertices only, faces of
# build_reference(2562)), read axisymmetric or W 3-4 over dV/V 0.25-0.6 by the observer before
# rim_corners (issue 21, class 5). W by eye on renders along the dimple axis (docs/observe.md).
D_OVER_R_60600 = (12 * (1 - 0.5**2) / 60600) ** 0.5
EYE_60600 = {"fvk60600_nu0.5_v2562_dv0.150.npz": (0.150, 6), "fvk60600_nu0.5_v2562_dv0.290.npz": (0.290, 7)}


# The solver benchmark's deflation (gamma 9330, nu 0.3, 10,242 vertices, seed 0, Koiter bending) around
# its second buckling (vertices only, faces of build_reference(10242)): by eye (renders along the axis,
# docs/observe.md) round at dV/V 0.235 and 0.255 (the rim's modes m = 2, 3, 5 at 0.4-1.1 %), a clear
# pentagon at 0.295. Until the visible-corner criterion (rim_corners.VISIBLE_FRACTION) the observer read
# 0.235 and 0.255 polygonal W = 3 (three corners 2-4 % high, 7 noise sd): the second buckling at 0.235.
SECOND_BUCKLING = {"fvk9330_nu0.3_v10242_dv0.235.npz": (0.235, 0), "fvk9330_nu0.3_v10242_dv0.255.npz": (0.255, 0),
                   "fvk9330_nu0.3_v10242_dv0.295.npz": (0.295, 5)}


@pytest.mark.parametrize("name", sorted(SECOND_BUCKLING))
def test_second_buckling_of_the_benchmark_as_the_eye_sees_it(name):
    """Round states read axisymmetric (sure of it: p_polygonal < 0.1), the pentagon W = 5, with and
    without the rest mesh."""
    dv, eye = SECOND_BUCKLING[name]
    x = np.load(DATA / name)["vertices"].astype(float)
    rest = build_reference(len(x))
    for ob in (observe_surface(x, rest.faces, d_over_r=D_OVER_R, x_rest=rest.x0),
               observe_surface(x, rest.faces, d_over_r=D_OVER_R)):
        if eye:
            assert (ob.state, ob.folds) == ("polygonal", eye) and ob.folds_sd < 0.5 and ob.p_polygonal > 0.9, ob
        else:
            assert ob.state == "axisymmetric" and ob.folds == 0 and ob.p_polygonal < 0.1, ob
        assert ob.dv_over_v == pytest.approx(dv, abs=0.02)


# The same run continued to dV/V 0.8 grows a second, smaller dimple opposite the first from 0.568 (six
# views, docs/observe.md); the main one is a hexagon by eye, seen along its own rim plane's normal.
MULTI_60600 = {"fvk60600_nu0.5_v2562_dv0.608.npz": (0.608, 6)}


@pytest.mark.parametrize("name", sorted(MULTI_60600))
def test_several_dimples_report_the_main_dimples_fold_count(name):
    """State multi, two dimples, and the main dimple's W as the eye counts it (before: W 0 on every
    multi state, and the axis taken from the main dimple's centroid, which a deep dimple puts on the
    far side of the centre: the render along it showed the shell's side)."""
    dv, eye = MULTI_60600[name]
    x = np.load(DATA / name)["vertices"].astype(float)
    rest = build_reference(len(x))
    for ob in (observe_surface(x, rest.faces, d_over_r=D_OVER_R_60600, x_rest=rest.x0),
               observe_surface(x, rest.faces, d_over_r=D_OVER_R_60600)):
        assert (ob.state, ob.n_dimples, ob.folds) == ("multi", 2, eye), ob
        assert ob.folds_sd < 0.75 and ob.p_polygonal > 0.9, ob
        assert ob.dv_over_v == pytest.approx(dv, abs=0.02)


def _random_rotation(rng):
    q = rng.standard_normal(4)
    a, b, c, d = q / np.linalg.norm(q)
    return np.array([[a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
                     [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
                     [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d]])


@pytest.mark.parametrize("name", sorted(EYE_60600))
def test_fvk60600_states_agree_with_the_eye(name):
    """Within one fold of the eye count, polygonal, with and without the rest mesh."""
    dv, eye = EYE_60600[name]
    x = np.load(DATA / name)["vertices"].astype(float)
    rest = build_reference(len(x))
    for ob in (observe_surface(x, rest.faces, d_over_r=D_OVER_R_60600, x_rest=rest.x0),
               observe_surface(x, rest.faces, d_over_r=D_OVER_R_60600)):
        assert ob.state == "polygonal" and abs(ob.folds - eye) <= 1, ob
        assert ob.dv_over_v == pytest.approx(dv, abs=0.02)


@pytest.mark.parametrize("name", sorted(EYE_60600))
def test_fvk60600_state_from_another_program(name):
    """The same state as another program would write it: turned at random, moved, in micrometres,
    vertices renumbered, no rest mesh: the same reading as the solver's own frame."""
    rng = np.random.default_rng(7)
    x = np.load(DATA / name)["vertices"].astype(float)
    faces = build_reference(len(x)).faces
    own = observe_surface(x, faces, d_over_r=D_OVER_R_60600)
    perm = rng.permutation(len(x))
    inv = np.argsort(perm)
    y = 42.0 * x[perm] @ _random_rotation(rng).T + np.array([310.0, -55.0, 12.5])
    ob = observe_surface(y, inv[faces])
    assert (ob.state, ob.folds) == (own.state, own.folds)
    assert ob.reference_radius_input == pytest.approx(42.0 * own.reference_radius_input, rel=0.01)


def _fibonacci_sphere(n):
    """A sphere triangulated as the convex hull of a Fibonacci point set: irregular valences, no
    icosahedral symmetry (another program's mesh), outward faces."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    x = np.column_stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z])
    f = ConvexHull(x).simplices
    flip = np.einsum("ij,ij->i", x[f[:, 0]], np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])) < 0
    f[flip] = f[flip][:, ::-1]
    return x, f


def _mirrored(x0, axis, theta0, W=0, amp=0.0, spin=0.4):
    """Cap beyond the (W-lobed) opening angle theta0 mirrored through its plane (Pogorelov)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.arctan2(x0 @ e2, x0 @ e1)
    zc = np.cos(theta0 * (1 + amp * np.cos(W * (phi - spin))))
    over = np.clip(x0 @ axis - zc, 0, None)
    return x0 - 2 * over[:, None] * axis[None, :]


@pytest.mark.parametrize("name", sorted(STATES))
def test_solver_states_read_as_the_solver_read_them(name):
    dv, W = STATES[name]
    d = np.load(DATA / name)
    x, faces = d["vertices"].astype(float), d["faces"].astype(np.int64)
    ob = observe_surface(x, faces, d_over_r=D_OVER_R)
    assert (ob.state, ob.folds) == ("polygonal", W)
    assert ob.dv_source == "outer sphere" and ob.dv_over_v == pytest.approx(dv, abs=0.02)
    assert ob.folded_edges == 0 and 20 < ob.hinge_angle_max_deg < 90
    # With the rest mesh: V0 exactly, the depression found materially; the same reading.
    rest = build_reference(10242)
    assert (rest.faces == faces).all()
    ob_rest = observe_surface(x, faces, d_over_r=D_OVER_R, x_rest=rest.x0)
    assert (ob_rest.state, ob_rest.folds) == ("polygonal", W)
    assert ob_rest.dv_source == "rest mesh" and ob_rest.dv_over_v == pytest.approx(dv, abs=2e-3)


@pytest.mark.parametrize("W", [4, 7, 10])
def test_polygonal_depression_on_another_triangulation_in_micrometres(W):
    x0, f = _fibonacci_sphere(9000)
    theta0 = 1.0
    x = _mirrored(x0, [0.3, 0.8, -0.5], theta0, W=W, amp=0.08)
    radius_um, shift = 37.5, np.array([120.0, -40.0, 7.0])
    ob = observe_surface(radius_um * x + shift, f)
    assert (ob.state, ob.folds) == ("polygonal", W)
    assert ob.reference_radius_input == pytest.approx(radius_um, rel=0.01)
    assert ob.rim_angle_rad == pytest.approx(theta0, abs=0.08)
    # Pogorelov's mirrored cap of height h = 1 - cos(theta0) removes 2 pi h^2 (3 - h) / 3 (lobes: ~)
    h = 1 - np.cos(theta0)
    assert ob.dv_over_v == pytest.approx(h**2 * (3 - h) / 2, rel=0.06)
    # Given the radius, the same reading.
    ob_r = observe_surface(radius_um * x + shift, f, radius=radius_um)
    assert (ob_r.state, ob_r.folds) == ("polygonal", W) and ob_r.dv_source == "radius"


def test_sphere_and_axisymmetric_cap_on_another_triangulation():
    x0, f = _fibonacci_sphere(6000)
    assert observe_surface(0.98 * x0, f).state == "spherical"
    ob = observe_surface(_mirrored(x0, [0, 0, 1], 0.7), f)
    assert ob.state == "axisymmetric" and ob.folds == 0 and ob.rim_angle_rad == pytest.approx(0.7, abs=0.06)


def test_inward_faces_and_a_mismatched_rest_mesh_are_refused():
    x0, f = _fibonacci_sphere(2000)
    with pytest.raises(ValueError, match="positive volume"):
        observe_surface(x0, f[:, ::-1])
    with pytest.raises(ValueError, match="rest mesh has"):
        observe_surface(x0, f, x_rest=x0[:-1])
    with pytest.raises(ValueError, match="closed, consistently oriented"):
        observe_surface(x0, f[1:])


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "shellinfer.cli", *map(str, args)], capture_output=True, text=True)


def test_cli_reads_stl_and_ply_and_reports_bad_meshes(tmp_path):
    x0, f = _fibonacci_sphere(8000)
    x = 12.0 * _mirrored(x0, [1, 0, 0], 1.0, W=6, amp=0.08)
    mesh = trimesh.Trimesh(vertices=x, faces=f, process=False)
    mesh.export(tmp_path / "w6.stl")  # STL: every face with its own three vertices
    mesh.export(tmp_path / "w6.ply")
    trimesh.Trimesh(vertices=x, faces=f[5:], process=False).export(tmp_path / "open.ply")
    (tmp_path / "junk.ply").write_text("not a mesh\n")
    trimesh.Trimesh(vertices=np.where(np.arange(len(x))[:, None] == 3, np.nan, x), faces=f,
                    process=False).export(tmp_path / "nan.ply")
    out = tmp_path / "shapes.csv"
    r = _cli("observe", tmp_path / "w6.stl", tmp_path / "w6.ply", tmp_path / "open.ply", tmp_path / "junk.ply",
             tmp_path / "nan.ply", "--out", out)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert f"{tmp_path / 'open.ply'}: not a closed surface" in r.stderr
    df = pd.read_csv(out)
    assert "nan.ply: vertex coordinates are not all finite" in r.stderr
    assert list(df["status"]) == ["ok", "ok", "error", "error", "error"]
    ok = df[df.status == "ok"]
    assert (ok["state"] == "polygonal").all() and (ok["folds"] == 6).all()
    assert (ok["vertices"] == 8000).all()  # the STL's duplicated vertices merged
    assert np.allclose(ok["rim_radius_input"], 12.0 * ok["rim_radius_over_r"])
    bad = _cli("observe", tmp_path / "w6.ply", "--radius", "-3", "--out", out)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--radius" in bad.stderr
