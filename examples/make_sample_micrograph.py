"""Render the bundled sample micrograph examples/data/capsule_polygonal.png (reproducibly).

What it shows: how the synthetic micrographs used by the examples are made. A procedural deflated
capsule (shellinfer.image.synthetic) with one polygonal depression of W = 9 s-cones, rim half-angle
theta = 1.00 rad (an inverted spherical cap: DeltaV/V = (1 - cos theta)^2 (2 + cos theta) / 2 = 0.27),
capsule radius 150 px, seen face-on under Lambertian shading, with camera noise (seed 2012).
At 0.25 um per pixel the capsule radius is 37.5 um. No real micrograph is shipped (none with a known
W is publicly available); this image is synthetic and says so in its name and here.

Run:  python examples/make_sample_micrograph.py [OUT.png]
"""

import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_OUT = os.path.join(HERE, "data", "capsule_polygonal.png")
RIM_ANGLE = 1.00
FOLDS = 9
SEED = 2012


def dv_over_v(theta):
    """Inverted spherical cap: DeltaV/V = (1 - cos theta)^2 (2 + cos theta) / 2 (geometry: twice the
    volume of a cap of half-angle theta, over 4/3 pi R^3)."""
    c = math.cos(theta)
    return (1 - c) ** 2 * (2 + c) / 2


def render(out_png=DEFAULT_OUT):
    import cv2

    from shellinfer.image.synthetic import CapsuleShape, render_field

    shape = CapsuleShape(rim_angle=RIM_ANGLE, folds=FOLDS, amplitude=0.06, fold_depth=0.05, rim_width=0.02)
    img, truths = render_field([(shape, (200.0, 200.0), 150.0)], (400, 400), rng=np.random.default_rng(SEED), supersample=2)
    os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
    tmp = out_png + ".tmp.png"
    if not cv2.imwrite(tmp, img):
        raise OSError(f"could not write {out_png}")
    os.replace(tmp, out_png)
    return out_png, truths[0]


if __name__ == "__main__":
    path, truth = render(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT)
    print(f"wrote {path} ({os.path.getsize(path) / 1024:.0f} kB): W = {truth.folds}, state {truth.state}, "
          f"dV/V = {dv_over_v(RIM_ANGLE):.3f}, radius {truth.radius_px:g} px")
