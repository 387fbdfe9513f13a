"""Energy terms: one module each (stretching, bending, volume), plus the cotangent
vertex form of the paper used as a cross-check (cotan.py).

Each term returns element-local data (value, gradient per element DOF, Hessian per
element) that ``solver.assembly`` scatters into global arrays over a fixed pattern.
"""
