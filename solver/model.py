"""The discrete shell: rest geometry + material + precomputed per-face stiffnesses.

Total energy E(x) = E_stretch(x) + E_bend(x) (both relative to the rest icosphere; Quilliet
2012, eq. (6)) and the enclosed volume V(x). Values, gradients (3N,) and sparse Hessians over
the fixed pattern of ReferenceGeometry, written straight into its CSC data.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from .energy import bending, cotangent, fused, stretching, volume
from .energy.quadform import rest_metric, trace_vectors
from .material import Material
from .mesh import ReferenceGeometry, build_reference, face_areas


@numba.njit(cache=True, nogil=True)
def _scatter_add(index, weights, n):
    """out[index[k]] += weights[k] (the cotangent models' assembly into their star pattern)."""
    out = np.zeros(n)
    for k in range(index.shape[0]):
        out[index[k]] += weights[k]
    return out


@dataclass(frozen=True, eq=False)
class ShellModel:
    geometry: ReferenceGeometry
    material: Material
    alpha0: np.ndarray      # (F, 3) rest (a11, a22, a12)
    area0: np.ndarray       # (F,) rest face areas
    C_stretch: np.ndarray   # (F, 3, 3)
    s0: np.ndarray          # (F, 3) rest hinge scalars
    K_bend: np.ndarray      # (F, 3, 3)
    volume0: float
    hinge: str = "sin"      # midedge hinge scalar, energy/bending.py HINGES ("tan": bending form koiter-tan)

    @property
    def bending_form(self) -> str:
        return "koiter" if self.hinge == "sin" else "koiter-tan"

    @property
    def n_dof(self) -> int:
        return self.geometry.n_dof

    # Fixed CSC pattern of every Hessian this model assembles (Newton reuses its analysis): the
    # geometry's pattern (mesh.hessian_pattern), built from vertex pairs (energy/fused.py; at 40,962
    # vertices 1.4 s CPU and +0.2 GB peak against 4.0 s and +1.7 GB).
    @functools.cached_property
    def _pattern(self) -> tuple[np.ndarray, np.ndarray]:
        return fused.block_pattern(self.geometry.stencil, self.geometry.n_vertices)

    @property
    def hess_indptr(self) -> np.ndarray:
        return self._pattern[0]

    @property
    def hess_indices(self) -> np.ndarray:
        return self._pattern[1]

    # -- energies ---------------------------------------------------------------
    def energy_terms(self, x: np.ndarray) -> dict:
        """Energies in units of kappa: stretch, Koiter bending (the minimised one), and the paper's
        split of the bending part: bend = int 1/2 kappa (c - c0*)^2 dS, surface = gamma_eff * area."""
        g = self.geometry
        faces = g.faces
        e_s = stretching.energy(x, faces, self.alpha0, self.C_stretch)
        e_k = bending.energy(x, g.stencil, self.s0, self.K_bend, self.hinge)
        c = bending.mean_curvature(x, g.stencil, faces)
        area = face_areas(x, faces)
        m = self.material
        e_b = float(0.5 * m.bending_modulus * np.sum(area * (c - m.spontaneous_curvature_eff) ** 2))
        e_surf = float(m.surface_tension_eff * area.sum())
        return {"stretch": e_s, "koiter": e_k, "total": e_s + e_k, "bend": e_b, "surface": e_surf, "area": float(area.sum())}

    def energy(self, x: np.ndarray) -> float:
        """Stretching + Koiter bending (kappa), from the compiled one-pass kernel without the Hessian
        (energy/fused.py): the line search's trials call it, ~3x faster than the numpy per-term sum
        (energy_terms) and equal to it to rounding."""
        return self.derivatives(x, hessian=False)[0]

    def volume(self, x: np.ndarray) -> float:
        return volume.volume(x, self.geometry.faces)

    def volume_gradient(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        return volume.volume_and_gradient(x, self.geometry.faces)

    def project_volume(self, x: np.ndarray, v_target: float, iterations: int = 3) -> np.ndarray:
        """Move x along the volume gradient onto V = v_target (Newton in one variable)."""
        for _ in range(iterations):
            V, gv = self.volume_gradient(x)
            x = x + ((v_target - V) / (gv @ gv)) * gv.reshape(x.shape)
        return x

    # -- derivatives ------------------------------------------------------------
    @functools.cached_property
    def blocks(self) -> fused.BlockMap:
        """Where each face stencil's vertex blocks lie in the Hessian data: built once per model,
        i.e. once per mesh (a refined mesh gets a new model, solver/refine.py)."""
        return fused.block_map(self.geometry.stencil, self.hess_indptr, self.hess_indices, self.geometry.x0)

    def derivatives(self, x: np.ndarray, *, hessian: bool = True):
        """Energy, gradient, volume, volume gradient, and (if asked) the Hessians as
        ``(E, gE, V, gV, H_E, H_V)``; H_E and H_V share the geometry's fixed pattern. One pass
        over the faces for all of them (energy/fused.py)."""
        g = self.geometry
        E, gE, V, gV, hE, hV = fused.shell_derivatives(
            x, g.stencil, self.alpha0, self.C_stretch, self.s0, self.K_bend, self.hinge, self.blocks,
            len(self.hess_indices), hessian=hessian)
        if not hessian:
            return E, gE, V, gV, None, None
        shape = (g.n_dof, g.n_dof)
        return (E, gE, V, gV, sp.csc_matrix((hE, self.hess_indices, self.hess_indptr), shape=shape),
                sp.csc_matrix((hV, self.hess_indices, self.hess_indptr), shape=shape))


@dataclass(frozen=True, eq=False)
class CotangentShellModel(ShellModel):
    """The same shell with the paper's vertex form of the bending energy minimised instead of
    the Koiter one (energy/cotangent.py): sum_v a_v [1/2 (c_v - c0*)^2 + gamma_eff], cotangent
    mean curvature on mixed Voronoi areas, plus |g_t|^2 / 2a (the tangential part of the
    discrete mean-curvature vector); or, with ``perp``, Surface Evolver's
    star_perp_sq_mean_curvature exactly (a_v = A_star/3, c_v = 6 g_v . N_v / |N_v|^2, no
    tangential term; energy/cotangent.py). The Koiter energy is still reported
    (energy_koiter) as a cross-check. Hessian pattern: the union of the vertex stars (the
    same pattern as the Koiter stencils' on an icosphere)."""

    pattern: cotangent.StarPattern = None
    perp: bool = False

    @property
    def bending_form(self) -> str:
        return "cotangent-perp" if self.perp else "cotangent"

    @property
    def hess_indptr(self) -> np.ndarray:
        return self.pattern.indptr

    @property
    def hess_indices(self) -> np.ndarray:
        return self.pattern.indices

    def _bend(self, x):
        m = self.material
        return cotangent.energy(x, self.geometry.faces, self.geometry.n_vertices,
                                m.spontaneous_curvature_eff, m.surface_tension_eff, self.perp)

    def energy(self, x: np.ndarray) -> float:
        return stretching.energy(x, self.geometry.faces, self.alpha0, self.C_stretch) + self._bend(x)

    def energy_terms(self, x: np.ndarray) -> dict:
        """As ShellModel.energy_terms, with bend and surface the vertex form's own split (bend
        includes the tangential term |g_t|^2 / 2a unless perp)."""
        g, m = self.geometry, self.material
        e_s = stretching.energy(x, g.faces, self.alpha0, self.C_stretch)
        a, s, c, g2 = cotangent.vertex_terms(x, g.faces, g.n_vertices, self.perp)
        e_b = float(0.5 * m.bending_modulus * np.sum(a * (c - m.spontaneous_curvature_eff) ** 2))
        if not self.perp:
            e_b += float(0.5 * m.bending_modulus * np.sum((g2 - s * s) / a))
        e_surf = float(m.surface_tension_eff * a.sum())
        return {"stretch": e_s, "koiter": bending.energy(x, g.stencil, self.s0, self.K_bend),
                "total": e_s + e_b + e_surf, "bend": e_b, "surface": e_surf, "area": float(a.sum())}

    def derivatives(self, x: np.ndarray, *, hessian: bool = True):
        g, m, P = self.geometry, self.material, self.pattern
        e_s, gs, hs = stretching.energy_grad_hess(x, g.faces, self.alpha0, self.C_stretch, hessian=hessian)
        e_b, gE, hb = cotangent.energy_grad_hess(x, g.faces, P, m.spontaneous_curvature_eff,
                                                 m.surface_tension_eff, perp=self.perp, hessian=hessian)
        V, gv, hv = volume.volume_grad_hess(x, g.faces, hessian=hessian)
        gE = gE + volume.assemble_gradient(gs, g.faces, g.n_vertices)
        gV = volume.assemble_gradient(gv, g.faces, g.n_vertices)
        if not hessian:
            return e_s + e_b, gE, V, gV, None, None
        n = g.n_dof
        hb += _scatter_add(P.face_pos, np.ascontiguousarray(hs).reshape(-1), len(P.indices))
        HE = sp.csc_matrix((hb, P.indices, P.indptr), shape=(n, n))
        hvd = _scatter_add(P.face_pos, np.ascontiguousarray(hv).reshape(-1), len(P.indices))
        HV = sp.csc_matrix((hvd, P.indices, P.indptr), shape=(n, n))
        return e_s + e_b, gE, V, gV, HE, HV


# The minimisable bending forms and how a run's provenance names them.
BENDING_FORMS = {
    "koiter": "midedge Koiter bending (Quilliet 2012, eq. (6))",
    "koiter-tan": "midedge Koiter bending with tan(theta/2) hinge scalars (the same continuum energy; "
                  "diverges when faces fold onto each other)",
    "cotangent": "vertex-form bending on the cotangent mean-curvature vector, mixed Voronoi areas (Quilliet 2012, eq. (6))",
    "cotangent-perp": "vertex-form bending on the normal part of the cotangent mean-curvature vector "
                      "on A_star/3 (Surface Evolver's star_perp_sq_mean_curvature, exactly)",
}


def build_model(material: Material, vertices: int, bending_form: str = "koiter") -> ShellModel:
    """The discrete shell on the icosphere nearest ``vertices``; ``bending_form`` 'koiter'
    (midedge Koiter energy, the default), 'koiter-tan' (the same with the hinge scalar
    h tan(theta/2) instead of h sin(theta/2): equal to first order, so the same continuum limit,
    but a fold of the mesh costs unbounded energy), 'cotangent' (the paper's vertex form with the whole
    mean-curvature vector) or 'cotangent-perp' (its normal part only, as Surface Evolver's
    star_perp_sq_mean_curvature exactly; for comparison with it, not force-free at rest)."""
    if bending_form not in BENDING_FORMS:
        raise ValueError(f"bending form must be one of {tuple(BENDING_FORMS)}, got {bending_form!r}")
    return model_on(material, build_reference(vertices), bending_form)


def model_on(material: Material, geom: ReferenceGeometry, bending_form: str = "koiter") -> ShellModel:
    """The discrete shell on a given rest geometry (an icosphere, or a locally refined sphere from
    solver/refine.py); ``bending_form`` as in :func:`build_model`. Every per-face stiffness and rest
    value is computed from ``geom`` alone, so the rest state is stress-free on any rest mesh
    (exactly for koiter/koiter-tan and stretching; up to the cotangent curvature's discretisation
    error for the vertex forms)."""
    if bending_form not in BENDING_FORMS:
        raise ValueError(f"bending form must be one of {tuple(BENDING_FORMS)}, got {bending_form!r}")
    a0, area0 = rest_metric(geom.x0, geom.faces)
    Q = np.linalg.inv(a0)
    t, S = trace_vectors(Q)
    alpha0 = np.stack([a0[:, 0, 0], a0[:, 1, 1], a0[:, 0, 1]], axis=1)
    C = stretching.stiffness(t, S, area0, material.stretch_modulus, material.poisson)
    K = bending.stiffness(t, S, area0, material.poisson, material.bending_modulus)
    hinge = "tan" if bending_form == "koiter-tan" else "sin"
    s0 = bending.hinge_scalars(geom.x0, geom.stencil, hinge)
    common = dict(geometry=geom, material=material, alpha0=alpha0, area0=area0, C_stretch=C,
                  s0=s0, K_bend=K, volume0=volume.volume(geom.x0, geom.faces))
    if bending_form.startswith("cotangent"):
        return CotangentShellModel(**common, pattern=cotangent.build_star_pattern(geom.faces, geom.n_vertices),
                                   perp=bending_form == "cotangent-perp")
    return ShellModel(**common, hinge=hinge)
