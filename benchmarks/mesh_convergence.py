"""Mesh-convergence study of the forward solver (not a test): the same deflation on several
icospheres, with the transitions side by side.

    python benchmarks/mesh_convergence.py --fvk 9330 --poisson 0.5 --dv-max 0.05 --vertices 2562 10242 40962
    python benchmarks/mesh_convergence.py --fvk 6.06e4 --poisson 0.5 --dv-max 0.62 --vertices 2562 10242

Prints, per mesh: edge / sqrt(dR), the last spherical and first buckled dV/V (first buckling is
between them), the pressure there, the second buckling, W_deflated (mean W over 0.53-0.76) and the
wall time, next to the paper's laws (Quilliet 2012, eqs. (7)-(12)). ``--out DIR`` keeps each run's
trajectory and summary (DIR/v<vertices>/); a run already there (summary.json present) is read,
not recomputed.
"""

import argparse
import json
import logging
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fvk", type=float, default=9330.0)
    ap.add_argument("--poisson", type=float, default=0.5)
    ap.add_argument("--dv-max", type=float, default=0.05)
    ap.add_argument("--vertices", type=int, nargs="+", default=[2562, 10242])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="keep the runs here (and reuse finished ones)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    import tempfile

    from shellinfer.solver import Material, simulate

    mat = Material(args.fvk, args.poisson)
    rows = []
    for nv in args.vertices:
        out = (args.out / f"v{nv}") if args.out else Path(tempfile.mkdtemp(prefix=f"meshconv_v{nv}_"))
        summary_path = out / "summary.json"
        if summary_path.exists():
            s = json.loads(summary_path.read_text())
        else:
            s = simulate(args.fvk, args.poisson, vertices=nv, dv_max=args.dv_max, seed=args.seed,
                         out_dir=out).summary
        rows.append(s)
    th = rows[0]["theory"]
    print(f"fvk {args.fvk:g}  nu {args.poisson:g}  d/R {mat.d_over_r:.4f}  seed {args.seed}  dv_max {args.dv_max}")
    print(f"theory: buckle1 dV/V {th['buckle1_dv_over_v']:.4f} at P/P_L {th['buckle1_pressure_over_landau']:.3f}; "
          f"buckle2 {th['buckle2_dv_over_v'] if th['buckle2_dv_over_v'] is None else round(th['buckle2_dv_over_v'], 4)}; "
          f"W_deflated {th['folds_deflated']:.2f}")
    hdr = ("vertices", "edge/sqrt(dR)", "buckle1 in", "P/P_L", "buckle2", "W_defl", "W_sd", "reached", "wall s")
    print(" | ".join(f"{h:>13}" for h in hdr))

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    for s in rows:
        b1 = f"{f(s.get('buckle1_dv_over_v'), '.4f')}-{f(s.get('buckle1_dv_upper'), '.4f')}"
        cells = (s["vertices"], f(s["edge_over_sqrt_dr"], ".3f"), b1, f(s.get("buckle1_pressure_over_landau"), ".3f"),
                 f(s.get("buckle2_dv_over_v"), ".4f"), f(s.get("folds_deflated"), ".2f"),
                 f(s.get("folds_deflated_sd"), ".2f"), f(s.get("dv_reached"), ".3f"), f(s.get("wall_seconds"), ".0f"))
        print(" | ".join(f"{c:>13}" for c in cells))


if __name__ == "__main__":
    main()
