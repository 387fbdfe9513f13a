"""Seconds per 2-megapixel single-capsule image (target <= 0.3 s on one core).

Run: python benchmarks/bench_image.py [--repeats N]. Renders one seeded 1632 x 1224 (2.0 MP) bright-field
image of a polygonal capsule, writes it as PNG, then times shellinfer.image.measure_image on it (file
reading and decoding included) with OpenCV and BLAS limited to one thread. Reports wall and CPU seconds
(process time: on a shared, loaded machine the wall time mostly measures the other jobs); pin it to one
core with `taskset -c N` and record the load average beside the figures.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


def main():
    import cv2
    import numpy as np

    from shellinfer.image import measure_image
    from shellinfer.image.synthetic import Camera, CapsuleShape, render_field

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(42)
    shp = CapsuleShape(0.85, folds=9, amplitude=0.07, corner_sharpness=2.0, fold_depth=0.04, orientation=0.4)
    img, truth = render_field([(shp, (850.0, 600.0), 420.0)], (1224, 1632), shading="brightfield",
                              camera=Camera(blur_px=1.5), rng=rng)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.png")
        cv2.imwrite(path, img)
        measure_image(path)  # warm-up: imports
        times, cpu = [], []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            ms = measure_image(path)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    m = ms[0]
    print(f"image 1632 x 1224 ({img.size / 1e6:.2f} MP), capsule R = {truth[0].radius_px:.0f} px, W = {truth[0].folds}")
    print(f"measured: R = {m.capsule_radius_px:.1f} px, rim = {m.rim_radius_px:.1f} px (true {truth[0].rim_radius_px:.1f}), "
          f"W = {m.folds}, state = {m.state}")
    print(f"seconds per image (1 thread): median {np.median(times):.3f}, min {min(times):.3f}, max {max(times):.3f}; "
          f"CPU median {np.median(cpu):.3f}, min {min(cpu):.3f}; load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
