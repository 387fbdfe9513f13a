"""Generate one part of the independent validation corpus (images + truth.csv).

Run: python benchmarks/image_corpus/make_corpus.py --part dev --out DIR [--images N]
     python benchmarks/image_corpus/make_corpus.py --part heldout --out DIR   (DIR outside the repository
     or git-ignored: the held-out part is never committed nor shown to the detector's authors)

Each image is drawn from its own seed (the part's base seed + index), so a run can be stopped and
resumed: images already written (with their truth file) are kept. Writes DIR/images/*.png|jpg,
DIR/truth/<image>.json, DIR/truth.csv (one row per capsule) and DIR/part.json (settings and versions).
Requires trimesh's ray casting: `embreex` (fast) or `rtree` (pure-numpy intersector).
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import subprocess
import sys
from dataclasses import asdict, dataclass

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import geometry as G  # noqa: E402
import render as R  # noqa: E402
import truth as T  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
MESH_DIR = os.path.join(HERE, "meshes")
FRAMES = ((512, 512), (768, 1024), (1024, 1024), (1224, 1632))
R_MIN, R_MAX = 40, 400
LARGE_FILL = (0.30, 0.42)  # radius / frame width of the single large capsules
SOLVER_FRACTION = 0.3
SUPERSAMPLE_BELOW_PX = 90  # 2 x 2 rays per pixel for capsules smaller than this
TRUTH_COLUMNS = ("image", "capsule", "cx", "cy", "radius_px", "state", "W", "dv_over_v", "tilt_deg",
                 "tilt_azimuth_deg", "rim_radius", "rim_radius_px", "mode", "background", "source",
                 "amplitude", "fill", "frame_w", "frame_h", "bits", "jpeg", "seed")


@dataclass(frozen=True)
class PartSpec:
    """The parameter ranges of one part of the corpus."""

    name: str
    base_seed: int
    images: int
    modes: tuple
    folds: tuple  # W values of the procedural polygonal shells
    tilt_bins: tuple  # (probability, lo_deg, hi_deg)
    bright_reflected: float  # fraction of reflected-light images on a bright background
    large_fraction: float  # fraction of images with one large capsule


PARTS = {
    "dev": PartSpec("dev", 1000, 160, ("reflected", "brightfield", "fluorescence"),
                    (3, 4, 5, 6, 7, 8, 10, 12), ((0.45, 0, 0), (0.55, 5, 30)), 0.0, 0.2),
    "heldout": PartSpec("heldout", 7_340_000, 200, ("reflected", "brightfield", "fluorescence", "phase"),
                        tuple(range(3, 16)), ((0.3, 0, 0), (0.3, 5, 30), (0.4, 30, 45)), 0.3, 0.2),
}


def usable_meshes(mesh_dir=MESH_DIR):
    """Packed meshes with a count (not `uncounted`) that the eye check did not overrule
    (meshes/eye_check.csv, verdict `disagree`)."""
    rejected = set()
    sheet = os.path.join(mesh_dir, "eye_check.csv")
    if os.path.exists(sheet):
        with open(sheet) as fh:
            rejected = {r["mesh"] for r in csv.DictReader(fh) if r["verdict"] == "disagree"}
    return [m for m in sorted(glob.glob(os.path.join(mesh_dir, "*.npz")))
            if str(np.load(m)["truth_state"]) != "uncounted" and os.path.basename(m) not in rejected]


def draw_tilt(spec, rng):
    p = np.array([b[0] for b in spec.tilt_bins])
    lo, hi = spec.tilt_bins[rng.choice(len(p), p=p / p.sum())][1:]
    return float(rng.uniform(lo, hi))


def draw_procedural(spec, rng):
    """A procedural shell: 70 % polygonal (W from the part's set), 15 % axisymmetric, 15 % spherical."""
    u = rng.random()
    if u < 0.15:
        return G.procedural_shell(None, source="procedural")
    dv = float(rng.uniform(0.02, 0.8))
    r0 = min(G.r0_for_dv(dv), G.RIM_RHO_MAX)
    if u < 0.30:
        return G.procedural_shell(G.random_rim(rng, 0, r0, 0.0))
    w = int(rng.choice(spec.folds))
    return G.procedural_shell(G.random_rim(rng, w, r0, float(rng.uniform(0.04, 0.14))))


_MESH_CACHE = {}


def solver_shape(path):
    """A packed solver mesh, smoothed for rendering, with the examiner's count (stored by pack_meshes)
    as truth (cached)."""
    if path not in _MESH_CACHE:
        d = np.load(path)
        v, f = G.smooth_for_render(d["vertices"], d["faces"], iterations=T.SUBDIVIDE)
        _MESH_CACHE[path] = G.Shape(v.astype(np.float32), f.astype(np.int32), os.path.basename(path),
                                    str(d["truth_state"]), int(d["truth_folds"]), float(d["dv_over_v"]),
                                    float(d["truth_rim_radius"]), {"modulation": float(d["truth_modulation"])})
    return _MESH_CACHE[path]


def draw_imaging(spec, rng):
    mode = str(rng.choice(spec.modes))
    bits = 16 if rng.random() < 0.3 else 8
    jpeg = int(rng.integers(70, 96)) if bits == 8 and rng.random() < 0.25 else 0
    bright = mode == "reflected" and rng.random() < spec.bright_reflected
    common = dict(blur_px=float(rng.uniform(0.3, 2.0)), vignetting=float(rng.uniform(0, 0.35)),
                  ramp=float(rng.uniform(0, 0.3)), photons=float(10 ** rng.uniform(2.3, 3.7)),
                  read_noise=float(rng.uniform(0.002, 0.02)), bits=bits, jpeg_quality=jpeg, invert=bright)
    if mode == "reflected":
        return R.Imaging(mode, 0.75 if bright else float(rng.uniform(0.01, 0.08)), float(rng.uniform(0.6, 1.0)),
                         0.0, 0.0, 0.0, **common)
    if mode == "brightfield":
        return R.Imaging(mode, float(rng.uniform(0.6, 0.9)), float(rng.uniform(0.015, 0.08)),
                         float(rng.uniform(0.05, 0.4)), 0.0, 0.0, **common)
    if mode == "fluorescence":
        return R.Imaging(mode, float(rng.uniform(0.01, 0.06)), float(rng.uniform(0.05, 0.15)), 0.0, 0.0,
                         float(rng.uniform(0.0, 4.0)), **common)
    return R.Imaging(mode, float(rng.uniform(0.5, 0.8)), float(rng.uniform(0.02, 0.06)),
                     float(rng.uniform(0.0, 0.3)), float(rng.uniform(3.0, 12.0)), 0.0, **common)


def place_capsules(frame_hw, large, rng, max_tries=200):
    """Non-overlapping circles (cx, cy, r) inside the frame: one large one, or 1-4 of radius 40-400 px."""
    h, w = frame_hw
    if large:
        r = float(rng.uniform(*LARGE_FILL) * w)
        r = min(r, 0.48 * h, R_MAX)
        return [(float(rng.uniform(r + 2, w - r - 2)), float(rng.uniform(r + 2, h - r - 2)), r)]
    n = int(rng.integers(1, 5))
    out = []
    for _ in range(max_tries):
        if len(out) == n:
            break
        r = float(np.exp(rng.uniform(np.log(R_MIN), np.log(min(R_MAX, 0.3 * min(h, w))))))
        cx, cy = rng.uniform(r + 3, w - r - 3), rng.uniform(r + 3, h - r - 3)
        if all(np.hypot(cx - a, cy - b) > r + c + 6 for a, b, c in out):
            out.append((float(cx), float(cy), r))
    return out


def light_direction(rng):
    """Towards the light: azimuth uniform, 15-75 deg from the line of sight."""
    el, az = np.radians(rng.uniform(15, 75)), rng.uniform(0, 2 * np.pi)
    return np.array([np.sin(el) * np.cos(az), np.sin(el) * np.sin(az), np.cos(el)])


def make_image(spec, index, meshes, out_dir):
    """Render image `index` of the part; returns its truth rows."""
    seed = spec.base_seed + index
    rng = np.random.default_rng(seed)
    frame = FRAMES[int(rng.integers(len(FRAMES)))]
    img = draw_imaging(spec, rng)
    light = light_direction(rng) if img.mode == "reflected" else None
    large = rng.random() < spec.large_fraction
    wall_t = float(rng.uniform(0.005, 0.03))
    rows, layers = [], []
    name = f"{spec.name}_{index:04d}"
    for k, (cx, cy, rad) in enumerate(place_capsules(frame, large, rng)):
        use_mesh = meshes and rng.random() < SOLVER_FRACTION
        shape = solver_shape(meshes[int(rng.integers(len(meshes)))]) if use_mesh else draw_procedural(spec, rng)
        tilt, az, spin = draw_tilt(spec, rng), float(rng.uniform(0, 360)), float(rng.uniform(0, 2 * np.pi))
        place = R.Placement(cx, cy, rad, G.rotation(np.radians(tilt), np.radians(az), spin))
        layers.append(R.cast_capsule(shape, place, frame, wall_t, light=light, ss=2 if rad < SUPERSAMPLE_BELOW_PX else 1))
        rows.append(dict(image="", capsule=k, cx=round(cx, 2), cy=round(cy, 2), radius_px=round(rad, 2),
                         state=shape.state, W=shape.folds, dv_over_v=round(shape.dv_over_v, 4),
                         tilt_deg=round(tilt, 2), tilt_azimuth_deg=round(az, 1),
                         rim_radius=round(shape.rim_radius, 4), rim_radius_px=round(shape.rim_radius * rad, 2),
                         mode=img.mode, background="bright" if img.invert or img.mode in ("brightfield", "phase")
                         else "dark", source=shape.source, amplitude=shape.notes.get("amplitude", ""),
                         fill=round(2 * rad / min(frame), 3), frame_w=frame[1], frame_h=frame[0],
                         bits=img.bits, jpeg=img.jpeg_quality, seed=seed))
    clean = R.compose(frame, layers, img, rng)
    path = R.write(os.path.join(out_dir, "images", name), R.finish(clean, img, rng), img.jpeg_quality)
    for row in rows:
        row["image"] = os.path.basename(path)
    with open(os.path.join(out_dir, "truth", name + ".json"), "w") as fh:
        json.dump({"rows": rows, "imaging": asdict(img), "light": None if light is None else light.tolist(),
                   "wall_t": wall_t}, fh)
    return rows


def collect(out_dir):
    rows = []
    for p in sorted(glob.glob(os.path.join(out_dir, "truth", "*.json"))):
        with open(p) as fh:
            rows.extend(json.load(fh)["rows"])
    with open(os.path.join(out_dir, "truth.csv"), "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=TRUTH_COLUMNS)
        wr.writeheader()
        wr.writerows(rows)
    return rows


def check_heldout_target(out_dir):
    """Refuse a held-out part inside the repository unless the folder is git-ignored."""
    repo = os.path.dirname(os.path.dirname(HERE))
    target = os.path.abspath(out_dir)
    if os.path.commonpath([repo, target]) != repo:
        return
    rc = subprocess.run(["git", "-C", repo, "check-ignore", "-q", target + "/x.png"]).returncode
    if rc != 0:
        sys.exit("make_corpus: the held-out part goes only to a git-ignored folder (e.g. corpus-out/)")


def versions():
    import cv2
    import scipy
    import trimesh

    _, backend = R.intersector(trimesh.creation.icosphere(1))
    return {"numpy": np.__version__, "scipy": scipy.__version__, "trimesh": trimesh.__version__,
            "opencv": cv2.__version__, "ray_backend": backend}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--part", choices=sorted(PARTS), required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--images", type=int, help="number of images (default: the part's)")
    args = ap.parse_args()
    spec = PARTS[args.part]
    if args.images:
        spec = PartSpec(**{**asdict(spec), "images": args.images})
    if spec.name == "heldout":
        check_heldout_target(args.out)
    for sub in ("images", "truth"):
        os.makedirs(os.path.join(args.out, sub), exist_ok=True)
    meshes = usable_meshes()
    with open(os.path.join(args.out, "part.json"), "w") as fh:
        json.dump({"part": spec.name, "images": spec.images, "base_seed": spec.base_seed,
                   "meshes": [os.path.basename(m) for m in meshes], "versions": versions()}, fh, indent=1)
    for i in range(spec.images):
        if os.path.exists(os.path.join(args.out, "truth", f"{spec.name}_{i:04d}.json")):
            continue
        rows = make_image(spec, i, meshes, args.out)
        print(f"{spec.name}_{i:04d}: {len(rows)} capsule(s), {rows[0]['mode']}", flush=True)
    print(f"{len(collect(args.out))} capsules in {args.out}/truth.csv")


if __name__ == "__main__":
    main()
