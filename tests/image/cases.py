"""Seeded synthetic test cases (shared by the tests and benchmarks/bench_image.py)."""

from __future__ import annotations

import numpy as np

from shellinfer.image.synthetic import SHADINGS, Camera, CapsuleShape, render_field


def random_shape(rng: np.random.Generator, state: str) -> CapsuleShape:
    if state == "spherical":
        return CapsuleShape()
    theta = float(rng.uniform(0.45, 1.05))
    if state == "axisymmetric":
        return CapsuleShape(theta, rim_width=float(rng.uniform(0.006, 0.02)))
    w = int(rng.integers(3, 15))
    return CapsuleShape(theta, folds=w, amplitude=float(rng.uniform(0.04, 0.12)),
                        corner_sharpness=float(rng.uniform(1.0, 3.0)), fold_depth=float(rng.uniform(0.0, 0.06)),
                        fold_width=float(rng.uniform(0.015, 0.04)), rim_width=float(rng.uniform(0.006, 0.02)),
                        orientation=float(rng.uniform(0, 2 * np.pi)))


def random_camera(rng: np.random.Generator, bits: int = 8) -> Camera:
    return Camera(blur_px=float(rng.uniform(0.6, 2.0)), vignetting=float(rng.uniform(0, 0.4)),
                  gradient=float(rng.uniform(0, 0.4)), gradient_angle=float(rng.uniform(0, 2 * np.pi)),
                  photons=float(rng.uniform(300, 5000)), read_noise=float(rng.uniform(0.002, 0.02)),
                  gain=float(rng.uniform(0.5, 0.9)), offset=float(rng.uniform(0.0, 0.1)), bits=bits,
                  invert=bool(rng.random() < 0.2))


def random_light(rng):
    tilt = rng.uniform(0, 0.3)
    az = rng.uniform(0, 2 * np.pi)
    return (np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt))


def single_case(seed: int, state: str, *, shading: str | None = None, size=(360, 400), bits: int = 8):
    """One capsule, random radius/position (kept inside the field), shading and camera."""
    rng = np.random.default_rng(seed)
    shp = random_shape(rng, state)
    shading = shading or SHADINGS[int(rng.integers(len(SHADINGS)))]
    H, W = size
    # Capsules under ~40 % of the field: the background fit needs the rest (see docs/image.md).
    r = float(rng.uniform(0.22, 0.36) * min(H, W))
    x = float(rng.uniform(r + 4, W - r - 4))
    y = float(rng.uniform(r + 4, H - r - 4))
    kw = {"light": random_light(rng)} if shading in ("lambert", "specular") else {}
    img, truth = render_field([(shp, (x, y), r)], size, shading=shading, camera=random_camera(rng, bits),
                              rng=rng, shade_kw=kw)
    return img, truth[0], shading
