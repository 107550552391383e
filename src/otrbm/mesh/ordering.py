"""Node orderings for memory locality: a numbering in which neighbouring nodes have nearby indices.

Meshers number nodes in the order they create them: on gmsh's biventricles a node's neighbours lie
13 600 indices away on average (81 k nodes), so a sparse product gathers its vector from all over
memory. otrbm's own meshes come out in a local order (gmsh's reverse Cuthill–McKee,
:func:`otrbm.io.gmsh.renumber_for_locality`; midpoints next to their edge in uniform refinement) with their
tets sorted by their first node (:func:`by_first_node`); the EP engines renumber inside and give results
back in the mesh's numbering:

* :func:`bandwidth_order` — reverse Cuthill–McKee on a sparse matrix's graph (scipy): small bandwidth,
  best for matrix–vector products (the monodomain's stiffness product: 1.0–1.1 → 0.64–0.71 ms per
  product at 81 k nodes, against 0.77–0.81 ms for the Morton order);
* :func:`morton_order` — nodes along a Z-order curve of their coordinates, tets by their first node:
  needs no graph, suits the eikonal's walks over the tet incidence.

A permutation ``perm`` lists the old index of each new node; :func:`inverse` gives ``rank`` with
``rank[old] = new``. Values ``x`` in the new numbering return to the mesh's as ``x[rank]``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee


def inverse(perm: np.ndarray) -> np.ndarray:
    """``rank`` with ``rank[perm[j]] = j`` (int64)."""
    rank = np.empty(len(perm), dtype=np.int64)
    rank[perm] = np.arange(len(perm))
    return rank


def bandwidth_order(A: sp.csr_matrix) -> np.ndarray:
    """Reverse Cuthill–McKee order (int64 ``perm``) of the symmetric sparse pattern of ``A``."""
    A = sp.csr_matrix(A)
    if A.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    return reverse_cuthill_mckee(A, symmetric_mode=True).astype(np.int64)


def permute_symmetric(A: sp.csr_matrix, perm: np.ndarray) -> sp.csr_matrix:
    """``P A Pᵀ`` (entry ``(i, j)`` of the result is ``A[perm[i], perm[j]]``), CSR with sorted indices.

    The entries are ``A``'s own values, moved: no arithmetic.
    """
    rows = sp.csr_matrix(A)[perm]  # the rows in the new order
    index = rows.indices.dtype
    out = sp.csr_matrix((rows.data, inverse(perm).astype(index)[rows.indices], rows.indptr), shape=rows.shape)
    out.sort_indices()  # the renamed columns, sorted within each row (with their values)
    return out


def by_first_node(tets: np.ndarray) -> np.ndarray:
    """``tets`` sorted (stably) by their smallest node index: per-tet passes then read nearby nodes."""
    return tets[np.argsort(tets.min(axis=1), kind="stable")] if len(tets) else tets


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """The 21 low bits of ``x`` (uint64) spread to every third bit (for a 3-d Morton code)."""
    x = x & 0x1FFFFF
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def morton_order(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nodes along a Morton (Z-order) curve, tets by their first node in it.

    Returns ``perm`` (N,), the old node index of each new one, and ``tord`` (M,), the old tet index of each new one.
    """
    lo = points.min(axis=0) if len(points) else np.zeros(3)
    span = max(float(np.ptp(points, axis=0).max()) if len(points) else 0.0, 1e-300)
    q = ((points - lo) * ((2**21 - 1) / span)).astype(np.uint64)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))
    perm = np.argsort(code, kind="stable")
    rank = inverse(perm)
    tord = np.argsort(rank[tets].min(axis=1)) if len(tets) else np.zeros(0, dtype=np.int64)
    return perm, tord
