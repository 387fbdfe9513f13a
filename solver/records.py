"""One equilibrium of a deflation, as recorded (the trajectory's row; saved in checkpoints).

Its own module so that the deflation loop (deflate.py) and the checkpoint format (checkpoint.py)
both use it without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class EquilibriumRecord:
    """One row of the trajectory (reduced units: R = kappa = 1)."""

    step: int
    dv_over_v: float
    pressure_over_landau: float
    pressure: float
    energy_stretch: float
    energy_bend: float
    energy_surface: float
    energy_koiter: float
    energy_total: float
    state: str
    folds: int
    folds_candidate: int
    fold_snr: float
    rim_convexity: float
    n_dimples: int
    rim_radius_over_r: float
    rim_angle_rad: float
    depth_over_r: float
    stable: object
    newton_iterations: int
    escapes: int
    residual: float
    hold_force: float
    pin_reaction: float
    converged: bool
    wall_seconds: float
    event: str = ""                # protocol action here: "W4 -> W6 (dE -2.31)" (fold probe), "hold released ..."
    # Mesh resolution (solver 0.7.2; NaN / -1 in records of earlier versions): the largest dihedral
    # angle between adjacent faces, and the edges whose faces are folded past 90 deg onto each other
    # (unresolved by the mesh: the midedge bending energy saturates there, mesh.hinge_angles). The
    # rest sphere: 1.4 deg at 10,242 vertices.
    hinge_angle_max_deg: float = float("nan")
    folded_edges: int = -1
    # W's uncertainty from the rim's evidence (observe.ShapeObservation, rim_corners.count_rim_corners;
    # NaN in records written before these fields, and where the deflation loop does not fill them):
    # the sd of the corner count given a polygon, and P(the rim has >= 3 visible corners). A state read
    # ``polygonal`` with p_polygonal near 1/2, or W with folds_sd near 1, is a doubtful reading.
    folds_sd: float = float("nan")
    p_polygonal: float = float("nan")
    # The rim ridge's width over R (observe.ridge_width: the rms spread of the curvature in excess of the
    # sphere's across the rim; NaN in records written before it and where there is no rim), for the question
    # which observables carry d/R (its scale is sqrt(d R) for Pogorelov's ridge).
    ridge_width_over_r: float = float("nan")
