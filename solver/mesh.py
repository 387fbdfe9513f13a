"""Reference (rest) geometry: a triangulated sphere of radius R = 1, frozen once.

The rest mesh is an icosphere (trimesh): 10 * 4^k + 2 vertices, or any closed triangulation with
its vertices on the unit sphere (``reference_from_mesh``: a locally refined icosphere,
solver/refine.py). Every energy is measured against this mesh, so the rest sphere is exactly
stress-free (as the shell of Quilliet 2012, eq. (6)).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

ICOSPHERE_VERTICES = tuple(10 * 4**k + 2 for k in range(8))  # 12, 42, ..., 163842


def icosphere_subdivisions(vertices: int) -> int:
    """Subdivision level of the icosphere whose vertex count is nearest to ``vertices`` (log scale)."""
    if vertices < 12:
        raise ValueError(f"a sphere mesh needs at least 12 vertices, got {vertices}")
    counts = np.array(ICOSPHERE_VERTICES[:8], dtype=float)
    return int(np.argmin(np.abs(np.log(counts) - np.log(vertices))))


def default_vertices(fvk: float) -> int:
    """Mesh from fvk: the elastic length R fvk^(-1/4) must span >= ~2.5 edges.

    10,242 vertices (edge 0.038 R) up to fvk ~ 1e5, 40,962 (edge 0.019 R) beyond.
    """
    return 10242 if fvk <= 1.2e5 else 40962


def icosphere(vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere with outward (counter-clockwise) faces: (positions (N,3), faces (F,3))."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=icosphere_subdivisions(vertices), radius=1.0)
    x = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    # Orientation check: signed volume must be positive with outward normals.
    if np.einsum("ij,ij->i", x[f[:, 0]], np.cross(x[f[:, 1]], x[f[:, 2]])).sum() < 0:
        f = f[:, ::-1].copy()
    return x, f


def _opposite_vertices(faces: np.ndarray) -> np.ndarray:
    """For each face f and local vertex i, the vertex of the neighbour face across the edge
    opposite i, i.e. across edge (v[i+1], v[i+2]). Closed manifold meshes only."""
    F = len(faces)
    # Directed half-edge (a -> b) of face f, local i (opposite vertex of the edge).
    a = np.concatenate([faces[:, (i + 1) % 3] for i in range(3)])
    b = np.concatenate([faces[:, (i + 2) % 3] for i in range(3)])
    opp = np.concatenate([faces[:, i] for i in range(3)])
    n = faces.max() + 1
    key = a * n + b
    rkey = b * n + a
    order = np.argsort(key)
    pos = np.searchsorted(key[order], rkey)
    if np.any(pos >= len(key)) or np.any(key[order][np.minimum(pos, len(key) - 1)] != rkey):
        raise ValueError("mesh is not a closed, consistently oriented manifold")
    y = opp[order[pos]]
    return y.reshape(3, F).T.copy()


@dataclass(frozen=True, eq=False)
class ReferenceGeometry:
    """Frozen rest geometry and the connectivity every energy needs.

    Attributes
    ----------
    x0 : (N, 3) rest positions on the unit sphere.
    faces : (F, 3) outward-oriented triangles.
    opposite : (F, 3) vertex across the edge opposite local vertex i (bending stencil).
    stencil : (F, 6) = faces | opposite: the 6 vertices a face's bending energy depends on.
    edges : (E, 2) unique undirected edges.
    """

    x0: np.ndarray
    faces: np.ndarray
    opposite: np.ndarray
    stencil: np.ndarray
    edges: np.ndarray

    # Fixed sparse pattern of the Hessian (union of the 6-vertex face stencils), CSC: computed on
    # first use (seconds at 10,242 vertices), since energies alone (observe, convergence checks)
    # need only the connectivity.
    @functools.cached_property
    def _hess_pattern(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return hessian_pattern(self.stencil, self.n_vertices)

    @property
    def hess_indptr(self) -> np.ndarray:
        return self._hess_pattern[0]

    @property
    def hess_indices(self) -> np.ndarray:
        return self._hess_pattern[1]

    @property
    def hess_scatter(self) -> np.ndarray:
        """(F*18*18,) position of each face-stencil Hessian entry in the CSC data."""
        return self._hess_pattern[2]

    @property
    def n_vertices(self) -> int:
        return len(self.x0)

    @property
    def n_dof(self) -> int:
        return 3 * len(self.x0)

    @property
    def mean_edge_length(self) -> float:
        d = self.x0[self.edges[:, 0]] - self.x0[self.edges[:, 1]]
        return float(np.linalg.norm(d, axis=1).mean())

    def vertex_areas(self, x: np.ndarray | None = None) -> np.ndarray:
        """Barycentric vertex areas (1/3 of adjacent faces), for force densities."""
        return barycentric_vertex_areas(self.x0 if x is None else x, self.faces)


def face_areas(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of each triangle of ``faces`` at positions ``x``."""
    f = np.asarray(faces)
    return 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1)


def barycentric_vertex_areas(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each vertex's barycentric area: a third of the area of every face it belongs to."""
    f = np.asarray(faces)
    return np.bincount(f.ravel(), weights=np.repeat(face_areas(x, f) / 3.0, 3), minlength=len(x))


def connectivity(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(opposite, stencil, edges) of a closed, consistently oriented triangle mesh (see
    :class:`ReferenceGeometry`); ValueError for any other mesh."""
    faces = np.asarray(faces, dtype=np.int64)
    opposite = _opposite_vertices(faces)
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return opposite, np.hstack([faces, opposite]), np.unique(e, axis=0)


#: Largest | |x0| - 1 | of a rest vertex: the rest shell is the unit sphere (Quilliet 2012, eq. (6):
#: the stress-free state is a sphere of radius R = 1); a refinement puts its new vertices there exactly.
REST_RADIUS_TOL = 1e-12


def build_reference(vertices: int) -> ReferenceGeometry:
    """Icosphere with the nearest available vertex count, and its Hessian pattern."""
    return reference_from_mesh(*icosphere(vertices))


def reference_from_mesh(x0: np.ndarray, faces: np.ndarray) -> ReferenceGeometry:
    """Rest geometry of any closed, outward-oriented triangulation whose vertices lie on the unit
    sphere (an icosphere, or a locally refined one: solver/refine.py): connectivity and the fixed
    Hessian pattern (union of the 6-vertex face stencils). ValueError for a vertex off the sphere,
    an open, non-manifold or inward-oriented mesh."""
    x0 = np.asarray(x0, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    off = np.abs(np.linalg.norm(x0, axis=1) - 1.0).max()
    if off > REST_RADIUS_TOL:
        raise ValueError(f"rest vertices must lie on the unit sphere (largest | |x0| - 1 | = {off:.3g})")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(x0):
        raise ValueError("faces must be (F, 3) indices of the rest vertices")
    if np.einsum("ij,ij->i", x0[faces[:, 0]], np.cross(x0[faces[:, 1]], x0[faces[:, 2]])).sum() <= 0:
        raise ValueError("faces must be oriented outward (positive enclosed volume)")
    opposite, stencil, edges = connectivity(faces)
    return ReferenceGeometry(x0=x0, faces=faces, opposite=opposite, stencil=stencil, edges=edges)


def hessian_pattern(stencil: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSC (indptr, indices) of the union of the 6-vertex face stencils' (18, 18) blocks, and the
    position in the CSC data of every block entry (F*18*18,), face-major."""
    F = len(stencil)
    dof = (3 * stencil[:, :, None] + np.arange(3)[None, None, :]).reshape(F, 18)
    rows = np.repeat(dof, 18, axis=1).ravel()
    cols = np.tile(dof, (1, 18)).ravel()
    n = 3 * n_vertices
    key = cols.astype(np.int64) * n + rows  # CSC order: by column, then row
    uniq, scatter = np.unique(key, return_inverse=True)
    ucol = uniq // n
    urow = uniq % n
    indptr = np.searchsorted(ucol, np.arange(n + 1)).astype(np.int64)
    return indptr, urow.astype(np.int64), scatter.astype(np.int64)


def hinge_angles(x: np.ndarray, faces: np.ndarray, opposite: np.ndarray) -> np.ndarray:
    """Dihedral angle theta (radians) between each face and its neighbour across the edge opposite
    local vertex i, (F, 3): 0 for coplanar faces, pi for a pair folded flat onto itself. Every
    edge appears twice (once from each face). The midedge bending energy depends on theta through
    s = h sin(theta / 2) (energy/bending.py), which saturates at pi, where the midedge normal
    (the normalised mean of the two face normals) is undefined: a fold of the mesh costs bounded
    energy, and a pair driven to theta = pi makes the Newton system singular (docs/solver.md)."""
    n = np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    theta = np.empty(faces.shape, dtype=float)
    for i in range(3):
        a, b, y = faces[:, (i + 1) % 3], faces[:, (i + 2) % 3], opposite[:, i]
        m = np.cross(x[a] - x[b], x[y] - x[b])  # the neighbour (b, a, y), same orientation
        m /= np.linalg.norm(m, axis=1)[:, None]
        theta[:, i] = np.arccos(np.clip(np.einsum("ij,ij->i", n, m), -1.0, 1.0))
    return theta


def folded_edge_count(theta: np.ndarray) -> int:
    """Edges whose two faces are folded past 90 deg onto each other, from :func:`hinge_angles`
    (each edge appears twice there)."""
    return int(np.count_nonzero(theta > np.pi / 2)) // 2


def gauge_dofs(x0: np.ndarray) -> np.ndarray:
    """Six DOFs whose fixing removes the rigid motions (a gauge choice, not a load):
    all of vertex a (north pole), x and y of vertex b (south pole), y of vertex c (on the
    equator, largest x). Equilibria and their stability are those of the free shell."""
    a = int(np.argmax(x0[:, 2]))
    b = int(np.argmin(x0[:, 2]))
    c = int(np.argmax(x0[:, 0] - 10.0 * np.abs(x0[:, 2])))
    return np.array([3 * a, 3 * a + 1, 3 * a + 2, 3 * b, 3 * b + 1, 3 * c + 1], dtype=np.int64)


def axis_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit axis and two unit vectors completing a right-handed orthonormal frame with it."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return axis, e1, np.cross(axis, e1)


def perturb(x: np.ndarray, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """Seeded symmetry-breaking perturbation: independent radial displacements of each vertex,
    uniform in [-amplitude, amplitude] (in units of R), applied to the initial (not the rest)
    positions. Mimics the small imperfections of real shells; the rest mesh stays a sphere."""
    r = np.linalg.norm(x, axis=1, keepdims=True)
    return x * (1.0 + amplitude * rng.uniform(-1.0, 1.0, size=(len(x), 1)) / r)


def prolong(x_coarse: np.ndarray, coarse: ReferenceGeometry, fine: ReferenceGeometry) -> np.ndarray:
    """Positions on a finer icosphere from positions on a coarser one of the same family.

    trimesh's icosphere is nested: level k + 1 keeps the vertices of level k first and appends
    the (re-projected) edge midpoints. A new fine vertex takes the midpoint of the deformed coarse
    edge whose rest midpoint it is (found by its two nearest coarse rest vertices, at e/2 while
    any other lies beyond 0.87 e); repeated for several levels. Used to carry a coarse
    equilibrium onto the fine mesh as a Newton start (the chord midpoints cost a strain of
    order (e / 2R)^2, relaxed in a few iterations)."""
    from scipy.spatial import cKDTree

    nc, nf = len(coarse.x0), len(fine.x0)
    if nf < nc or not np.allclose(fine.x0[:nc], coarse.x0, atol=1e-12):
        raise ValueError(f"the {nf}-vertex icosphere does not refine the {nc}-vertex one")
    x = np.asarray(x_coarse, float)
    rest = coarse.x0
    while len(x) < nf:
        n = len(x)
        n_next = 4 * (n - 2) + 2
        _, ab = cKDTree(rest).query(fine.x0[n:n_next], k=2)
        x = np.vstack([x, 0.5 * (x[ab[:, 0]] + x[ab[:, 1]])])
        rest = fine.x0[:n_next]
    return x
