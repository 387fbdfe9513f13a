"""Analyse the bundled micrograph: image -> fold count, dV/V, radius -> thickness, with a report.

What it shows: the whole pipeline, `shellinfer analyse`, on examples/data/capsule_polygonal.png (a
synthetic micrograph of a capsule with W = 9 s-cones, made by examples/make_sample_micrograph.py;
0.25 um per pixel, so R ~ 37.5 um). It writes OUT/summary.json, OUT/report.html (open it in a
browser), OUT/overlay.png and OUT/chain.npz. Equivalent command line:

    shellinfer analyse examples/data/capsule_polygonal.png --pixel-size-um 0.25 --out analyse-out

Needs shellinfer.image.measure_image (the image module).

Run:  python examples/analyse_micrograph.py [OUT_DIR]
"""

import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
IMAGE = os.path.join(HERE, "data", "capsule_polygonal.png")
PIXEL_SIZE_UM = 0.25


def main(out_dir="analyse-out", seed=0, extra_args=()):
    from shellinfer.cli import main as cli

    rc = cli(["analyse", IMAGE, "--pixel-size-um", str(PIXEL_SIZE_UM), "--seed", str(seed), "--out", out_dir, *extra_args])
    if rc != 0:
        raise SystemExit(rc)
    with open(os.path.join(out_dir, "summary.json")) as f:
        return json.load(f)


if __name__ == "__main__":
    doc = main(sys.argv[1] if len(sys.argv) > 1 else "analyse-out")
    m = doc["measurement"]
    print(f"measured: W = {m.get('folds')}, state {m.get('state')}, dV/V = {m.get('dv_over_v')}, R = {m.get('capsule_radius_um')} um")
