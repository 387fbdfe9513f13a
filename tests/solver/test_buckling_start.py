"""The buckling start (deflate.buckled_start, deflate.mirror_buckled) on 2,562-vertex shells.

Thick auxetic shells buckle late into wide caps; on 10,242 vertices Pogorelov's start at the
buckling volume then fails (gamma 800, nu -0.5, dV/V 0.30: rim triangles fold over) and the
volume homotopy along the buckled branch is what reaches it (docs/solver.md). On 2,562 vertices the
direct start converges (14 iterations), so the homotopy is forced here by allowing the direct start
3 iterations: it must land on the same buckled branch (measured: energy 31.9464 vs 31.9385 kappa,
pressure 0.29240 vs 0.29245 P_L; the dimple's registration on the lattice differs slightly).
"""

import numpy as np
from scipy.optimize import brentq
from shellinfer.solver.deflate import DeflationSettings, buckled_start, observe, pogorelov_cap
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model
from shellinfer.solver.newton import Continuation, NewtonSolver

AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _start(model, v_t, **kw):
    solver = NewtonSolver(model)
    eq, note, cont = buckled_start(model, solver, v_t, AXIS, DeflationSettings(**kw), np.random.default_rng(0),
                                   Continuation())
    return cont, eq, note


def test_volume_homotopy_reaches_the_direct_buckled_state():
    model = build_model(Material(800, -0.5), 2562)
    v_t = model.volume0 * (1 - 0.28)
    _, direct, note = _start(model, v_t)
    assert note == "" and direct.converged and direct.stable
    cont, homo, note = _start(model, v_t, buckle_start_max_iter=3)
    assert note.startswith("volume homotopy from dV/V")
    assert homo.converged and homo.stable
    assert abs(model.volume(homo.x) / v_t - 1) < 1e-9
    assert observe(model, homo.x).state == "axisymmetric"
    e_d, e_h = model.energy(direct.x), model.energy(homo.x)
    assert abs(e_h - e_d) < 1e-3 * abs(e_d)
    assert abs(homo.lam / direct.lam - 1) < 1e-3
    assert cont.hold is not None  # the dimple is held from the buckled state on


def test_no_buckled_state_below_the_branch_gives_none():
    """Far below buckling (dV/V 0.05 at gamma 800, nu -0.5) every start relaxes back to the
    sphere: buckled_start reports failure (None) instead of returning the sphere as buckled."""
    model = build_model(Material(800, -0.5), 2562)
    cont, eq, note = _start(model, model.volume0 * (1 - 0.05), buckle_start_max_iter=3,
                            buckle_homotopy_fractions=(0.8,))
    assert eq is None and note == "" and cont.hold is None


def test_rounded_rim_keeps_the_volume_and_the_far_field():
    """The softplus rounding changes the start only near the rim: far from it the mirrored cap
    and the untouched sphere are as with the sharp mirror."""
    model = build_model(Material(800, 0.0), 2562)
    x0 = model.geometry.x0
    deficit = 0.2 * model.volume0
    sharp = pogorelov_cap(x0, AXIS, deficit)
    round_ = pogorelov_cap(x0, AXIS, deficit, rim_width=0.05)
    h = brentq(lambda h: 2 * np.pi * h**2 * (3 - h) / 3 - deficit, 0.0, 1.0)
    far = np.abs(x0 @ AXIS - (1 - h)) > 0.5
    assert np.abs(round_ - sharp)[far].max() < 2 * 0.05 * np.exp(-0.5 / 0.05) * 1.01
    assert abs(model.volume(round_) - model.volume(sharp)) < 0.05 * deficit
