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
    ``n`` is an upper bound of the entries. Where the positional encoding would overflow
    (``n**k >= 2**62``: triangles of meshes past 1.66 M nodes) the keys number the distinct
    rows of this array only: to compare the rows of two arrays use :func:`joint_row_keys`.
    """
    return joint_row_keys(n, rows)[0]


def joint_row_keys(n: int, *arrays: np.ndarray) -> list[np.ndarray]:
    """int64 keys of the rows of several arrays on one numbering: rows with the same node set get the same key,
    in whichever array. Positional (``(s0·n + s1)·n + s2`` of the sorted row) where that fits in 62 bits, else
    the rank of the row among the distinct rows of all ``arrays`` (one lexicographic sort)."""
    rows = [np.sort(a, axis=1).astype(np.int64) for a in arrays]
    k = rows[0].shape[1]
    if float(n) ** k < 2**62:
        keys = []
        for s in rows:
            key = s[:, 0]
            for j in range(1, k):
                key = key * n + s[:, j]
            keys.append(key)
        return keys
    s = np.concatenate(rows)
    order = np.lexsort(s.T[::-1])
    ss = s[order]
    new = np.ones(len(s), dtype=bool)
    new[1:] = (ss[1:] != ss[:-1]).any(axis=1)
    rank = np.empty(len(s), dtype=np.int64)
    rank[order] = np.cumsum(new) - 1
    return np.split(rank, np.cumsum([len(r) for r in rows])[:-1])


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
    """Pairs of tetrahedra sharing a face: ``(faces (F,3), pairs (F,2))``.

    Faces are node triples in ascending order (unoriented).
    """
    n = int(tets.max()) + 1 if n_points is None else n_points
    keys = tet_face_keys(tets, n)
    positional = keys is not None  # else the keys would overflow: general row matching
    if not positional:
        keys = row_keys(all_tet_faces(tets).reshape(-1, 3), n)
    order = np.argsort(keys)  # equal keys end up adjacent; deterministic for a given input
    ks = keys[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    a, b = order[same], order[same + 1]
    if positional:
        k = ks[same]
        faces = np.stack([k // (n * n), (k // n) % n, k % n], axis=1)
    else:
        faces = np.sort(all_tet_faces(tets).reshape(-1, 3)[a], axis=1)
    return faces.astype(tets.dtype, copy=False), np.stack([a // 4, b // 4], axis=1)


def label_touch(tets: np.ndarray, tet_label: np.ndarray, n_points: int) -> np.ndarray:
    """(N, 2) boolean: does node i belong to a tet of label 0 / of label 1."""
    touched = np.zeros((n_points, 2), dtype=bool)
    for v in (0, 1):
        touched[tets[tet_label == v].reshape(-1), v] = True
    return touched


def label_interface(tets: np.ndarray, tet_label: np.ndarray, n_points: int,
                    exclude: np.ndarray | None = None, touched: np.ndarray | None = None) -> np.ndarray:
    """Faces (F, 3), node triples in ascending order, shared by a tet of label 0 and a tet of label 1.

    Faces with a node in ``exclude`` (boolean node mask, e.g. the epicardium) are left out;
    ``touched`` is :func:`label_touch` of the same labelling when the caller has it already.

    Only tets with at least three nodes touched by both labels can hold such a face,
    so the face matching runs on that thin band, not on the whole mesh.
    """
    if touched is None:
        touched = label_touch(tets, tet_label, n_points)
    both = touched.all(axis=1)
    band = np.flatnonzero(both[tets].sum(axis=1) >= 3)
    if len(band) == 0:
        return np.zeros((0, 3), dtype=tets.dtype)
    faces, pairs = interior_face_pairs(tets[band], n_points)
    lab = tet_label[band]
    faces = faces[lab[pairs[:, 0]] != lab[pairs[:, 1]]]
    return faces if exclude is None else faces[~exclude[faces].any(axis=1)]


def match_rows(query: np.ndarray, reference: np.ndarray, n: int) -> np.ndarray:
    """Index into ``reference`` of a row with the same node set as each ``query`` row, or -1."""
    if len(query) == 0 or len(reference) == 0:
        return np.full(len(query), -1, dtype=np.int64)
    keys, q = joint_row_keys(n, reference, query)
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    pos = np.minimum(np.searchsorted(ks, q), len(ks) - 1)
    return np.where(ks[pos] == q, order[pos], -1)


def find_faces(tets: np.ndarray, faces: np.ndarray, n_points: int) -> np.ndarray:
    """Index of a tetrahedron containing each face, or -1 where none does."""
    hit = match_rows(faces, all_tet_faces(tets).reshape(-1, 3), n_points)
    return np.where(hit >= 0, hit // 4, -1)


def tet_face_keys(tets: np.ndarray, n: int) -> np.ndarray | None:
    """(4·M,) int64 keys of the faces of :func:`all_tet_faces` (order-independent, as :func:`row_keys`), or None
    where ``n³`` would overflow. Each face's sorted triple comes from its minimum, maximum and sum (no sort)."""
    if float(n) ** 3 >= 2**62:
        return None
    t = tets.astype(np.int64)
    keys = np.empty((len(tets), 4), dtype=np.int64)
    for j, (a, b, c) in enumerate(TET_FACES):  # face j is opposite local vertex j
        x, y, z = t[:, a], t[:, b], t[:, c]
        lo = np.minimum(np.minimum(x, y), z)
        hi = np.maximum(np.maximum(x, y), z)
        keys[:, j] = (lo * n + (x + y + z - lo - hi)) * n + hi
    return keys.reshape(-1)


class TetFaces:
    """The 4·M faces of ``tets`` keyed and sorted once, for several lookups.

    :meth:`find` is :func:`find_faces`, :meth:`boundary` is :func:`boundary_faces`, with the same results.
    Only the keys are sorted (a value sort, 5–8x cheaper than the arg-sort of the keys). The boundary
    faces (keys seen once) are located once; a query is looked up among them first (tagged faces are
    boundary faces) and only the rest among all faces.
    """

    def __init__(self, tets: np.ndarray, n_points: int):
        self.n = int(n_points)
        self.tets = tets
        keys = tet_face_keys(tets, self.n)
        self.positional = keys is not None  # else the keys are ranks, and queries are keyed with all faces again
        self.keys = joint_row_keys(self.n, self.faces)[0] if keys is None else keys
        k = np.sort(self.keys)
        new = np.ones(len(k), dtype=bool)
        new[1:] = k[1:] != k[:-1]
        start = np.flatnonzero(new)
        counts = np.diff(np.append(start, len(k)))
        #: sorted keys of the boundary faces (those of exactly one tet)
        self.boundary_keys = k[start[counts == 1]]
        self._boundary: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def faces(self) -> np.ndarray:
        """(4·M, 3) all faces (:func:`all_tet_faces`), made on each access."""
        return all_tet_faces(self.tets).reshape(-1, 3)

    def _boundary_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(face index of each boundary face, ascending; the position of its key in boundary_keys)``."""
        if self._boundary is None:
            single = self.boundary_keys
            if len(single) == 0:
                self._boundary = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
            else:
                cand = self._candidates()
                pos = np.minimum(np.searchsorted(single, self.keys[cand]), len(single) - 1)
                hit = single[pos] == self.keys[cand]
                self._boundary = cand[hit], pos[hit]
        return self._boundary

    def _candidates(self) -> np.ndarray:
        """Ascending indices of the faces that can be boundary faces: all of them, or (positional keys) those whose
        three nodes are all nodes of boundary faces, so that only those are looked up (at 1.1 M tets 7 % of the faces,
        and 0.19 -> 0.05 s CPU)."""
        if not self.positional:
            return np.arange(len(self.keys))
        single, n = self.boundary_keys, self.n
        on = np.zeros(n, dtype=bool)
        on[single // (n * n)] = True
        on[(single // n) % n] = True
        on[single % n] = True
        b = on[self.tets]
        count = b[:, 0].view(np.uint8) + b[:, 1].view(np.uint8) + b[:, 2].view(np.uint8) + b[:, 3].view(np.uint8)
        # face j has the nodes other than j: all on the boundary if the tet has 4 there, or 3 and not node j
        return np.flatnonzero(((count == 4)[:, None] | ((count == 3)[:, None] & ~b)).ravel())

    def _first_face(self, table: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For sorted unique ``table``: ``(keys found, lowest face index with that key)`` among all faces' ``keys``."""
        pos = np.minimum(np.searchsorted(table, keys), len(table) - 1)
        hit = np.flatnonzero(table[pos] == keys)  # ascending face indices
        found, first = np.unique(keys[hit], return_index=True)
        return found, hit[first]

    def find(self, faces: np.ndarray) -> np.ndarray:
        """Index of a tetrahedron containing each of ``faces``, or -1 where none does (the lowest such tet)."""
        out = np.full(len(faces), -1, dtype=np.int64)
        if len(faces) == 0 or len(self.keys) == 0:
            return out
        if not self.positional:
            keys, q = joint_row_keys(self.n, self.faces, faces)
            found, face = self._first_face(np.unique(q), keys)
        else:
            q = row_keys(faces, self.n)
            single = self.boundary_keys
            sel, at = self._boundary_faces()
            if len(single):
                face_of = np.empty(len(single), dtype=np.int64)
                face_of[at] = sel
                pos = np.minimum(np.searchsorted(single, q), len(single) - 1)
                hit = single[pos] == q
                out[hit] = face_of[pos[hit]] // 4
                if hit.all():
                    return out
                q = np.where(hit, -1, q)  # the rest: interior faces, or no face
            found, face = self._first_face(np.unique(q[q >= 0]), self.keys)
        if len(found):
            pos = np.minimum(np.searchsorted(found, q), len(found) - 1)
            hit = found[pos] == q
            out[hit] = face[pos[hit]] // 4
        return out

    def boundary(self) -> tuple[np.ndarray, np.ndarray]:
        """``(faces, owner)`` of the faces that belong to exactly one tetrahedron (as :func:`boundary_faces`)."""
        sel, _ = self._boundary_faces()
        owner = sel // 4
        return self.tets[owner[:, None], TET_FACES[sel % 4]], owner

    def untagged(self, faces: np.ndarray) -> int:
        """How many boundary faces are none of ``faces`` (any orientation)."""
        if not self.positional:
            return int((match_rows(self.boundary()[0], faces, self.n) < 0).sum())
        if len(faces) == 0:
            return len(self.boundary_keys)
        q = np.sort(row_keys(faces, self.n))  # searched in ascending order: 10x faster than np.isin here
        pos = np.minimum(np.searchsorted(q, self.boundary_keys), len(q) - 1)
        return int((q[pos] != self.boundary_keys).sum())


def unique_edges(tets: np.ndarray) -> np.ndarray:
    """Unique undirected edges (E, 2), each sorted (i < j)."""
    e = np.sort(tets[:, TET_EDGES].reshape(-1, 2), axis=1)
    n = int(tets.max()) + 1
    key = e[:, 0].astype(np.int64) * n + e[:, 1]
    _, idx = np.unique(key, return_index=True)
    return e[idx]


#: height of a regular tetrahedron over its edge length (√(2/3)): a wall of thickness T meshed with edges h is
#: about T / (TET_HEIGHT · h) elements across
TET_HEIGHT = float(np.sqrt(2.0 / 3.0))


def elements_across(thickness, edge) -> np.ndarray:
    """Elements across a wall of ``thickness`` (mm) meshed with mean edge length ``edge`` (mm): T / (0.816 h)."""
    return np.asarray(thickness, dtype=np.float64) / (TET_HEIGHT * np.asarray(edge, dtype=np.float64))


def node_edge_lengths(mesh) -> np.ndarray:
    """(N,) mean length (mm) of the mesh edges at each node of a :class:`~otrbm.mesh.core.Mesh`."""
    e = unique_edges(mesh.tets)
    length = np.linalg.norm(mesh.points[e[:, 1]] - mesh.points[e[:, 0]], axis=1)
    total = np.bincount(e.ravel(), weights=np.repeat(length, 2), minlength=mesh.n_points)
    count = np.bincount(e.ravel(), minlength=mesh.n_points)
    return total / np.maximum(count, 1)


def node_adjacency(tets: np.ndarray, n_points: int) -> sp.csr_matrix:
    """Symmetric node–node adjacency (boolean CSR) of the tetrahedral mesh."""
    e = tets[:, TET_EDGES].reshape(-1, 2)
    a = sp.coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n_points, n_points))
    a = (a + a.T).tocsr()
    a.data[:] = 1
    return a


def tet_components(tets: np.ndarray, n_points: int) -> tuple[int, np.ndarray]:
    """Connected components of tetrahedra (joined through shared nodes).

    Returns ``(count, label per tet)``, labels numbered by their lowest node.
    The graph is the tet–node incidence itself (tet rows point to their four
    nodes), so building it needs no sort: linear time and memory.
    """
    k = len(tets)
    if k == 0:
        return 0, np.zeros(0, dtype=np.int64)
    idx = np.int32 if n_points + k < 2**31 - 1 else np.int64
    indptr = np.concatenate([np.zeros(n_points, dtype=idx), np.arange(0, 4 * k + 1, 4, dtype=idx)])
    g = sp.csr_matrix((np.ones(4 * k, dtype=np.int8), tets.reshape(-1).astype(idx), indptr),
                      shape=(n_points + k, n_points + k))
    ncomp, label = connected_components(g, directed=True, connection="weak")
    tet_label = label[n_points:]
    used = np.bincount(tet_label, minlength=ncomp) > 0
    remap = np.cumsum(used) - 1
    return int(used.sum()), remap[tet_label]


def without_islands(tet_label: np.ndarray, tets: np.ndarray, n_points: int) -> np.ndarray:
    """For a two-valued (0/1) tet labelling, keep the largest node-connected piece of each
    label; the tets of every smaller piece take the other label."""
    out = tet_label.copy()
    for v in (0, 1):
        idx = np.flatnonzero(out == v)
        if len(idx) == 0:
            continue
        ncomp, label = tet_components(tets[idx], n_points)
        if ncomp > 1:
            out[idx[label != np.argmax(np.bincount(label))]] = 1 - v
    return out


def face_components(faces: np.ndarray, n_points: int) -> tuple[int, np.ndarray]:
    """Connected components of triangles sharing an edge. Returns ``(count, label per face)``, labels numbered by
    their lowest face.

    The graph is the face–edge incidence itself (face rows point to their three edges, numbered after the
    faces), as in :func:`tet_components`: no face–face product (the three surfaces of the plausibility check,
    CPU time: 0.045 -> 0.028 s at 81 k nodes, 0.24 -> 0.21 s at 248 k).
    """
    k = len(faces)
    if k == 0:
        return 0, np.zeros(0, dtype=np.int64)
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    key = edges[:, 0].astype(np.int64) * n_points + edges[:, 1]
    unique, inv = np.unique(key, return_inverse=True)
    size = k + len(unique)
    indptr = np.concatenate([np.arange(0, 3 * k + 1, 3), np.full(len(unique), 3 * k)])
    g = sp.csr_matrix((np.ones(3 * k, dtype=np.int8), k + inv.reshape(-1), indptr), shape=(size, size))
    ncomp, label = connected_components(g, directed=True, connection="weak")
    return int(ncomp), label[:k]
