"""Panels for checking the independent fold count by eye: each mesh rendered face-on under oblique
reflected light (two light azimuths) with the counted crest curve and tips drawn on the second.

Run: python benchmarks/image_corpus/eye_check.py --out DIR MESH.npz [...]   (meshes as in meshes/)
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

import geometry as G  # noqa: E402
import render as R  # noqa: E402
import truth as T  # noqa: E402

SIZE = 360


def panel(shape, count, size=SIZE):
    """Two face-on reflected renders (light from two azimuths), tips and crest on the second."""
    rad = 0.45 * size
    tiles = []
    for az in (0.6, 2.4):
        light = np.array([np.cos(az) * 0.6, np.sin(az) * 0.6, 0.8])
        light /= np.linalg.norm(light)
        place = R.Placement(size / 2, size / 2, rad, np.eye(3))
        lay = R.cast_capsule(shape, place, (size, size), 0.01, light=light, ss=1)
        img = np.full((size, size), 0.03)
        img[lay.y0: lay.y0 + lay.shade.shape[0], lay.x0: lay.x0 + lay.shade.shape[1]] += lay.shade
        tiles.append(cv2.cvtColor(np.clip(img * 220, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR))
    over = tiles[1]
    if np.isfinite(count.rho).all() and count.rim_radius > 0:
        xs = size / 2 + rad * count.rho * np.cos(count.phi)
        ys = size / 2 - rad * count.rho * np.sin(count.phi)
        pts = np.round(np.column_stack([xs, ys])).astype(np.int32)
        cv2.polylines(over, [pts], True, (0, 200, 255), 1)
        for k, t in enumerate(count.tips):
            r = np.interp(t, count.phi, count.rho, period=2 * np.pi)
            p = (int(size / 2 + rad * r * np.cos(t)), int(size / 2 - rad * r * np.sin(t)))
            cv2.circle(over, p, 4, (0, 0, 255), -1)
    return np.hstack(tiles)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("meshes", nargs="+")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for path in args.meshes:
        v, f = G.load_npz_mesh(path)
        count = T.count_folds(v, f, subdivide=T.SUBDIVIDE)
        vs, fs = G.smooth_for_render(v, f, iterations=T.SUBDIVIDE)
        shape = G.Shape(vs, fs, path, count.state, count.folds, 0.0, count.rim_radius)
        img = panel(shape, count)
        label = f"{os.path.basename(path)}: {count.state} W={count.folds} (turns {count.folds_curvature})"
        cv2.putText(img, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
        name = os.path.splitext(os.path.basename(path))[0] + ".png"
        cv2.imwrite(os.path.join(args.out, name), img)
        print(name, count.state, count.folds, count.folds_curvature, f"{count.rim_radius:.3f}",
              f"{count.modulation:.4f}")


if __name__ == "__main__":
    main()
