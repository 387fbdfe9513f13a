"""Generate the numba kernels of the paper's vertex-form bending energy (energy/cotangent.py).

Per face (v, j, k) (counter-clockwise, outward) and its vertex v, eight quantities and their
first and second derivatives in the face's 9 coordinates:
    gA = dA_f/dx_v            (3)  the face's share of the vertex's area gradient
    N  = (x_j - x_v) x (x_k - x_v)  (3)  twice the face's vector area
    A  = |N| / 2              (1)  face area
    Vor = (|x_k - x_v|^2 cot_j + |x_j - x_v|^2 cot_k) / 8  (1)  Voronoi share of v (Meyer 2003)
and, per vertex, psi(g, N, a) and its derivatives in (g, N, a) for the two forms of
energy/cotangent.py: |g|^2 / (2 a) - c0 s + beta a with s = g . N / |N| (the default form), and
Surface Evolver's star_perp_sq_mean_curvature a c^2 / 2 - c0 a c + beta a with c = 6 g . N / |N|^2.

The output depends on the sympy version (its simplification and common-subexpression order),
so the generator refuses any version but SYMPY_VERSION (pinned in pyproject's ``test`` extra);
tests/solver/test_codegen.py regenerates the file in memory and compares it byte for byte.

Run:  python -m shellinfer.solver.codegen.gen_cotangent --write   (regenerate the kernels)
      python -m shellinfer.solver.codegen.gen_cotangent --check   (exit 1 if they differ)
"""

import argparse
import io
import sys
from pathlib import Path

SYMPY_VERSION = "1.14.0"
TARGET = Path(__file__).resolve().parent.parent / "energy" / "_cotangent_numba.py"


def _sympy():
    import sympy

    if sympy.__version__ != SYMPY_VERSION:
        raise RuntimeError(f"gen_cotangent needs sympy=={SYMPY_VERSION} (the output depends on it), "
                           f"found {sympy.__version__}")
    return sympy


def _emit_block(sp, out, exprs, names_out, indent, prefix="t"):
    repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols(prefix))
    printer = sp.printing.numpy.NumPyPrinter()
    for sym, e in repl:
        out.write(f"{indent}{sym} = {printer.doprint(e)}\n")
    for name, e in zip(names_out, reduced):
        out.write(f"{indent}{name} = {printer.doprint(e)}\n")


def _root_diff(sp, root, square):
    """d/du of expressions in u and ``root`` = sqrt(``square``(u)), ``root`` kept a plain symbol
    (rational expressions differentiate far faster than ones holding a square root)."""
    def d(e, u):
        return sp.diff(e, u) + sp.diff(e, root) * sp.diff(square, u) / (2 * root)
    return d


def _face_quantities(sp, out):
    names = [f"{v}{c}" for v in "vjk" for c in "012"]
    syms = sp.symbols(names)
    xv, xj, xk = (sp.Matrix(syms[3 * i: 3 * i + 3]) for i in range(3))
    N = (xj - xv).cross(xk - xv)
    r = sp.Symbol("r")  # |N| = 2 A_f
    d = _root_diff(sp, r, N.dot(N))
    A = r / 2
    gA = [d(A, s) for s in syms[:3]]
    cot_j = (xv - xj).dot(xk - xj) / r  # cot of the angle at j
    cot_k = (xv - xk).dot(xj - xk) / r
    vor = ((xk - xv).dot(xk - xv) * cot_j + (xj - xv).dot(xj - xv) * cot_k) / 8
    quantities = gA + list(N) + [A, vor]
    exprs, targets, hexprs, htargets = [], [], [], []
    for q, e in enumerate(quantities):
        exprs.append(e)
        targets.append(f"q[{q}]")
        for a in range(9):
            da = d(e, syms[a])
            exprs.append(da)
            targets.append(f"dq[{q}, {a}]")
            for b in range(a, 9):
                hexprs.append(d(da, syms[b]))
                htargets.append(f"hq[{q}, {a}, {b}]")
    out.write("@numba.njit(cache=True, nogil=True)\n")
    out.write("def face_quantities(X, q, dq, hq, want_hess):\n")
    out.write('    """One face: X (9,) = [x_v, x_j, x_k]; fills q (8,), dq (8, 9) and, if want_hess,\n'
              '    hq (8, 9, 9) (both triangles)."""\n')
    for i, nm in enumerate(names):
        out.write(f"    {nm} = X[{i}]\n")
    _emit_block(sp, out, [N.dot(N)], ["r2"], "    ", prefix="w")
    out.write("    r = numpy.sqrt(r2)\n")
    _emit_block(sp, out, exprs, targets, "    ")
    out.write("    if want_hess:\n")
    _emit_block(sp, out, hexprs, htargets, "        ")
    out.write("        for qq in range(8):\n")
    out.write("            for a in range(9):\n")
    out.write("                for b in range(a + 1, 9):\n")
    out.write("                    hq[qq, b, a] = hq[qq, a, b]\n")


def _vertex_psi(sp, out, fname, psi, zs, d, doc):
    pex = [psi] + [d(psi, z) for z in zs]
    ptg = ["val"] + [f"dp[{i}]" for i in range(7)]
    for i in range(7):
        for j in range(i, 7):
            pex.append(d(pex[1 + i], zs[j]))
            ptg.append(f"hp[{i}, {j}]")
    out.write("@numba.njit(cache=True, nogil=True)\n")
    out.write(f"def {fname}(z, c0, beta, dp, hp):\n")
    out.write(f'    """{doc}; z = (g, N, a); fills dp (7,), hp (7, 7)."""\n')
    for i, nm in enumerate(["g0", "g1", "g2", "n0", "n1", "n2", "a"]):
        out.write(f"    {nm} = z[{i}]\n")
    out.write("    rn = numpy.sqrt(n0**2 + n1**2 + n2**2)\n")
    _emit_block(sp, out, pex, ptg, "    ")
    out.write("    for i in range(7):\n        for j in range(i + 1, 7):\n            hp[j, i] = hp[i, j]\n")
    out.write("    return val\n")


def render() -> str:
    """The text of energy/_cotangent_numba.py."""
    sp = _sympy()
    out = io.StringIO()
    out.write('"""Generated by solver/codegen/gen_cotangent.py (sympy ' + SYMPY_VERSION + "): do not edit.\n\n"
              'Regenerate: python -m shellinfer.solver.codegen.gen_cotangent --write"""\n\n')
    out.write("import numba\nimport numpy\n\n\n")
    _face_quantities(sp, out)
    zs = sp.symbols("g0 g1 g2 n0 n1 n2 a")
    c0, beta = sp.symbols("c0 beta")
    g, n, a = sp.Matrix(zs[:3]), sp.Matrix(zs[3:6]), zs[6]
    rn = sp.Symbol("rn")  # |N|
    d = _root_diff(sp, rn, n.dot(n))
    s = g.dot(n) / rn
    c_se = 6 * g.dot(n) / n.dot(n)
    forms = (("vertex_psi", g.dot(g) / (2 * a) - c0 * s + beta * a,
              "psi = |g|^2/(2a) - c0 s + beta a (whole mean-curvature vector), s = g.N/|N|"),
             ("vertex_psi_perp", a * c_se**2 / 2 - c0 * a * c_se + beta * a,
              "psi = a c^2/2 - c0 a c + beta a, c = 6 g.N/|N|^2 (Surface Evolver's star_perp form)"))
    for fname, psi, doc in forms:
        out.write("\n\n")
        _vertex_psi(sp, out, fname, psi, zs, d, doc)
    return out.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gen_cotangent", description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help=f"write {TARGET.name}")
    mode.add_argument("--check", action="store_true", help=f"exit 1 if {TARGET.name} differs from the output")
    args = ap.parse_args(argv)
    try:
        text = render()
    except RuntimeError as e:
        print(f"shellinfer: {e}", file=sys.stderr)
        return 2
    if args.write:
        TARGET.write_text(text)
        return 0
    if TARGET.read_text() != text:
        print(f"shellinfer: {TARGET} differs from its generator's output (run with --write)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
