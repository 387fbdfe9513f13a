"""Conforming local refinement of the rest sphere (issue 23; docs/refinement.md).

A refinement splits edges of the rest mesh at their midpoints and leaves no hanging node: the
result is again a closed, outward-oriented triangulation of the unit sphere, so every energy,
the Newton solver and its inertia check work on it unchanged (mesh.reference_from_mesh,
model.model_on). New rest vertices are the *normalised* midpoints of their rest edges, exactly on
the unit sphere, so the refined rest shell is still the paper's stress-free sphere of radius R
(Quilliet 2012, eq. (6)).

Scheme: red-green-blue refinement on newest-vertex labels. Every face (v0, v1, v2) carries its
refinement edge (v1, v2), opposite local vertex 0 (``AdaptiveMesh``; the initial labels put the
longest rest edge there). Marked faces have all three edges marked; the closure then marks the
refinement edge of every face with a marked edge, until nothing changes. A face with only its
refinement edge marked is bisected (green), one with a second marked edge is bisected and that
child bisected again (blue), one with all three is cut into four similar faces (red). Children
inherit the labels of newest-vertex bisection (red children keep the parent's labelled shape), so
the face shapes stay in a finite set of similarity classes, and the smallest angle bounded away
from zero, however often a region is refined (tested).

Positions of a state on the coarse mesh map onto the fine one by the prolongation (new vertex =
midpoint of its two parents' positions, a sparse matrix), or, with ``lift``, by the midpoint of a
cubic Hermite curve along the edge whose tangents lie in the vertex tangent planes (new vertex
near the smooth surface, not on the flat chord).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from .energy import bending
from .mesh import (REST_RADIUS_TOL, ReferenceGeometry, connectivity, folded_edge_count, hinge_angles,
                   reference_from_mesh)

#: A state is resolved only if no hinge turns by more than this (degrees). A hinge angle theta is
#: the edge length over the local radius of curvature; the midedge normals of the Koiter energy and
#: the cotangent curvature are second-order accurate in theta, so 20 deg leaves a relative
#: curvature error of order theta^2 / 12 ~ 1 % (the energy's own 1 % criterion below).
RESOLVED_HINGE_DEG = 20.0
#: Largest relative energy change under one more refinement level of a resolved state.
RESOLVED_ENERGY_REL = 0.01


@dataclass(frozen=True)
class RefineSettings:
    """When a deflation refines its mesh (deflate.py ``refine_mesh``; docs/refinement.md
    "Refinement during a deflation"). After an accepted equilibrium off the spherical branch the
    faces marked by ``rules`` are refined and the equilibrium re-solved on the fine mesh.

    rules: "hinge" (faces at a hinge turning by more than ``hinge_deg``: where the mesh does not
    resolve the shape, the bound of "resolved"), "dimple" (the observed dimple's inverted cap and
    rim, polar angles 0 .. theta_rim + ``dimple_margin_rad`` about its axis: finding 5 of
    docs/refinement.md, the Koiter form wants the transitions outside the dimple).
    A face is marked again only while its generation is below 2 ``max_levels`` (one red
    refinement adds two) and its longest rest edge is at least ``min_edge`` (R units); a
    refinement whose fine mesh would exceed ``max_vertices`` is not made, and none after it.
    At most one refinement per ``interval_dv`` of dV/V (each one costs a model build and a
    re-solve). ``lift``: new vertices on the Hermite-lifted edge midpoints (Refinement.positions)."""

    rules: tuple = ("hinge", "dimple")
    hinge_deg: float = RESOLVED_HINGE_DEG
    dimple_margin_rad: float = 0.15
    max_levels: int = 1
    max_vertices: int = 40962
    min_edge: float = 0.0
    interval_dv: float = 0.05
    lift: bool = True

    def __post_init__(self):
        unknown = set(self.rules) - set(REFINE_RULES)
        if not self.rules or unknown:
            raise ValueError(f"refinement rules must be among {REFINE_RULES}, got {tuple(self.rules)}")
        if self.max_levels < 1 or self.max_vertices < 12 or not self.hinge_deg > 0:
            raise ValueError("max_levels >= 1, max_vertices >= 12 and hinge_deg > 0 are required")


#: The marking rules a deflation can use (RefineSettings.rules).
REFINE_RULES = ("hinge", "dimple")


@dataclass(frozen=True, eq=False)
class AdaptiveMesh:
    """A rest geometry whose faces carry their refinement edge: (v1, v2), opposite local vertex 0
    (the newest vertex). ``generation``: bisections from the initial mesh behind each face (a
    face of generation g has about 2^-g of its ancestor's area)."""

    geometry: ReferenceGeometry
    generation: np.ndarray  # (F,) int

    @property
    def n_vertices(self) -> int:
        return self.geometry.n_vertices


@dataclass(frozen=True, eq=False)
class Refinement:
    """One refinement step: ``fine`` refines ``coarse``; fine vertex ``coarse.n_vertices + k`` is
    the midpoint of coarse vertices ``parents[k]`` (the first coarse.n_vertices fine vertices are
    the coarse ones, same rest positions)."""

    coarse: AdaptiveMesh
    fine: AdaptiveMesh
    parents: np.ndarray  # (M, 2) int

    @property
    def prolongation(self) -> sp.csr_matrix:
        """(N_fine, N_coarse) sparse P with x_fine = P x_coarse (midpoints): identity on the kept
        vertices, 1/2 and 1/2 on a new vertex's parents."""
        n, m = self.coarse.n_vertices, len(self.parents)
        rows = np.concatenate([np.arange(n), np.repeat(n + np.arange(m), 2)])
        cols = np.concatenate([np.arange(n), self.parents.ravel()])
        vals = np.concatenate([np.ones(n), np.full(2 * m, 0.5)])
        return sp.csr_matrix((vals, (rows, cols)), shape=(n + m, n))

    def positions(self, x: np.ndarray, lift: bool = False) -> np.ndarray:
        """Coarse positions (N_coarse, 3) on the fine mesh: midpoints, or Hermite-lifted midpoints
        (module docstring: new vertex at (a + b)/2 + ((d.n_b) n_b - (d.n_a) n_a) / 8, d = b - a,
        n the area-weighted vertex normals of x; on a sphere of radius r this is r to O(theta^4))."""
        x = np.asarray(x, float)
        y = self.prolongation @ x
        if lift:
            nrm = vertex_normals(x, self.coarse.geometry.faces)
            a, b = self.parents[:, 0], self.parents[:, 1]
            d = x[b] - x[a]
            da = np.einsum("ij,ij->i", d, nrm[a])[:, None]
            db = np.einsum("ij,ij->i", d, nrm[b])[:, None]
            y[self.coarse.n_vertices:] += (db * nrm[b] - da * nrm[a]) / 8.0
        return y


def vertex_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (N, 3) of an outward-oriented mesh."""
    n = np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])
    out = np.zeros_like(x)
    for r in range(3):
        np.add.at(out, faces[:, r], n)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def adaptive_mesh(geometry: ReferenceGeometry) -> AdaptiveMesh:
    """Initial labels of an unlabelled mesh (an icosphere): each face rotated (orientation kept)
    so that its longest rest edge is its refinement edge; generation 0. The energies do not
    depend on the order of a face's vertices."""
    x0, f = geometry.x0, geometry.faces
    lengths = np.stack([np.linalg.norm(x0[f[:, (i + 1) % 3]] - x0[f[:, (i + 2) % 3]], axis=1) for i in range(3)], 1)
    r = np.argmax(lengths, axis=1)
    rotated = np.stack([f[np.arange(len(f)), (r + k) % 3] for k in range(3)], axis=1)
    return AdaptiveMesh(reference_from_mesh(x0, rotated), np.zeros(len(f), np.int64))


def _face_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(edges (E, 2) sorted pairs, face_edge (F, 3)): face-local edge i = (v_{i+1}, v_{i+2})."""
    local = np.stack([np.sort(np.stack([faces[:, (i + 1) % 3], faces[:, (i + 2) % 3]], 1), 1) for i in range(3)], 1)
    edges, inv = np.unique(local.reshape(-1, 2), axis=0, return_inverse=True)
    return edges, inv.reshape(len(faces), 3)


def closure(face_edge: np.ndarray, marked_edges: np.ndarray) -> np.ndarray:
    """The conforming closure of a set of marked edges: the refinement edge (local edge 0) of
    every face with a marked edge is marked too, until no face changes."""
    marked = np.asarray(marked_edges, bool).copy()
    while True:
        need = marked[face_edge].any(axis=1) & ~marked[face_edge[:, 0]]
        if not need.any():
            return marked
        marked[face_edge[need, 0]] = True


def refine(mesh: AdaptiveMesh, marked_faces: np.ndarray) -> Refinement:
    """Refine the marked faces (all three edges split) and whatever the closure needs; new rest
    vertices at the normalised midpoints of their rest edges (on the unit sphere)."""
    g = mesh.geometry
    f = g.faces
    marked_faces = np.asarray(marked_faces, bool)
    if marked_faces.shape != (len(f),):
        raise ValueError(f"marked_faces must be a boolean mask over the {len(f)} faces")
    edges, fe = _face_edges(f)
    seed = np.zeros(len(edges), bool)
    seed[fe[marked_faces].ravel()] = True
    marked = closure(fe, seed)
    n = g.n_vertices
    mid = np.full(len(edges), -1, np.int64)
    mid[marked] = n + np.arange(int(marked.sum()))
    parents = edges[marked]
    new = g.x0[parents[:, 0]] + g.x0[parents[:, 1]]
    x0 = np.vstack([g.x0, new / np.linalg.norm(new, axis=1, keepdims=True)])
    faces, gen = _split(f, mid[fe], mesh.generation)
    return Refinement(mesh, AdaptiveMesh(reference_from_mesh(x0, faces), gen), parents)


def _split(f: np.ndarray, m: np.ndarray, gen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Children (faces, generations) of the labelled faces f, given m (F, 3) the new vertex on
    each face-local edge (-1: not split); the patterns of the module docstring."""
    v0, v1, v2 = f[:, 0], f[:, 1], f[:, 2]
    m0, m1, m2 = m[:, 0], m[:, 1], m[:, 2]
    s = m >= 0
    keep = ~s[:, 0]
    green = s[:, 0] & ~s[:, 1] & ~s[:, 2]
    blue01 = s[:, 0] & ~s[:, 1] & s[:, 2]  # refinement edge and (v0, v1)
    blue20 = s[:, 0] & s[:, 1] & ~s[:, 2]  # refinement edge and (v2, v0)
    red = s.all(axis=1)
    out, gens = [f[keep]], [gen[keep]]

    def add(mask, dg, *children):
        for c in children:
            out.append(np.stack([k[mask] for k in c], 1))
            gens.append(gen[mask] + dg)

    add(green, 1, (m0, v0, v1), (m0, v2, v0))
    add(blue01, 1, (m0, v2, v0))
    add(blue01, 2, (m2, m0, v0), (m2, v1, m0))  # the green child (m0, v0, v1) bisected at (v0, v1)
    add(blue20, 1, (m0, v0, v1))
    add(blue20, 2, (m1, m0, v2), (m1, v0, m0))  # the green child (m0, v2, v0) bisected at (v2, v0)
    add(red, 2, (v0, m2, m1), (m2, v1, m0), (m1, m0, v2), (m0, m1, m2))
    return np.concatenate(out), np.concatenate(gens)


# -- marking rules: pure functions, each a boolean mask over the faces ---------------------------

def mark_hinge_angle(geometry: ReferenceGeometry, x: np.ndarray, bound_rad: float) -> np.ndarray:
    """Faces on either side of a hinge turning by more than ``bound_rad`` (mesh.hinge_angles)."""
    return (hinge_angles(x, geometry.faces, geometry.opposite) > bound_rad).any(axis=1)


def mark_curvature(geometry: ReferenceGeometry, x: np.ndarray, bound: float) -> np.ndarray:
    """Faces whose |mean curvature| (energy.bending.mean_curvature, c = 2/R on a sphere) times
    their longest current edge exceeds ``bound``. A saddle (c ~ 0 with large principal
    curvatures) is not caught: mark_hinge_angle is."""
    f = geometry.faces
    c = np.abs(bending.mean_curvature(x, geometry.stencil, f))
    h = np.stack([np.linalg.norm(x[f[:, (i + 1) % 3]] - x[f[:, (i + 2) % 3]], axis=1) for i in range(3)], 1).max(1)
    return c * h > bound


def mark_band(geometry: ReferenceGeometry, axis: np.ndarray, lo_rad: float, hi_rad: float) -> np.ndarray:
    """Faces whose rest centroid's polar angle about ``axis`` lies in [lo_rad, hi_rad] (a band in
    the material frame, e.g. around a dimple's rim)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    c = geometry.x0[geometry.faces].mean(axis=1)
    polar = np.arccos(np.clip(c @ axis / np.linalg.norm(c, axis=1), -1.0, 1.0))
    return (polar >= lo_rad) & (polar <= hi_rad)


def mark_vertices(geometry: ReferenceGeometry, vertices, rings: int = 1) -> np.ndarray:
    """Faces within ``rings`` face rings of the given vertices (s-cone tips, say): rings = 1 is
    the faces touching them."""
    f = geometry.faces
    inside = np.zeros(geometry.n_vertices, bool)
    inside[np.asarray(vertices, np.int64)] = True
    marked = np.zeros(len(f), bool)
    for _ in range(rings):
        marked = inside[f].any(axis=1)
        inside[f[marked].ravel()] = True
    return marked


def above_edge_length(geometry: ReferenceGeometry, marked: np.ndarray, min_edge: float) -> np.ndarray:
    """The marked faces whose longest rest edge is still >= ``min_edge`` (a floor on refinement)."""
    x0, f = geometry.x0, geometry.faces
    h = np.stack([np.linalg.norm(x0[f[:, (i + 1) % 3]] - x0[f[:, (i + 2) % 3]], axis=1) for i in range(3)], 1).max(1)
    return np.asarray(marked, bool) & (h >= min_edge)


def deflation_marks(mesh: AdaptiveMesh, x: np.ndarray, settings: RefineSettings, observation=None) -> dict:
    """The faces a deflation refines at positions ``x`` (RefineSettings): one mask per rule
    (``observation``: observe.ShapeObservation of x, needed by "dimple"; no dimple, no marks),
    each restricted to the faces below the level cap and above the edge floor. Returns
    {rule: mask}; their union is what to refine."""
    g = mesh.geometry
    out = {}
    for rule in settings.rules:
        if rule == "hinge":
            m = mark_hinge_angle(g, x, np.radians(settings.hinge_deg))
        elif observation is not None and observation.state in ("axisymmetric", "polygonal"):
            m = mark_band(g, np.asarray(observation.axis, float), 0.0,
                          observation.rim_angle_rad + settings.dimple_margin_rad)
        else:
            m = np.zeros(len(g.faces), bool)
        m = above_edge_length(g, m & (mesh.generation < 2 * settings.max_levels), settings.min_edge)
        out[rule] = m
    return out


def min_rest_edge(geometry: ReferenceGeometry) -> float:
    """The shortest rest edge (R units)."""
    d = geometry.x0[geometry.edges[:, 0]] - geometry.x0[geometry.edges[:, 1]]
    return float(np.linalg.norm(d, axis=1).min())


# -- mesh quality -----------------------------------------------------------------------------

@dataclass(frozen=True)
class MeshQuality:
    n_vertices: int
    n_faces: int
    n_edges: int
    closed_oriented: bool     # every directed edge once, its reverse in the neighbour face
    vertex_manifold: bool     # each vertex's faces form one fan
    outward: bool             # positive enclosed volume of the rest mesh
    min_angle_deg: float
    max_angle_deg: float
    radius_error: float       # largest | |x0| - 1 |

    @property
    def euler(self) -> int:
        return self.n_vertices - self.n_edges + self.n_faces

    @property
    def ok(self) -> bool:
        """A closed, outward, manifold sphere (Euler characteristic 2) on the unit sphere."""
        return (self.closed_oriented and self.vertex_manifold and self.outward and self.euler == 2
                and self.radius_error <= REST_RADIUS_TOL and self.min_angle_deg > 0.0)


def mesh_quality(x0: np.ndarray, faces: np.ndarray) -> MeshQuality:
    """Conformity and shape of a rest mesh (a hanging node leaves a directed edge without its
    reverse, so ``closed_oriented`` fails)."""
    f = np.asarray(faces, np.int64)
    try:
        _, _, edges = connectivity(f)
        closed = len(edges) * 2 == 3 * len(f)  # no edge shared by more than two faces
    except ValueError:
        closed, edges = False, np.unique(np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1), axis=0)
    ang = _angles(x0, f)
    vol = np.einsum("ij,ij->i", x0[f[:, 0]], np.cross(x0[f[:, 1]], x0[f[:, 2]])).sum() / 6.0
    return MeshQuality(len(x0), len(f), len(edges), closed, closed and _fans(f, len(x0)), bool(vol > 0),
                       float(np.degrees(ang.min())), float(np.degrees(ang.max())),
                       float(np.abs(np.linalg.norm(x0, axis=1) - 1.0).max()))


def _angles(x, f):
    out = []
    for r in range(3):
        u = x[f[:, (r + 1) % 3]] - x[f[:, r]]
        w = x[f[:, (r + 2) % 3]] - x[f[:, r]]
        out.append(np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), np.einsum("ij,ij->i", u, w)))
    return np.stack(out, 1)


def _fans(f, n):
    """Each vertex's link (the map v_{r+1} -> v_{r+2} over its faces) is a single cycle."""
    src = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    dst = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    ctr = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    order = np.argsort(ctr, kind="stable")
    bounds = np.searchsorted(ctr[order], np.arange(n + 1))
    for v in range(n):
        idx = order[bounds[v]:bounds[v + 1]]
        nxt = dict(zip(src[idx].tolist(), dst[idx].tolist()))
        if not nxt or len(nxt) != len(idx) or set(nxt.values()) != set(nxt):
            return False
        start = next(iter(nxt))
        u, steps = nxt[start], 1
        while u != start:
            u, steps = nxt[u], steps + 1
        if steps != len(nxt):
            return False
    return True


# -- a state on the refined mesh, and when it is resolved ---------------------------------------

def refine_state(state, refinement: Refinement, lift: bool = False):
    """A DeflationState (solver/state.py) on the fine mesh (``state.mesh`` the fine AdaptiveMesh):
    its last two equilibria mapped over (``Refinement.positions``), the solver continuation dropped (state.restore_solver rebuilds
    it on the fine mesh); everything mesh-free kept."""
    x_prev = None if state.x_prev is None else refinement.positions(state.x_prev, lift)
    return replace(state.with_positions(refinement.positions(state.x_last, lift), x_prev), mesh=refinement.fine)


@dataclass(frozen=True)
class Resolution:
    """The resolution checks of a state (docs/refinement.md "Resolved"): no folded faces, hinge
    angles below the bound, and (given the state relaxed one refinement level up) the energy
    changing by < RESOLVED_ENERGY_REL and W not at all."""

    folded_edges: int
    max_hinge_deg: float
    hinge_bound_deg: float
    energy_change: float | None = None  # |E_fine - E| / |E|; None: no finer state given
    w: int | None = None
    w_fine: int | None = None

    @property
    def ok(self) -> bool:
        return (self.folded_edges == 0 and self.max_hinge_deg < self.hinge_bound_deg
                and self.energy_change is not None and self.energy_change < RESOLVED_ENERGY_REL
                and self.w is not None and self.w == self.w_fine)


def resolution(geometry: ReferenceGeometry, x: np.ndarray, energy: float, *, fine=None, winding=None,
               hinge_bound_deg: float = RESOLVED_HINGE_DEG) -> Resolution:
    """Pure check of a state ``x`` (energy ``energy``) on ``geometry``. ``fine``: (geometry, x,
    energy) of the same state relaxed one refinement level up; ``winding``: W of a state, called
    as winding(geometry, x) (from the caller: the fold counter lives in solver/observe.py).
    Without ``fine`` and ``winding`` the result is never ``ok`` (those criteria are not met)."""
    theta = hinge_angles(x, geometry.faces, geometry.opposite)
    out = dict(folded_edges=folded_edge_count(theta), max_hinge_deg=float(np.degrees(theta.max())),
               hinge_bound_deg=hinge_bound_deg)
    if fine is not None:
        g_f, x_f, e_f = fine
        out["energy_change"] = abs(e_f - energy) / abs(energy)
        if winding is not None:
            out["w"], out["w_fine"] = int(winding(geometry, x)), int(winding(g_f, x_f))
    return Resolution(**out)
