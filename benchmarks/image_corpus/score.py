"""Score `shellinfer measure` on a corpus part and `shellinfer observe` on the corpus meshes.

Run: python benchmarks/image_corpus/score.py --corpus DIR [--shellinfer CMD] [--out DIR/score]
Runs the CLI (its CSV only) on every image in chunks (resumable: finished chunks are kept), matches
measured capsules to truth.csv by centre (nearest within MATCH_RADIUS of the true radius, one to one),
and writes score.md (tables per imaging mode x tilt x depth x W and marginals) and capsules.csv.
Criteria (issue 21): W within +-1 on polygonal capsules; state right; capsule radius within 3 % (face-on
capsules); capsules missed (of those filling <= 60 % of the frame); observe agreeing with the
examiner's mesh count (truth.py) on the meshes in meshes/. --shellinfer is the command to run (default
the `shellinfer` beside this Python), e.g. a script running an older commit's CLI for a baseline.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import shlex
import subprocess
import sys
import time
from collections import defaultdict

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
MATCH_RADIUS = 0.5  # a measured centre within 0.5 R_true of the true centre is that capsule
W_TOLERANCE = 1
RADIUS_TOLERANCE = 0.03
FILL_MUST_FIND = 0.6
CHUNK = 10
TILT_BINS = ((0, 0.01, "0"), (0.01, 30, "0-30"), (30, 46, "30-45"))
DEPTH_BINS = ((0.0, 0.0001, "none"), (0.0001, 0.1, "<0.10"), (0.1, 0.3, "0.10-0.30"),
              (0.3, 0.53, "0.30-0.53"), (0.53, 1.0, "0.53-0.80"))
W_BINS = ((0, 0, "-"), (3, 5, "3-5"), (6, 8, "6-8"), (9, 15, "9-15"))


def default_cli():
    return [os.path.join(os.path.dirname(sys.executable), "shellinfer")]


def run_measure(cli, images, out_dir, chunk=CHUNK):
    """measure on every image, chunk by chunk; returns (rows, seconds per image wall, cpu)."""
    os.makedirs(out_dir, exist_ok=True)
    rows, wall, cpu, n_timed = [], 0.0, 0.0, 0
    for start in range(0, len(images), chunk):
        part = images[start: start + chunk]
        csv_path = os.path.join(out_dir, f"measure_{start:05d}.csv")
        time_path = csv_path + ".time"
        if not os.path.exists(csv_path):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(cli + ["measure", *part, "--out", csv_path], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
            dt = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            used = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            with open(time_path, "w") as fh:
                fh.write(f"{dt} {used} {len(part)}\n")
        if os.path.exists(time_path):
            dt, used, n = open(time_path).read().split()
            wall, cpu, n_timed = wall + float(dt), cpu + float(used), n_timed + int(n)
        if os.path.exists(csv_path):
            with open(csv_path) as fh:
                rows.extend(csv.DictReader(fh))
        print(f"measured {min(start + chunk, len(images))}/{len(images)}", flush=True)
    return rows, wall / max(n_timed, 1), cpu / max(n_timed, 1)


def _float(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return np.nan


def match(truth_rows, measured_rows):
    """One-to-one nearest-centre matching per image; returns truth rows with the measured fields added."""
    by_image = defaultdict(list)
    for m in measured_rows:
        x, y = _float(m.get("capsule_x_px")), _float(m.get("capsule_y_px"))
        if np.isfinite(x) and np.isfinite(y):
            by_image[os.path.basename(m["file"])].append(m)
    out = []
    for image in sorted({t["image"] for t in truth_rows}):
        ts = [t for t in truth_rows if t["image"] == image]
        ms = by_image.get(image, [])
        pairs = sorted((np.hypot(float(t["cx"]) - _float(m["capsule_x_px"]), float(t["cy"]) -
                                 _float(m["capsule_y_px"])), i, j) for i, t in enumerate(ts) for j, m in enumerate(ms))
        used_t, used_m, got = set(), set(), {}
        for d, i, j in pairs:
            if i in used_t or j in used_m or d > MATCH_RADIUS * float(ts[i]["radius_px"]):
                continue
            used_t.add(i), used_m.add(j)
            got[i] = ms[j]
        for i, t in enumerate(ts):
            out.append(judge(t, got.get(i)))
    return out


def judge(t, m):
    """One truth capsule against its measurement (None: missed)."""
    r = dict(t)
    state = t["state"]
    r["found"] = m is not None
    r["m_state"] = m.get("state", "") if m else ""
    r["m_W"] = m.get("folds", "") if m else ""
    r["m_radius_px"] = m.get("capsule_radius_px", "") if m else ""
    r["m_rim_radius_px"] = m.get("rim_radius_px", "") if m else ""
    r["m_error"] = m.get("error", "") if m else ""
    folds = _float(r["m_W"])
    r["W_ok"] = (state == "polygonal" and m is not None and r["m_state"] == "polygonal"
                 and abs(folds - int(t["W"])) <= W_TOLERANCE) if state == "polygonal" else ""
    r["state_ok"] = m is not None and r["m_state"] == state
    rad = _float(r["m_radius_px"])
    r["radius_ok"] = bool(m is not None and np.isfinite(rad)
                          and abs(rad / float(t["radius_px"]) - 1) <= RADIUS_TOLERANCE)
    return r


def _bin(value, bins):
    for lo, hi, name in bins:
        if lo <= value <= hi:
            return name
    return "?"


def keys(r):
    return (r["mode"] + ("/bright" if r["mode"] == "reflected" and r["background"] == "bright" else ""),
            _bin(float(r["tilt_deg"]), TILT_BINS), _bin(float(r["dv_over_v"]), DEPTH_BINS),
            _bin(int(r["W"]), W_BINS))


def summarize(rows):
    """Counts and rates of the four image criteria over a group of judged capsules."""
    poly = [r for r in rows if r["state"] == "polygonal"]
    face = [r for r in rows if float(r["tilt_deg"]) == 0]
    small = [r for r in rows if float(r["fill"]) <= FILL_MUST_FIND]
    return {
        "n": len(rows),
        "W": (sum(bool(r["W_ok"]) for r in poly), len(poly)),
        "state": (sum(r["state_ok"] for r in rows), len(rows)),
        "radius": (sum(r["radius_ok"] for r in face), len(face)),
        "missed": (sum(not r["found"] for r in small), len(small)),
    }


def _cell(pair):
    k, n = pair
    return f"{k}/{n} ({100 * k / n:.0f} %)" if n else "-"


def table(rows, group, title):
    groups = defaultdict(list)
    for r in rows:
        groups[group(r)].append(r)
    lines = [f"### {title}", "", "| group | capsules | W +-1 (polygonal) | state right | radius 3 % (face-on) "
             "| missed (fill <= 0.6) |", "|---|---|---|---|---|---|"]
    for g in sorted(groups):
        s = summarize(groups[g])
        lines.append(f"| {' / '.join(g) if isinstance(g, tuple) else g} | {s['n']} | {_cell(s['W'])} | "
                     f"{_cell(s['state'])} | {_cell(s['radius'])} | {_cell(s['missed'])} |")
    return "\n".join(lines) + "\n"


def observe_agreement(cli, mesh_dir, work):
    """shellinfer observe on each packed mesh (written as PLY, rest radius from the fit) against the
    examiner's count; returns markdown lines and the rows."""
    import trimesh

    from make_corpus import usable_meshes

    rows = []
    for path in usable_meshes(mesh_dir):
        d = np.load(path)
        ply = os.path.join(work, os.path.basename(path)[:-4] + ".ply")
        trimesh.Trimesh(d["vertices"], d["faces"], process=False).export(ply)
        out = os.path.join(work, os.path.basename(path)[:-4] + ".csv")
        if not os.path.exists(out):
            subprocess.run(cli + ["observe", ply, "--radius", f"{1 / float(d['radius']):.6f}", "--out", out],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        o = next(csv.DictReader(open(out)), {}) if os.path.exists(out) else {}
        w_obs = int(_float(o.get("folds", "nan"))) if np.isfinite(_float(o.get("folds", "nan"))) else -1
        state, folds = str(d["truth_state"]), int(d["truth_folds"])
        agree = o.get("state") == state and (state != "polygonal" or w_obs == folds)
        rows.append((os.path.basename(path), f"{float(d['dv_over_v']):.3f}", state, folds,
                     o.get("state", "failed"), w_obs, agree))
    lines = ["### observe against the examiner's mesh count", "",
             "| mesh | dV/V | truth state | truth W | observe state | observe W | agree |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} | {e} | {f} | {'yes' if g else 'no'} |" for a, b, c, d, e, f, g in rows]
    k = sum(r[-1] for r in rows)
    lines += ["", f"agreement: {k}/{len(rows)}" + (f" ({100 * k / len(rows):.0f} %)" if rows else "")]
    return "\n".join(lines) + "\n", rows


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--corpus", required=True)
    ap.add_argument("--shellinfer", help="command line of the CLI to score (default: the installed one)")
    ap.add_argument("--out", help="results folder (default CORPUS/score)")
    ap.add_argument("--meshes", default=os.path.join(HERE, "meshes"), help="packed meshes for observe ('' skips)")
    ap.add_argument("--label", default="", help="a name for the scored CLI, printed in score.md")
    args = ap.parse_args()
    cli = shlex.split(args.shellinfer) if args.shellinfer else default_cli()
    out = args.out or os.path.join(args.corpus, "score")
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(args.corpus, "truth.csv")) as fh:
        truth_rows = list(csv.DictReader(fh))
    images = sorted({os.path.join(args.corpus, "images", t["image"]) for t in truth_rows})
    measured, wall, cpu = run_measure(cli, images, os.path.join(out, "measure"))
    judged = match(truth_rows, measured)
    with open(os.path.join(out, "capsules.csv"), "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(judged[0]))
        wr.writeheader()
        wr.writerows(judged)
    load = os.getloadavg()
    md = [f"## Score of `{' '.join(cli)}` {args.label} on {args.corpus}", "",
          f"{len(images)} images, {len(judged)} capsules; measure: {wall:.2f} s wall, {cpu:.2f} s CPU per image "
          f"(load average at the end {load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f})", "",
          table(judged, lambda r: "all", "All capsules"),
          table(judged, lambda r: keys(r)[0], "Per imaging mode"),
          table(judged, lambda r: keys(r)[1], "Per tilt (deg)"),
          table(judged, lambda r: keys(r)[2], "Per depth (dV/V)"),
          table(judged, lambda r: keys(r)[3], "Per W"),
          table(judged, lambda r: "solver mesh" if r["source"] != "procedural" else "procedural", "Per source"),
          table(judged, keys, "Per mode / tilt / depth / W")]
    if args.meshes:
        work = os.path.join(out, "observe")
        os.makedirs(work, exist_ok=True)
        text, _ = observe_agreement(cli, args.meshes, work)
        md.append(text)
    text = "\n".join(md)
    with open(os.path.join(out, "score.md"), "w") as fh:
        fh.write(text)
    print(text)


if __name__ == "__main__":
    main()
