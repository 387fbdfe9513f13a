"""shellinfer: what is a deflated elastic capsule made of?

From the fold count W of a capsule's single depression, the depression's geometry
and (optionally) the pressure, infer the shell's thickness ratio d/R, Poisson ratio
nu and Young modulus Y3D (Quilliet 2012, Eur. Phys. J. E 35:48). By default W is read
with the fold count of the project's solver on refined meshes, the same at every d/R
(docs/resolved_w.md): the thickness then comes from the state and the pressure.

Subpackages: ``shellinfer.solver`` (forward minimizer, installed from the top-level
``solver/`` folder), ``shellinfer.image`` (micrograph measurement),
``shellinfer.inference`` (Bayesian inversion), ``shellinfer.tables`` (lookup tables).
"""

__version__ = "0.1.0"
