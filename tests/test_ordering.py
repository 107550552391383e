"""Node orderings for memory locality (otrbm.mesh.ordering) and the solvers that renumber inside."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from otrbm.fields.laplace import stiffness
from otrbm.mesh.ordering import bandwidth_order, inverse, morton_order, permute_symmetric
from otrbm.mesh.topology import TET_EDGES
from otrbm.meshing.shapes import box


def _shuffled_box():
    m = box((8, 6, 5), (8.0, 6.0, 5.0))
    perm = np.random.default_rng(3).permutation(m.n_points)
    rank = inverse(perm)
    return m.points[perm], rank[m.tets]


def _mean_distance(K: sp.csr_matrix) -> float:
    rows = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr))
    return float(np.abs(rows - K.indices).mean())


def test_inverse_and_symmetric_permutation_move_entries_without_arithmetic():
    points, tets = _shuffled_box()
    K = stiffness(points, tets)
    perm = bandwidth_order(K)
    assert np.array_equal(np.sort(perm), np.arange(len(points)))
    rank = inverse(perm)
    assert np.array_equal(rank[perm], np.arange(len(perm)))
    Kp = permute_symmetric(K, perm)
    assert Kp.has_sorted_indices and np.all(np.diff(Kp.indices[Kp.indptr[0]:Kp.indptr[1]]) > 0)
    dense, dense_p = K.toarray(), Kp.toarray()
    assert np.array_equal(dense_p, dense[np.ix_(perm, perm)])  # the same values, bit for bit
    # reverse Cuthill-McKee brings neighbours close (a shuffled 9 x 7 x 6 grid: about n/3 apart before, at most
    # a cross-section of 42 nodes after)
    assert _mean_distance(Kp) < 0.3 * _mean_distance(K)


def test_morton_order_is_a_permutation_that_groups_nearby_points():
    points, tets = _shuffled_box()
    perm, tord = morton_order(points, tets)
    assert np.array_equal(np.sort(perm), np.arange(len(points)))
    assert np.array_equal(np.sort(tord), np.arange(len(tets)))
    step = np.linalg.norm(np.diff(points[perm], axis=0), axis=1).mean()
    assert step < 0.3 * np.linalg.norm(np.diff(points, axis=0), axis=1).mean()


def _neighbour_gap(m) -> float:
    """Mean index distance between the ends of the mesh's edges, as a fraction of the node count."""
    e = m.tets[:, TET_EDGES]
    return float(np.abs(e[..., 0] - e[..., 1]).mean()) / m.n_points


def test_otrbms_meshes_come_out_local_in_memory():
    # gmsh's own numbering puts a node's neighbours 0.20 n apart on the 2 mm heart (n/3 for a random one); the
    # built-in heart, tetrahedralize (gmsh's reverse Cuthill-McKee) and uniform refinement (midpoints beside
    # their edge) give 0.02-0.04 n, with the tets sorted by their first node
    from conftest import shared_heart
    from otrbm.mesh.refine import refine_uniform
    from otrbm.meshing.tetmesh import tetrahedralize

    heart = shared_heart()
    p = np.array([[x, y, z] for x in (0, 30) for y in (0, 30) for z in (0, 30)], dtype=float)
    hull = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4], [2, 6, 7], [2, 7, 3],
                     [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])
    cube = tetrahedralize(p, hull, size=2.0)
    for m in (heart, cube, refine_uniform(heart)):
        assert _neighbour_gap(m) < 0.06
        assert np.all(np.diff(m.tets.min(axis=1)) >= 0)
