"""The small committed cases of issue 21's failure classes: tests/data/image_cases/*.png + truth.json.

Run: python benchmarks/image_corpus/make_cases.py [--out tests/data/image_cases]
One or two seeded single-capsule images per class (large capsule, dark-field reflected light, deep rim
0.93-0.99 R, six- and seven-fold rims, dimple tilted 30 deg, solver mesh state), 8-bit PNG, rendered by
this folder's ray caster (render.py) from procedural shells (geometry.py) or a packed solver mesh.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import geometry as G  # noqa: E402
import make_corpus as MC  # noqa: E402
import render as R  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_OUT = os.path.join(os.path.dirname(os.path.dirname(HERE)), "tests", "data", "image_cases")
SOLVER_CASE = "fvk60600_nu0.5_v2562_dv0.170.npz"


def imaging(mode, rng, **kw):
    base = dict(background={"reflected": 0.04, "brightfield": 0.8, "fluorescence": 0.03}[mode],
                gain={"reflected": 0.9, "brightfield": 0.05, "fluorescence": 0.1}[mode],
                inside=0.25 if mode == "brightfield" else 0.0, halo_sigma_px=0.0,
                defocus_px=1.5 if mode == "fluorescence" else 0.0, blur_px=1.0, vignetting=0.1, ramp=0.05,
                photons=2000.0, read_noise=0.006, bits=8, jpeg_quality=0)
    base.update(kw)
    return R.Imaging(mode, **base)


def cases(rng):
    """(name, failure class, shape, frame (h, w), radius px, tilt deg, imaging, light)"""
    poly = lambda w, dv, a=0.08: G.procedural_shell(G.random_rim(rng, w, G.r0_for_dv(dv), a))  # noqa: E731
    light = lambda el, az: np.array([np.sin(np.radians(el)) * np.cos(np.radians(az)),  # noqa: E731
                                     np.sin(np.radians(el)) * np.sin(np.radians(az)), np.cos(np.radians(el))])
    solver = MC.solver_shape(os.path.join(MC.MESH_DIR, SOLVER_CASE))
    return [
        ("large_brightfield_w5", "large capsule", poly(5, 0.3), (400, 400), 160, 0, imaging("brightfield", rng), None),
        ("large_reflected_w8", "large capsule", poly(8, 0.2), (400, 400), 165, 0, imaging("reflected", rng),
         light(40, 120)),
        ("darkfield_reflected_w5", "dark-field reflected light", poly(5, 0.25), (320, 320), 110, 0,
         imaging("reflected", rng), light(55, 30)),
        ("darkfield_reflected_axisym", "dark-field reflected light",
         G.procedural_shell(G.random_rim(rng, 0, G.r0_for_dv(0.2), 0.0)), (320, 320), 110, 0,
         imaging("reflected", rng), light(35, 250)),
        ("deep_w6_rim095", "deep rim 0.93-0.99 R", poly(6, 0.62, 0.06), (320, 320), 120, 0,
         imaging("reflected", rng), light(45, 300)),
        ("deep_w4_rim098_reflected", "deep rim 0.93-0.99 R", poly(4, 0.74, 0.05), (320, 320), 120, 0,
         imaging("reflected", rng), light(25, 80)),
        ("sixfold_reflected", "six-fold rim", poly(6, 0.3), (320, 320), 120, 0, imaging("reflected", rng),
         light(60, 340)),
        ("sevenfold_reflected", "seven-fold rim", poly(7, 0.3), (320, 320), 120, 0, imaging("reflected", rng),
         light(50, 200)),
        ("tilted30_w5_reflected", "tilted 30 deg", poly(5, 0.3), (320, 320), 120, 30, imaging("reflected", rng),
         light(40, 60)),
        ("solver_mesh_w6", "mesh state", solver, (320, 320), 120, 0, imaging("reflected", rng), light(45, 150)),
    ]


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=DEFAULT_OUT)
    ap.add_argument("--seed", type=int, default=21)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    record = {"generator": "benchmarks/image_corpus/make_cases.py", "seed": args.seed,
              "versions": MC.versions(), "cases": []}
    for name, klass, shape, frame, rad, tilt, img, light in cases(rng):
        cx, cy = frame[1] / 2 + rng.uniform(-5, 5), frame[0] / 2 + rng.uniform(-5, 5)
        az = float(rng.uniform(0, 360))
        place = R.Placement(cx, cy, rad, G.rotation(np.radians(tilt), np.radians(az), float(rng.uniform(0, 6.28))))
        lay = R.cast_capsule(shape, place, frame, 0.015, light=light, ss=2)
        image = R.finish(R.compose(frame, [lay], img, rng), img, rng)
        path = R.write(os.path.join(args.out, name), image)
        record["cases"].append({
            "file": os.path.basename(path), "failure_class": klass, "mode": img.mode,
            "background": "bright" if img.mode == "brightfield" else "dark",
            "capsules": [{"cx": round(cx, 2), "cy": round(cy, 2), "radius_px": rad, "state": shape.state,
                          "W": shape.folds, "dv_over_v": round(shape.dv_over_v, 4), "tilt_deg": tilt,
                          "tilt_azimuth_deg": round(az, 1), "rim_radius": round(shape.rim_radius, 4),
                          "rim_radius_px": round(shape.rim_radius * rad, 2), "source": shape.source}],
        })
        print(name, shape.state, shape.folds, f"rim {shape.rim_radius:.3f} R", f"dV/V {shape.dv_over_v:.3f}")
    with open(os.path.join(args.out, "truth.json"), "w") as fh:
        json.dump(record, fh, indent=1)


if __name__ == "__main__":
    main()
