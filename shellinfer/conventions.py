"""Conventions shared by the image module, the inference and the reports (one definition each)."""

#: Smallest fold count of a polygonal depression: W >= 3 s-cones. A rim with two lobes is an oval
#: (m = 2, an axisymmetric bowl seen off its axis or slightly squeezed), not a polygon; the paper's
#: first criterion for the loss of axisymmetry (Quilliet 2012, sec. 4.1) likewise counts W >= 3.
FOLDS_MIN = 3

#: The posterior quantiles every result reports (summary.json keys -> probability).
QUANTILES = {"q05": 0.05, "q16": 0.16, "median": 0.5, "q84": 0.84, "q95": 0.95}

#: Units and labels of the reported quantities (summary.json ``unit``; "1": dimensionless).
UNITS = {
    "d_over_r": "1",
    "poisson": "1",
    "young_pa": "Pa",
    "thickness_um": "um",
    "fvk": "1",
    "dv_over_v": "1",
    "stretch_modulus_n_per_m": "N/m",
    "bending_modulus_j": "J",
}

LABELS = {
    "d_over_r": "d/R",
    "poisson": "nu",
    "young_pa": "Y3D",
    "thickness_um": "thickness d",
    "fvk": "gamma (FvK)",
    "dv_over_v": "DeltaV/V (true)",
    "stretch_modulus_n_per_m": "Y2D = Y3D d",
    "bending_modulus_j": "kappa",
}
