"""The mesh observer against the examiner's independent count and the eye, on every packed solver mesh.

Run: python benchmarks/image_corpus/agreement.py [--out TABLE.md]
Meshes: the corpus's usable meshes (meshes/*.npz, make_corpus.usable_meshes) and the agreement-only
meshes (meshes/agreement/*.npz: packed like the corpus's, by pack_meshes.py, but kept out of the
image corpus so that its parts stay as they were generated). Each is read the way score.py reads it
(`shellinfer observe` on the aligned mesh with the rest radius; here in process, observe_surface,
the function behind that command). Eye counts: meshes/eye_check.csv and meshes/agreement/eye.csv
(mesh, eye_W, note), made on renders (observe_render.py, eye_check.py) before either count was read.
Agreement (issue 21): the same state, and the same W where polygonal; a `multi` reading (several
dimples) is compared by its main dimple's W.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

from make_corpus import MESH_DIR, usable_meshes  # noqa: E402

AGREEMENT_DIR = os.path.join(MESH_DIR, "agreement")


def eye_counts():
    """Eye W per mesh file name from both sheets ('' where not checked)."""
    out = {}
    for sheet in (os.path.join(MESH_DIR, "eye_check.csv"), os.path.join(AGREEMENT_DIR, "eye.csv")):
        if os.path.exists(sheet):
            with open(sheet) as fh:
                out.update({r["mesh"]: r["eye_W"] for r in csv.DictReader(fh)})
    return out


def read_mesh(path):
    """(row of the table) for one packed mesh: examiner's truth, observer's reading."""
    from shellinfer.solver.observe import observe_surface

    d = np.load(path)
    ob = observe_surface(d["vertices"].astype(float), d["faces"].astype(np.int64), radius=1 / float(d["radius"]))
    state, folds = str(d["truth_state"]), int(d["truth_folds"])
    same_state = ob.state == state or (ob.state == "multi" and state == "polygonal")
    agree = same_state and (state != "polygonal" or ob.folds == folds)
    return dict(mesh=os.path.basename(path), vertices=len(d["vertices"]), dv=float(d["dv_over_v"]),
                truth=f"{state} {folds}" if state == "polygonal" else state,
                observe=(f"{ob.state} {ob.folds}" if ob.state in ("polygonal", "multi") else ob.state)
                + (f" (sd {ob.folds_sd:.2f})" if ob.folds else ""), agree=agree)


def table(rows, eye):
    lines = ["| mesh | vertices | dV/V | eye | examiner | observe | agree |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['vertices']} | {r['dv']:.3f} | {eye.get(r['mesh'], '') or '-'} | "
                     f"{r['truth']} | {r['observe']} | {'yes' if r['agree'] else 'no'} |")
    k = sum(r["agree"] for r in rows)
    seen = [r for r in rows if eye.get(r["mesh"], "").isdigit()]
    k_eye = sum(r["observe"].split(" (")[0].endswith(f" {eye[r['mesh']]}") or
                (eye[r["mesh"]] == "0" and r["observe"] in ("axisymmetric", "spherical")) for r in seen)
    lines += ["", f"observe = examiner: {k}/{len(rows)} ({100 * k / max(len(rows), 1):.0f} %); "
              f"observe = eye (single eye counts): {k_eye}/{len(seen)}"]
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", help="write the markdown table here too")
    args = ap.parse_args()
    extra = [p for p in sorted(glob.glob(os.path.join(AGREEMENT_DIR, "*.npz")))
             if str(np.load(p)["truth_state"]) != "uncounted"]
    paths = usable_meshes() + extra
    rows = []
    for p in paths:
        rows.append(read_mesh(p))
        print(rows[-1], flush=True)
    text = table(rows, eye_counts())
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()
