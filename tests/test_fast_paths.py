"""The fast paths behind the OT-RBM speed (topology helpers, nodal averaging, AMG cycle, SPD LU),
checked against brute force and against their defining properties."""

from __future__ import annotations

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from otrbm.fields import GradientOperator, stiffness
from otrbm.fields.solvers import spd_lu, vcycle
from otrbm.mesh.topology import (
    TET_FACES,
    interior_face_pairs,
    label_interface,
    tet_components,
    without_islands,
)
from otrbm.meshing.shapes import box


def _brute_face_pairs(tets):
    seen, pairs = {}, set()
    for t, tet in enumerate(tets):
        for f in TET_FACES:
            key = tuple(sorted(tet[f]))
            if key in seen:
                pairs.add((seen[key], t, key))
            else:
                seen[key] = t
    return pairs


def test_interior_face_pairs_match_brute_force_in_both_key_paths():
    m = box(3)
    want = _brute_face_pairs(m.tets)
    for n in (m.n_points, 2_000_000):  # 2e6³ > 2⁶²: the general row-matching path
        faces, pairs = interior_face_pairs(m.tets, n)
        got = {(min(a, b), max(a, b), tuple(f)) for (a, b), f in zip(pairs.tolist(), faces.tolist())}
        assert got == want


def test_label_interface_equals_faces_between_labels_on_the_whole_mesh():
    m = box(4)
    rng = np.random.default_rng(3)
    label = (m.points[m.tets].mean(axis=1)[:, 0] + 0.3 * rng.standard_normal(m.n_tets) > 0.5).astype(np.int8)
    faces, pairs = interior_face_pairs(m.tets, m.n_points)
    cut = label[pairs[:, 0]] != label[pairs[:, 1]]
    assert cut.sum() > 10
    want = {tuple(f) for f in faces[cut].tolist()}
    assert {tuple(f) for f in label_interface(m.tets, label, m.n_points).tolist()} == want
    left = m.points[:, 0] < 0.25
    got = label_interface(m.tets, label, m.n_points, exclude=left)
    assert {tuple(f) for f in got.tolist()} == {f for f in want if not left[list(f)].any()}


def test_tet_components_join_through_a_shared_vertex_and_islands_flip():
    a = box(1)  # 6 tets on the unit cube
    b = box(1, origin=(1.0, 1.0, 1.0))  # touches a only at the corner (1, 1, 1)
    pts = np.vstack([a.points, b.points])
    tets = np.vstack([a.tets, b.tets + a.n_points])
    corner_a = np.flatnonzero(np.all(np.isclose(a.points, 1.0), axis=1))[0]
    corner_b = a.n_points + np.flatnonzero(np.all(np.isclose(b.points, 1.0), axis=1))[0]
    assert tet_components(tets, len(pts))[0] == 2
    merged = np.where(tets == corner_b, corner_a, tets)
    assert tet_components(merged, len(pts))[0] == 1
    c = box(1, origin=(5.0, 0, 0))
    three = np.vstack([tets, c.tets + len(pts)])
    count, label = tet_components(three, len(pts) + c.n_points)
    assert count == 3 and np.array_equal(np.bincount(label), [6, 6, 6])
    three = np.vstack([merged, c.tets + len(pts)])
    # label 1 on the two corner-joined cubes and on one tet of the third: that tet is an island
    lab = np.zeros(len(three), dtype=np.int8)
    lab[:12] = 1
    lab[12] = 1
    out = without_islands(lab, three, len(pts) + c.n_points)
    assert out[12] == 0 and out[:12].all() and not out[13:].any()


def test_vcycle_is_a_symmetric_positive_definite_preconditioner_on_several_levels():
    m = box(10)
    K = stiffness(m.points, m.tets)
    fixed = np.flatnonzero(m.points[:, 0] < 1e-9)
    free = np.setdiff1d(np.arange(m.n_points), fixed)
    A = K[free][:, free].tocsr()
    ml = pyamg.smoothed_aggregation_solver(A, max_coarse=20, smooth=None, improve_candidates=None)
    assert len(ml.levels) >= 3
    M = vcycle(ml)
    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((2, A.shape[0]))
    # the cycle runs in float32: symmetric to single-precision rounding (measured 2.4e-7 relative; a cycle
    # with two forward sweeps: 8e-2)
    assert abs(x @ (M @ y) - y @ (M @ x)) < 1e-5 * abs(x @ (M @ y))
    assert x @ (M @ x) > 0 and y @ (M @ y) > 0
    b = A @ rng.standard_normal(A.shape[0])
    count = [0]
    u, info = spla.cg(A, b, rtol=1e-10, atol=0.0, M=M, callback=lambda _: count.__setitem__(0, count[0] + 1))
    assert info == 0 and np.linalg.norm(b - A @ u) <= 1e-9 * np.linalg.norm(b)
    unpre = [0]
    spla.cg(A, b, rtol=1e-10, atol=0.0, callback=lambda _: unpre.__setitem__(0, unpre[0] + 1))
    assert count[0] < unpre[0] / 2


def test_compiled_sweep_is_pyamgs_gauss_seidel_bit_for_bit_and_the_cycle_uses_it_without_the_gil():
    import pytest

    pytest.importorskip("numba")
    from pyamg.amg_core import gauss_seidel

    from otrbm.fields import solvers
    from otrbm.fields.relax_kernel import sweep

    m = box(8)
    A = solvers._single(stiffness(m.points, m.tets) + sp.identity(m.n_points) * 1e-2)
    b = np.random.default_rng(2).standard_normal(m.n_points).astype(np.float32)
    kernel, arrays = solvers._smoother(solvers.COMPILED_SWEEP_MIN)
    assert kernel is sweep
    ours, theirs = np.zeros_like(b), np.zeros_like(b)
    for start, stop, step in ((0, m.n_points, 1), (m.n_points - 1, -1, -1)) * 2:
        kernel(*arrays(A), ours, b, start, stop, step)
        gauss_seidel(A.indptr, A.indices, A.data, theirs, b, start, stop, step)
    assert np.array_equal(ours, theirs) and np.any(ours)
    assert sweep.targetoptions["nogil"]  # compiled to release the GIL: concurrent solves overlap


def test_vcycle_without_numba_falls_back_to_pyamgs_sweep_with_the_same_result(monkeypatch):
    import sys

    import pytest

    pytest.importorskip("numba")
    from otrbm.fields import solvers

    m = box(10)
    K = stiffness(m.points, m.tets)
    free = np.flatnonzero(m.points[:, 0] > 1e-9)
    ml = pyamg.smoothed_aggregation_solver(K[free][:, free].tocsr(), max_coarse=20, smooth=None,
                                           improve_candidates=None)
    b = np.random.default_rng(3).standard_normal(len(free))
    monkeypatch.setattr(solvers, "COMPILED_SWEEP_MIN", 0)  # the compiled sweep on this small hierarchy too
    assert solvers._smoother(len(free))[0] is not pyamg.amg_core.gauss_seidel
    compiled = vcycle(ml) @ b
    monkeypatch.setitem(sys.modules, "otrbm.fields.relax_kernel", None)  # `import` now raises ImportError
    assert solvers._smoother(len(free))[0] is pyamg.amg_core.gauss_seidel
    assert np.array_equal(vcycle(ml) @ b, compiled)


def test_amg_set_up_draws_no_random_numbers():
    from otrbm.fields.solvers import make_solver

    m = box(12)
    K = stiffness(m.points, m.tets)
    free = np.flatnonzero(m.points[:, 0] > 1e-9)
    A = K[free][:, free].tocsr()
    np.random.seed(7)
    before = np.random.get_state()[1].copy()
    make_solver(A, "amg", 1e-8)
    after = np.random.get_state()
    assert np.array_equal(after[1], before) and after[2] == 624  # the generator was not touched


def test_spd_lu_solves_to_round_off():
    m = box(6)
    K = stiffness(m.points, m.tets) + sp.identity(m.n_points) * 1e-3
    b = np.random.default_rng(1).standard_normal(m.n_points)
    x = spd_lu(K).solve(b)
    assert np.linalg.norm(K @ x - b) <= 1e-10 * np.linalg.norm(b)


def test_masked_nodal_average_matches_the_definition_and_ignores_values_outside():
    m = box(4)
    g = GradientOperator(m.points, m.tets)
    rng = np.random.default_rng(2)
    vals = rng.standard_normal((m.n_tets, 3))
    mask = m.points[m.tets].mean(axis=1)[:, 0] < 0.5
    want = np.zeros((m.n_points, 3))
    wsum = np.zeros(m.n_points)
    for t in np.flatnonzero(mask):  # the definition, one tet at a time
        for i in m.tets[t]:
            want[i] += g.volumes[t] * vals[t]
            wsum[i] += g.volumes[t]
    touched = wsum > 0
    want[touched] /= wsum[touched, None]
    vals[~mask] = np.nan
    got = g.average(vals, mask)
    assert np.array_equal(got, want) and np.isfinite(got).all()  # summed in tet order: the definition, bit for bit
    assert not got[~touched].any()
    assert np.array_equal(g.average(vals, np.flatnonzero(mask)), got)  # a mask given as tet indices
    assert np.array_equal(g.average(vals[:, 1], mask), got[:, 1])


def test_subdomain_stiffness_from_the_whole_meshs_gradients_equals_its_own():
    """The LV/RV operators read the whole mesh's gradients chunk by chunk (tet_index), not a copy of the subset."""
    from otrbm.fields.laplace import LaplaceOperator, gradient_components

    m = box(5)
    mask = m.points[m.tets].mean(axis=1)[:, 1] > 0.4
    shared = gradient_components(m.points, m.tets)
    own = stiffness(m.points, m.tets[mask])
    for sel in (mask, np.flatnonzero(mask)):
        K = LaplaceOperator(m.points, m.tets, tet_mask=sel, gradients=shared).K
        assert (K != own).nnz == 0 and np.array_equal(K.indptr, own.indptr)
