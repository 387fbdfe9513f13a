"""Reference values of Surface Evolver's star_perp_sq_mean_curvature on two deformed meshes.

Writes tests/data/se_perp_meshes.npz (the meshes), tests/data/se_perp_642.fe (the Surface
Evolver datafile of the first; the second's is written the same way, not stored: 0.5 MB) and
tests/data/se_perp_reference.json (Surface Evolver's numbers), used by
tests/solver/test_cotangent.py::test_perp_form_is_surface_evolvers_star_perp_energy.

Meshes: (1) the 642-vertex icosphere under a seeded random deformation (radial and tangential
noise of 4 % and 2 % of R, obtuse faces included); (2) a deflated state, fvk 6.06e4, nu 0.5,
dV/V 0.70 on 2,562 vertices (tests/data/solver_meshes/, float32 positions).

Run (Surface Evolver 2.70 built from its public source without graphics, docs/solver.md
"Surface Evolver comparisons"):
    python tests/data/se_perp_reference.py /path/to/evolver
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
POISSON = 0.5
H_ZERO = (1 + POISSON) / 2  # h_zero = c0*/2 = (1 + nu)/(2R), R = 1: SE's H is the mean of the principal curvatures
SEED = 20261217
EVOLVER_SOURCE = ("Surface Evolver 2.70a public source (github.com/sersergious/surface-evolver, engine/src, commit "
                  "9b339383), built without graphics")


def meshes():
    from shellinfer.solver.mesh import icosphere

    x642, f642 = icosphere(642)
    rng = np.random.default_rng(SEED)
    x642 = x642 * (1 + 0.04 * rng.standard_normal((len(x642), 1))) + 0.02 * rng.standard_normal(x642.shape)
    x2562 = np.load(HERE / "solver_meshes" / "fvk60600_nu0.5_v2562_cotangent_dv0.700.npz")["vertices"]
    return {"642": (x642, f642), "2562": (x2562.astype(np.float64), icosphere(2562)[1])}


def datafile(x, faces):
    """Surface Evolver datafile: the mesh, h_zero, the bending quantity with modulus 1, and
    commands printing its value and the total area to 17 digits."""
    edges = {}
    lines = ["// star_perp_sq_mean_curvature on a fixed mesh (shellinfer tests/data/se_perp_reference.py)",
             f"parameter h_zero = {H_ZERO!r}",
             "quantity bend energy modulus 1 method star_perp_sq_mean_curvature global", "", "vertices"]
    lines += [f"{i + 1} {p[0]!r} {p[1]!r} {p[2]!r}" for i, p in enumerate(x.tolist())]
    face_lines = []
    for k, f in enumerate(faces.tolist()):
        loop = []
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            key = (min(a, b), max(a, b))
            e = edges.setdefault(key, len(edges) + 1)
            loop.append(str(e if a < b else -e))
        face_lines.append(f"{k + 1} " + " ".join(loop))
    lines += ["", "edges"] + [f"{e} {a + 1} {b + 1}" for (a, b), e in edges.items()]
    lines += ["", "faces"] + face_lines
    lines += ["", "read", 'printf "bend %.17g\\n", bend.value', 'printf "area %.17g\\n", total_area', "quit", ""]
    return "\n".join(lines)


def run_evolver(evolver, text):
    with tempfile.TemporaryDirectory() as tmp:
        fe = Path(tmp) / "mesh.fe"
        fe.write_text(text)
        out = subprocess.run([evolver, str(fe)], capture_output=True, text=True, input="q\n", timeout=600).stdout
    vals = {ln.split()[0]: float(ln.split()[1]) for ln in out.splitlines() if ln.split()[:1] in (["bend"], ["area"])}
    version = next((ln.strip() for ln in out.splitlines() if "Surface Evolver" in ln), "")
    return vals, version


def main(evolver):
    ms = meshes()
    np.savez_compressed(HERE / "se_perp_meshes.npz", **{f"{k}_{n}": v for k, (x, f) in ms.items()
                                                       for n, v in (("x", x), ("faces", f))})
    out = {"method": "star_perp_sq_mean_curvature", "modulus": 1.0, "h_zero": H_ZERO, "poisson": POISSON,
           "seed": SEED, "numpy": np.__version__, "evolver_source": EVOLVER_SOURCE, "cases": {}}
    for k, (x, f) in ms.items():
        text = datafile(x, f)
        if k == "642":
            (HERE / "se_perp_642.fe").write_text(text)
        vals, out["evolver"] = run_evolver(evolver, text)
        out["cases"][k] = {"bend_value": vals["bend"], "total_area": vals["area"], "vertices": len(x)}
    (HERE / "se_perp_reference.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1])
