"""Generate the numba kernels of the paper's vertex-form bending energy (energy/cotangent.py).

Per face (v, j, k) (counter-clockwise, outward) and its vertex v, eight quantities and their
first and second derivatives in the face's 9 coordinates (derived in its edge vectors
e1 = x_j - x_v, e2 = x_k - x_v, the x_v rows and columns by d/dx_v = -(d/de1 + d/de2)):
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
CALLER = TARGET.with_name("cotangent.py")


def _sympy():
    import sympy

    if sympy.__version__ != SYMPY_VERSION:
        raise RuntimeError(f"gen_cotangent needs sympy=={SYMPY_VERSION} (the output depends on it), "
                           f"found {sympy.__version__}")
    return sympy


def _emit_block(sp, out, exprs, names_out, indent):
    repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"))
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


_FACE_TAIL = """\
    for qq in range(8):  # x_v enters through e1 = x_j - x_v and e2 = x_k - x_v only
        for c in range(3):
            dq[qq, c] = -(dq[qq, 3 + c] + dq[qq, 6 + c])
    if not want_hess:
        return
    for qq in range(8):
        for a in range(3, 9):
            for b in range(a + 1, 9):
                hq[qq, b, a] = hq[qq, a, b]
        for i in range(3, 9):
            for c in range(3):
                hq[qq, i, c] = -(hq[qq, i, 3 + c] + hq[qq, i, 6 + c])
                hq[qq, c, i] = hq[qq, i, c]
        for c in range(3):
            for c2 in range(3):
                hq[qq, c, c2] = -(hq[qq, 3 + c, c2] + hq[qq, 6 + c, c2])
"""


def _face_quantities(sp, out):
    """The face's quantities as functions of its edge vectors e1 = x_j - x_v, e2 = x_k - x_v:
    derivatives in (e1, e2) are those in (x_j, x_k), and d/dx_v = -(d/de1 + d/de2)."""
    names = [f"e{i}{c}" for i in (1, 2) for c in range(3)]
    syms = sp.symbols(names)
    e1, e2 = sp.Matrix(syms[:3]), sp.Matrix(syms[3:])
    N = e1.cross(e2)
    r = sp.Symbol("r")  # |N| = 2 A_f
    d = _root_diff(sp, r, N.dot(N))
    A = r / 2
    gA = [-(d(A, syms[c]) + d(A, syms[3 + c])) for c in range(3)]
    cot_j = -e1.dot(e2 - e1) / r  # cot of the angle at j: (x_v - x_j).(x_k - x_j) / |N|
    cot_k = -e2.dot(e1 - e2) / r
    vor = (e2.dot(e2) * cot_j + e1.dot(e1) * cot_k) / 8
    quantities = gA + list(N) + [A, vor]
    exprs, targets, hexprs, htargets = [], [], [], []
    for q, e in enumerate(quantities):
        exprs.append(e)
        targets.append(f"q[{q}]")
        for a in range(6):
            da = d(e, syms[a])
            exprs.append(da)
            targets.append(f"dq[{q}, {3 + a}]")
            for b in range(a, 6):
                hexprs.append(d(da, syms[b]))
                htargets.append(f"hq[{q}, {3 + a}, {3 + b}]")
    out.write("@numba.njit(cache=True, nogil=True)\n")
    out.write("def face_quantities(X, q, dq, hq, want_hess):\n")
    out.write('    """One face: X (9,) = [x_v, x_j, x_k]; fills q (8,), dq (8, 9) and, if want_hess,\n'
              '    hq (8, 9, 9) (both triangles)."""\n')
    for i, nm in enumerate(names):
        out.write(f"    {nm} = X[{3 + i}] - X[{i % 3}]\n")
    out.write(f"    r = numpy.sqrt({sp.printing.numpy.NumPyPrinter().doprint(N.dot(N))})\n")
    _emit_block(sp, out, exprs, targets, "    ")
    out.write("    if want_hess:\n")
    _emit_block(sp, out, hexprs, htargets, "        ")
    out.write(_FACE_TAIL)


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
        # numba's cache keys a function on its own file only: touch the assembly that calls
        # these kernels so its cached machine code is rebuilt with them.
        CALLER.touch()
        return 0
    if TARGET.read_text() != text:
        print(f"shellinfer: {TARGET} differs from its generator's output (run with --write)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
