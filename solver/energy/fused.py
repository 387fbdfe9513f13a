"""The Koiter shell's derivatives in one pass over the faces, written straight into the Hessians'
fixed CSC data (Quilliet 2012, eq. (6): stretching + midedge Koiter bending; and the enclosed
volume the pressure multiplies).

Per face f with stencil (v0, v1, v2, y0, y1, y2) one pass computes the stretching terms
(stretching.face_terms), the three hinge scalars with their derivatives (_hinge_kernels) and the
face's bending terms (bending.assemble_face), the volume terms (volume.face_terms), and adds the
18 x 18 local Hessian into the global CSC data through a block map (BlockMap): the (a, b) vertex
block's entry (r, c) lies at ``base[f, a, b] + c * stride[v_b] + r``, because the pattern is a
union of whole 3 x 3 vertex blocks, so the three columns of a vertex share one row set. No
per-face arrays are stored and no COO triplets are sorted.

The helpers are inlined into this module's compiled kernel, and numba's cache of it is keyed on
this file alone: after editing stretching.face_terms, bending.assemble_face, volume.face_terms or
_hinge_kernels, the cached kernel is stale until this file changes (touch it);
tests/solver/test_energy.py compares it with the per-term path, which catches a stale cache.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np

from ._hinge_kernels import _hinge, _hinge_gradient, _scratch
from .bending import _DOF, _SLOTS, _form, assemble_face
from .stretching import _HA
from .stretching import face_terms as stretch_face
from .volume import face_terms as volume_face

#: How close two assemblies of the same sums must be, max |a - b| / max |b| (a different order
#: of the same floating-point additions; the tests and benchmarks/bench_derivatives.py).
EQUAL_TO_ROUNDING = 1e-12
#: Fewest faces per slab: a slab must outweigh its thread's start (10,242 vertices = 20,480 faces).
FACES_PER_SLAB = 4096


@dataclass(frozen=True, eq=False)
class BlockMap:
    """Where each face-stencil vertex block lands in a CSC pattern of whole 3 x 3 vertex blocks,
    and the order of the faces in the pass.

    base : (F, 6, 6) data position of entry (row 3 v_a, column 3 v_b), v = the face's stencil.
    stride : (N,) entries per column of vertex j (the same for its three columns).
    order, cuts : the faces by slab, order[cuts[j]:cuts[j + 1]] slab j, the last range the band.
        The rest sphere is cut at height quantiles into slabs of as many vertices; a face whose
        six stencil vertices all lie in slab j belongs to it, any other to the band. Two slabs'
        faces share no vertex, so they add into disjoint entries and may run on threads at once
        into the same arrays; the band follows. Each entry is summed in the same order whatever
        the thread count: the results do not depend on it.
    """

    base: np.ndarray
    stride: np.ndarray
    order: np.ndarray
    cuts: np.ndarray


def block_pattern(stencil: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """CSC (indptr, indices) of the union of the face stencils' (18, 18) blocks over 3 N DOFs, the
    same arrays as mesh.hessian_pattern's, from the F * 36 vertex pairs instead of the F * 324
    entries: column 3 j + c holds rows 3 i + r for every vertex i sharing a stencil with j."""
    N = n_vertices
    v = stencil.astype(np.int64)
    pairs = np.unique((v[:, None, :] * N + v[:, :, None]).ravel())  # column vertex * N + row vertex
    col_vertex, row_vertex = pairs // N, pairs % N
    start = np.searchsorted(col_vertex, np.arange(N + 1))  # vertex j's rows: pairs[start[j]:start[j + 1]]
    rows3 = (3 * row_vertex[:, None] + np.arange(3)).ravel()
    lengths = np.repeat(3 * np.diff(start), 3)  # every column of vertex j: 3 rows per row vertex
    indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    col = np.repeat(np.arange(3 * N, dtype=np.int64), lengths)
    indices = rows3[3 * start[col // 3] + np.arange(len(col)) - indptr[col]]
    return indptr, indices


def slab_order(x0: np.ndarray, stencil: np.ndarray, slabs: int) -> tuple[np.ndarray, np.ndarray]:
    """(order, cuts) of BlockMap for ``slabs`` slabs of the rest positions x0 (N, 3)."""
    z = x0[:, 2]
    edges = np.quantile(z, np.arange(1, slabs) / slabs)
    slab = np.searchsorted(edges, z)[stencil]  # (F, 6)
    face_slab = np.where((slab == slab[:, :1]).all(axis=1), slab[:, 0], slabs)
    order = np.argsort(face_slab, kind="stable")
    cuts = np.searchsorted(face_slab[order], np.arange(slabs + 2))
    return order.astype(np.int64), cuts.astype(np.int64)


def block_map(stencil: np.ndarray, indptr: np.ndarray, indices: np.ndarray, x0: np.ndarray,
              slabs: int | None = None) -> BlockMap:
    """The BlockMap of ``stencil`` (F, 6) in the CSC pattern (indptr, indices) of 3N columns,
    found by binary search on the pattern's (column, row) keys, with ``slabs`` slabs of the rest
    positions x0 (default numba's largest thread count, at most one per FACES_PER_SLAB faces);
    ValueError when a stencil block is missing or a vertex's three columns differ in length."""
    n = len(indptr) - 1
    counts = np.diff(indptr)
    if n % 3 or np.any(counts[0::3] != counts[1::3]) or np.any(counts[0::3] != counts[2::3]):
        raise ValueError("the pattern is not made of whole 3 x 3 vertex blocks")
    keys = np.repeat(np.arange(n, dtype=np.int64), counts) * n + indices
    dof = 3 * stencil.astype(np.int64)
    want = dof[:, None, :] * n + dof[:, :, None]  # [f, a, b]: row 3 v_a, column 3 v_b
    base = np.searchsorted(keys, want)
    if np.any(base >= len(keys)) or np.any(keys[np.minimum(base, len(keys) - 1)] != want):
        raise ValueError("a face stencil's vertex block is not in the pattern")
    if slabs is None:
        slabs = max(1, min(numba.config.NUMBA_NUM_THREADS, len(stencil) // FACES_PER_SLAB))
    order, cuts = slab_order(x0, stencil, slabs)
    return BlockMap(base=base, stride=np.ascontiguousarray(counts[0::3]), order=order, cuts=cuts)


@numba.njit(cache=True, nogil=True)
def _faces(x, stencil, order, lo, hi, alpha0, C, s0, K, form, base, stride, hessian, gE, gV, hE, hV):
    """Faces order[lo:hi]: returns (E_stretch, E_bend, V) and adds the faces' gradients into gE, gV
    (3N,) and, if ``hessian``, their Hessians into the CSC data hE, hV."""
    X, Xh, ds, sigma = np.empty(18), np.empty((3, 12)), np.empty(3), np.empty(3)
    gs, hs = np.empty((3, 12)), np.zeros((3, 12, 12))
    g9, H9, J, CJ = np.empty(9), np.empty((9, 9)), np.empty((3, 9)), np.empty((3, 9))
    gv, Hv, gl, Hl = np.empty(9), np.empty((9, 9)), np.empty(18), np.empty((18, 18))
    G, KG, sc, z = np.empty((3, 18)), np.empty((3, 18)), _scratch(), np.empty((4, 3))
    e_s = e_b = vol = 0.0
    for t in range(lo, hi):
        f = order[t]
        for a in range(6):
            for c in range(3):
                X[3 * a + c] = x[stencil[f, a], c]
        e_s += stretch_face(X, alpha0[f], C[f], _HA, g9, H9, hessian, J, CJ)
        for i in range(3):
            for k in range(4):
                for c in range(3):
                    Xh[i, 3 * k + c] = X[3 * _SLOTS[i, k] + c]
            if hessian:
                s = _hinge(Xh[i], form, gs[i], hs[i], sc)
            else:
                s = _hinge_gradient(Xh[i], form, gs[i], z[0], z[1], z[2], z[3])
            ds[i] = s - s0[f, i]
        for i in range(3):
            sigma[i] = K[f, i, 0] * ds[0] + K[f, i, 1] * ds[1] + K[f, i, 2] * ds[2]
        e_b += 0.5 * (ds[0] * sigma[0] + ds[1] * sigma[1] + ds[2] * sigma[2])
        assemble_face(K[f], sigma, gs, hs, _DOF, hessian, G, KG, gl, Hl)
        vol += volume_face(X, gv, Hv, hessian)
        for u in range(9):
            gl[u] += g9[u]
        for a in range(6):
            for c in range(3):
                gE[3 * stencil[f, a] + c] += gl[3 * a + c]
        for a in range(3):
            for c in range(3):
                gV[3 * stencil[f, a] + c] += gv[3 * a + c]
        if hessian:
            for u in range(9):
                for w in range(9):
                    Hl[u, w] += H9[u, w]
            _add_blocks(Hl, 6, base[f], stride, stencil[f], hE)
            _add_blocks(Hv, 3, base[f], stride, stencil[f], hV)
    return e_s, e_b, vol


@numba.njit(cache=True, nogil=True, inline="always")
def _add_blocks(H, m, base, stride, verts, data):
    """data[block (a, b) entry (r, c)] += H[3a + r, 3b + c] for the first m stencil vertices."""
    for a in range(m):
        for b in range(m):
            p0 = base[a, b]
            st = stride[verts[b]]
            for c in range(3):
                p = p0 + c * st
                for r in range(3):
                    data[p + r] += H[3 * a + r, 3 * b + c]


def shell_derivatives(x, stencil, alpha0, C, s0, K, hinge, blocks: BlockMap, nnz, *, hessian=True,
                      threads=None):
    """(E_stretch + E_bend, gE (3N,), V, gV (3N,), hE, hV) with hE, hV the CSC data (nnz,) of the
    energy's and the volume's Hessians (None without ``hessian``). The slabs of ``blocks`` run on
    ``threads`` threads (default numba's thread count), then the band."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    m = nnz if hessian else 0
    out = (np.zeros(x.size), np.zeros(x.size), np.zeros(m), np.zeros(m))
    form, cuts = _form(hinge), blocks.cuts

    def run(j):
        return _faces(x, stencil, blocks.order, cuts[j], cuts[j + 1], alpha0, C, s0, K, form,
                      blocks.base, blocks.stride, hessian, *out)

    slabs = len(cuts) - 2
    k = min(threads or numba.get_num_threads(), slabs)
    if k > 1:
        with ThreadPoolExecutor(k) as ex:
            sums = list(ex.map(run, range(slabs)))
    else:
        sums = [run(j) for j in range(slabs)]
    sums.append(run(slabs))
    e_s, e_b, vol = (sum(t) for t in zip(*sums))
    gE, gV, hE, hV = out
    return e_s + e_b, gE, vol, gV, (hE if hessian else None), (hV if hessian else None)
