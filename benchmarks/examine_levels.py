"""The image corpus's examiner count (benchmarks/image_corpus/truth.py) on every stored, converged
level of the resolved-W study (benchmarks/resolved_w.py), beside the solver's observer reading.

    python benchmarks/examine_levels.py [--fvk F ...] [--levels L] [--out FILE]

The examiner shares no code with the observer (solver/observe.py): it aligns the mesh on its far
side's sphere, casts rays along the axis and counts the crest's radial maxima and sharp turns
(docs/image_validation.md "Truth on a solver mesh"). It is the independent mesh count of issue 21,
used here to check the observer's W on locally refined meshes (docs/resolved_w.md). Meshes above
EXAMINE_SUBDIVIDE_MAX vertices are Loop-subdivided once instead of twice (their edges are already
shorter than the 2,562-vertex mesh's after two subdivisions). Writes a JSON record (one entry per
level: both counts, the examiner's tip azimuths, the observer's rim ridge width, the commit) and
prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "image_corpus"))

import resolved_w as rw  # noqa: E402
import geometry as corpus_geometry  # noqa: E402
import truth  # noqa: E402

#: Largest mesh given the examiner's two Loop subdivisions (above it: one).
EXAMINE_SUBDIVIDE_MAX = 20000


def examine(series, level: int, meshes) -> dict:
    """Observer and examiner counts of one stored level (``meshes``: the series' mesh chain)."""
    from shellinfer.solver.deflate import observe
    from shellinfer.solver.material import Material
    from shellinfer.solver.model import model_on

    fvk = series.fvk
    geom = meshes[level].geometry
    x = rw._load_arrays(level, series)["x"].reshape(-1, 3)
    ob = observe(model_on(Material(fvk, rw.NU), geom), x)
    v, f, _, dv, dimple = corpus_geometry.align_mesh(x, geom.faces, geom.x0)
    if dimple:
        v = truth.rim_plane_axis(v, f)
    sub = truth.SUBDIVIDE if len(v) <= EXAMINE_SUBDIVIDE_MAX else 1
    c = truth.count_folds(v, f, subdivide=sub)
    return dict(fvk=fvk, start=series.start, level=level, vertices=len(x), dv_over_v=round(dv, 4),
                observer_state=ob.state, observer_folds=int(ob.folds),
                ridge_width_over_r=round(float(ob.ridge_width_over_r), 5),
                ridge_width_over_sqrt_dr=round(float(ob.ridge_width_over_r / np.sqrt(Material(fvk, rw.NU).d_over_r)), 4),
                mean_edge_over_r=round(float(geom.mean_edge_length), 5), examiner_state=c.state,
                examiner_folds=int(c.folds), examiner_folds_curvature=int(c.folds_curvature),
                examiner_tips_deg=[round(float(np.degrees(t)), 1) for t in c.tips],
                examiner_modulation=round(float(c.modulation), 4), subdivisions=sub)


def stored_levels(series, max_level: int) -> list[int]:
    """The converged, stored levels of a series up to ``max_level``."""
    if not series.folder.exists():
        return []
    metas = [(lv, rw.stored(lv, series)) for lv in range(max_level + 1)]
    return [lv for lv, m in metas if m and m.get("finished") and m.get("converged")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fvk", type=float, nargs="*", default=[6.06e4, 1.49e4, 2e5])
    ap.add_argument("--levels", type=int, default=3, help="highest level examined (default 3)")
    ap.add_argument("--out", default=str(rw.HERE / "examined.json"))
    args = ap.parse_args(argv)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=HERE).stdout.strip()
    rows = []
    for fvk in args.fvk:
        for series in [rw.Series(fvk=fvk)] + rw.start_series(fvk):
            levels = stored_levels(series, args.levels)
            if not levels:
                continue
            meshes = rw.mesh_chain(max(levels), series)
            for lv in levels:
                rows.append(dict(examine(series, lv, meshes), commit=commit))
                r = rows[-1]
                print(f"| {fvk:g} | {'deflation' if series.start is None else series.start} | {lv} | {r['vertices']} | "
                      f"{r['observer_state']} {r['observer_folds']} | {r['examiner_state']} {r['examiner_folds']} "
                      f"(turns {r['examiner_folds_curvature']}) |", flush=True)
    from shellinfer.fileio import atomic_write_bytes

    atomic_write_bytes(Path(args.out), (json.dumps(rows, indent=1) + "\n").encode())


if __name__ == "__main__":
    main()
