"""Vectorised mesh topology: tetrahedron faces, boundary, edges, components.

All functions are pure, take integer connectivity arrays and never loop over
elements in Python.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

#: local vertex triples of the four faces of a tetrahedron (face i is opposite vertex i),
#: ordered so that the face normal points away from the opposite vertex for a
#: positively oriented tet (det[x1-x0, x2-x0, x3-x0] > 0).
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def row_keys(rows: np.ndarray, n: int) -> np.ndarray:
    """Unique int64 key per row of sorted small-int rows (order-independent).

    Rows are sorted along axis 1 first, so a face and its reversal get the same key.
    ``n`` is an upper bound of the entries. Falls back to ``np.unique`` for very
    large ``n`` where the positional encoding would overflow.
    """
    s = np.sort(rows, axis=1).astype(np.int64)
    k = s.shape[1]
    if float(n) ** k < 2**62:
        key = s[:, 0]
        for j in range(1, k):
            key = key * n + s[:, j]
        return key
    _, inv = np.unique(s, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def all_tet_faces(tets: np.ndarray) -> np.ndarray:
    """All 4·M oriented faces, shape (M, 4, 3); face i of a tet is opposite its vertex i."""
    return tets[:, TET_FACES]


def boundary_faces(tets: np.ndarray, n_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Faces that belong to exactly one tetrahedron.

    Returns ``(faces, owner)``: (K, 3) outward-oriented triangles (for positively
    oriented tets) and the index of the tet each belongs to.
    """
    n = int(tets.max()) + 1 if n_points is None else n_points
    faces = all_tet_faces(tets).reshape(-1, 3)
    keys = row_keys(faces, n)
    _, first, counts = np.unique(keys, return_index=True, return_counts=True)
    sel = first[counts == 1]
    sel.sort()
    return faces[sel], sel // 4


def interior_face_pairs(tets: np.ndarray, n_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of tetrahedra sharing a face: ``(faces (F,3), pairs (F,2))``."""
    n = int(tets.max()) + 1 if n_points is None else n_points
    faces = all_tet_faces(tets).reshape(-1, 3)
    keys = row_keys(faces, n)
    order = np.argsort(keys)  # equal keys end up adjacent; deterministic for a given input
    ks = keys[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    a, b = order[same], order[same + 1]
    return faces[a], np.stack([a // 4, b // 4], axis=1)


def match_rows(query: np.ndarray, reference: np.ndarray, n: int) -> np.ndarray:
    """Index into ``reference`` of a row with the same node set as each ``query`` row, or -1."""
    if len(query) == 0 or len(reference) == 0:
        return np.full(len(query), -1, dtype=np.int64)
    keys = row_keys(reference, n)
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    q = row_keys(query, n)
    pos = np.minimum(np.searchsorted(ks, q), len(ks) - 1)
    return np.where(ks[pos] == q, order[pos], -1)


def find_faces(tets: np.ndarray, faces: np.ndarray, n_points: int) -> np.ndarray:
    """Index of a tetrahedron containing each face, or -1 where none does."""
    hit = match_rows(faces, all_tet_faces(tets).reshape(-1, 3), n_points)
    return np.where(hit >= 0, hit // 4, -1)


def unique_edges(tets: np.ndarray) -> np.ndarray:
    """Unique undirected edges (E, 2), each sorted (i < j)."""
    e = np.sort(tets[:, TET_EDGES].reshape(-1, 2), axis=1)
    n = int(tets.max()) + 1
    key = e[:, 0].astype(np.int64) * n + e[:, 1]
    _, idx = np.unique(key, return_index=True)
    return e[idx]


def node_adjacency(tets: np.ndarray, n_points: int) -> sp.csr_matrix:
    """Symmetric node–node adjacency (boolean CSR) of the tetrahedral mesh."""
    e = tets[:, TET_EDGES].reshape(-1, 2)
    a = sp.coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n_points, n_points))
    a = (a + a.T).tocsr()
    a.data[:] = 1
    return a


def tet_components(tets: np.ndarray, n_points: int) -> tuple[int, np.ndarray]:
    """Connected components of tetrahedra (joined through shared nodes).

    Returns ``(count, label per tet)``.
    """
    ncomp, node_label = connected_components(node_adjacency(tets, n_points), directed=False)
    tet_label = node_label[tets[:, 0]]
    used = np.unique(tet_label)
    remap = np.full(ncomp, -1)
    remap[used] = np.arange(len(used))
    return len(used), remap[tet_label]


def face_components(faces: np.ndarray, n_points: int) -> tuple[int, np.ndarray]:
    """Connected components of triangles sharing an edge. Returns ``(count, label per face)``."""
    k = len(faces)
    if k == 0:
        return 0, np.zeros(0, dtype=np.int64)
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    key = edges[:, 0].astype(np.int64) * n_points + edges[:, 1]
    _, inv = np.unique(key, return_inverse=True)
    fid = np.repeat(np.arange(k), 3)
    inc = sp.csr_matrix((np.ones(3 * k, dtype=np.int8), (fid, inv.reshape(-1))))
    adj = inc @ inc.T
    return connected_components(adj, directed=False)
