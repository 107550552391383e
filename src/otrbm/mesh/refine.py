"""Uniform (red) refinement of a labelled tetrahedral mesh: every tet into 8, every face into 4.

New nodes are edge midpoints (on curved boundaries they lie on the chord). Tags,
point sets and face data are carried over; point data is interpolated linearly
(midpoint = mean of the edge ends); per-tet data is copied to the children.
Numbering: each midpoint comes right after its edge's lower end, and the tets are sorted
by their first node, so a mesh local in memory stays so (:mod:`otrbm.mesh.ordering`).
Used for convergence studies and to build large benchmark meshes.
"""

from __future__ import annotations

import numpy as np

from .core import Mesh, signed_volumes
from .ordering import inverse
from .topology import TET_EDGES

# child tets in terms of local indices 0..3 (vertices) and 4..9 (midpoints of TET_EDGES order:
# 01, 02, 03, 12, 13, 23): four corners, then the octahedron split along the 02-13 diagonal
_CHILDREN = np.array([
    [0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3],
    [5, 8, 4, 7], [5, 8, 7, 9], [5, 8, 9, 6], [5, 8, 6, 4],
])
_FACE_EDGES = np.array([[0, 1], [1, 2], [2, 0]])
# child faces in terms of 0..2 (vertices) and 3..5 (midpoints of 01, 12, 20), orientation kept
_FACE_CHILDREN = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])


def refine_uniform(mesh: Mesh) -> Mesh:
    """One level of red refinement (8× tets, ~8× nodes)."""
    n = mesh.n_points
    e = np.sort(mesh.tets[:, TET_EDGES].reshape(-1, 2), axis=1)
    key = e[:, 0].astype(np.int64) * n + e[:, 1]
    uniq, inv = np.unique(key, return_inverse=True)
    ends = np.stack([uniq // n, uniq % n], axis=1)
    mid_index = n + inv.reshape(-1, 6)
    points = np.concatenate([mesh.points, 0.5 * (mesh.points[ends[:, 0]] + mesh.points[ends[:, 1]])])
    local = np.concatenate([mesh.tets, mid_index], axis=1)  # (M, 10)
    tets = local[:, _CHILDREN].reshape(-1, 4)
    neg = signed_volumes(points, tets) < 0
    tets[neg, 2], tets[neg, 3] = tets[neg, 3], tets[neg, 2].copy()

    def midpoint(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        return n + np.searchsorted(uniq, lo.astype(np.int64) * n + hi)

    f = mesh.faces
    fm = np.stack([midpoint(f[:, i], f[:, j]) for i, j in _FACE_EDGES], axis=1)
    flocal = np.concatenate([f, fm], axis=1)
    faces = flocal[:, _FACE_CHILDREN].reshape(-1, 3)
    # the numbering: every node after the old nodes up to its edge's lower end (midpoints carry that end)
    perm = np.argsort(np.concatenate([np.arange(n), ends[:, 0]]), kind="stable")
    rank = inverse(perm)
    tets = rank[tets]
    tord = np.argsort(tets.min(axis=1), kind="stable")
    point_data = {}
    for name, v in mesh.point_data.items():
        if np.issubdtype(v.dtype, np.floating):
            point_data[name] = np.concatenate([v, 0.5 * (v[ends[:, 0]] + v[ends[:, 1]])])[perm]
    return Mesh(
        points=points[perm],
        tets=tets[tord],
        faces=rank[faces],
        face_tags=np.repeat(mesh.face_tags, 4),
        tags=dict(mesh.tags),
        point_sets={k: rank[v] for k, v in mesh.point_sets.items()},
        point_data=point_data,
        cell_data={k: np.repeat(v, 8, axis=0)[tord] for k, v in mesh.cell_data.items()},
        face_data={k: np.repeat(v, 4, axis=0) for k, v in mesh.face_data.items()},
    )
