"""Energy terms: one module each (stretching, bending, volume), the paper's vertex form of the
bending energy (cotangent.py, cotan.py), and fused.py.

Each term returns element-local data (value, gradient per element DOF, Hessian per element).
fused.py evaluates the Koiter shell's three terms face by face in one pass and adds them straight
into the Hessians' fixed CSC data: the model's path (model.ShellModel.derivatives). The per-term
functions are what it is tested against, and the cotangent models assemble their local data.
"""
