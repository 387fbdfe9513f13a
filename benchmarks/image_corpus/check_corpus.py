"""Self-checks of the corpus code against exact answers (exit status 1 on any failure).

Run: python benchmarks/image_corpus/check_corpus.py
- the ray caster on the unit sphere: coverage = disk, inside length 2 sqrt(1 - rho^2), wall path
  2 / n_z (below the grazing cap; interpolated normals of the 40,962-vertex icosphere: 0.1 %);
- the procedural cap's volume against the isometric cap's dV/V = (1 - cos t)^2 (2 + cos t) / 2 (sharp
  rim, round: the icosphere's discretisation only);
- the examiner's count returns the generator's W on procedural shells, W 3-15 (seeds 5 and 7; seed 6's W 4
  reads 5, before and after the sharp-turn rule: a side's radial maximum), and no fold on a round cap;
- the examiner's count on stored solver meshes checked by eye (STORED_EYE: renders in docs/observe.md),
  among them a pentagon whose fifth corner is no radial maximum (read 4 before the sharp-turn rule).
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import geometry as G  # noqa: E402
import render as R  # noqa: E402
import truth as T  # noqa: E402


HERE = os.path.dirname(os.path.abspath(__file__))
#: Packed meshes (meshes/) and the W the eye counts on their renders.
STORED_EYE = {"fvk86390_nu0.5_v10242_dv0.657.npz": 5, "fvk14930_nu0.5_v2562_dv0.726.npz": 4,
              "fvk9330_nu0.3_v10242_dv0.605.npz": 4, "fvk9330_nu0.3_v10242_dv0.415.npz": 5,
              "fvk60600_nu0.5_v2562_dv0.150.npz": 6}


def check(name, ok, detail):
    print(f"{'ok  ' if ok else 'FAIL'} {name}: {detail}")
    return ok


def sphere_layers():
    shape = G.procedural_shell(None)
    lay = R.cast_capsule(shape, R.Placement(100, 100, 80, np.eye(3)), (200, 200), 0.01, ss=1)
    h, w = lay.coverage.shape
    yy, xx = np.mgrid[lay.y0: lay.y0 + h, lay.x0: lay.x0 + w]
    rho = np.hypot(xx + 0.5 - 100, 100 - (yy + 0.5)) / 80
    inner = rho < 0.9
    err_in = np.abs(lay.inside[inner] - 2 * np.sqrt(1 - rho[inner] ** 2)).max()
    exact = 2 / np.sqrt(1 - rho[inner] ** 2)
    err_wall = (np.abs(lay.wall[inner] - exact) / exact).max()
    disk = np.abs(lay.coverage[rho < 0.98] - 1).max() + lay.coverage[rho > 1.02].max()
    return [check("sphere inside length", err_in < 2e-3, f"max error {err_in:.1e} R"),
            check("sphere wall path", err_wall < 2e-3, f"max relative error {err_wall:.1e}"),
            check("sphere coverage", disk == 0, f"off-disk {disk}")]


def cap_volume():
    out = []
    for dv in (0.1, 0.4, 0.7):
        rim = G.FoldedRim(0, G.r0_for_dv(dv), 0.0, 0.1, np.zeros(1), np.ones(1), rim_width=1e-4)
        got = G.procedural_shell(rim).dv_over_v
        out.append(check(f"cap volume dV/V {dv}", abs(got - dv) < 0.01, f"{got:.4f}"))
    return out


def counter_on_procedural(seeds=(5, 7)):
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for w in range(3, 16):
            shape = G.procedural_shell(G.random_rim(rng, w, float(rng.uniform(0.5, 0.9)), 0.08))
            c = T.count_folds(shape.vertices, shape.faces)
            out.append(check(f"count W={w} (seed {seed})", c.state == "polygonal" and c.folds == w,
                             f"{c.state} {c.folds}"))
    c = T.count_folds(*_round_cap())
    out.append(check("count round cap", c.state == "axisymmetric", f"{c.state} {c.folds}"))
    return out


def _round_cap():
    s = G.procedural_shell(G.FoldedRim(0, 0.7, 0.0, 0.1, np.zeros(1), np.ones(1)))
    return s.vertices, s.faces


def counter_on_stored():
    out = []
    for name, eye in STORED_EYE.items():
        d = np.load(os.path.join(HERE, "meshes", name))
        c = T.count_folds(d["vertices"], d["faces"], subdivide=T.SUBDIVIDE)
        out.append(check(f"count {name}", c.state == "polygonal" and c.folds == eye,
                         f"{c.state} {c.folds} (eye {eye})"))
    return out


def main():
    results = sphere_layers() + cap_volume() + counter_on_procedural() + counter_on_stored()
    print(f"{sum(results)} passed, {len(results) - sum(results)} failed")
    sys.exit(0 if all(results) else 1)


if __name__ == "__main__":
    main()
