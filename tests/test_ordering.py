"""Node orderings for memory locality (otrbm.mesh.ordering) and the solvers that renumber inside."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from otrbm.fields.laplace import stiffness
from otrbm.mesh.ordering import bandwidth_order, inverse, morton_order, permute_symmetric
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
