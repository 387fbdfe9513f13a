"""Conventions shared by the image module, the inference and the reports (one definition each)."""

#: Smallest fold count of a polygonal depression: W >= 3 s-cones. A rim with two lobes is an oval
#: (m = 2, an axisymmetric bowl seen off its axis or slightly squeezed), not a polygon; the paper's
#: first criterion for the loss of axisymmetry (Quilliet 2012, sec. 4.1) likewise counts W >= 3.
FOLDS_MIN = 3
