"""Verification of the P1 Laplace engine against exact and manufactured solutions."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import perturbed_box
from otrbm.errors import SolverError
from otrbm.fields import GradientOperator, LaplaceOperator, stiffness
from otrbm.fields.solvers import make_solver
from otrbm.mesh.topology import boundary_faces
from otrbm.meshing.shapes import box, ellipsoidal_shell


def _boundary_nodes(mesh):
    f, _ = boundary_faces(mesh.tets, mesh.n_points)
    return np.unique(f)


@pytest.mark.parametrize("solver", ["direct", "amg", "cg"])
def test_linear_solution_is_reproduced_to_round_off(solver):
    m = perturbed_box(10, seed=1)
    exact = 0.3 + 1.5 * m.points[:, 0] - 2.0 * m.points[:, 1] + 0.7 * m.points[:, 2]
    bnd = _boundary_nodes(m)
    op = LaplaceOperator(m.points, m.tets, solver=solver, tol=1e-13)
    sol = op.solve([(bnd, exact[bnd])])
    assert np.abs(sol.values - exact).max() < 1e-10
    g = GradientOperator(m.points, m.tets)
    assert np.abs(g.cell(sol.values) - [1.5, -2.0, 0.7]).max() < 1e-9
    assert np.abs(g.nodal(sol.values) - [1.5, -2.0, 0.7]).max() < 1e-9


def _harmonic(p):
    k = np.sqrt(2.0) * np.pi
    return np.sin(np.pi * p[..., 0]) * np.sin(np.pi * p[..., 1]) * np.sinh(k * p[..., 2]) / np.sinh(k)


def _l2_error(mesh, uh):
    """L2 error of the P1 field against the exact harmonic, 4-point (degree-2) quadrature per tet."""
    a, b = 0.5854101966249685, 0.1381966011250105
    bary = np.full((4, 4), b) + np.eye(4) * (a - b)
    vol = np.abs(mesh.tet_volumes())
    xq = np.einsum("qi,mik->mqk", bary, mesh.points[mesh.tets])
    uq = np.einsum("qi,mi->mq", bary, uh[mesh.tets])
    return np.sqrt(np.sum(vol[:, None] * 0.25 * (uq - _harmonic(xq)) ** 2))


def test_manufactured_harmonic_converges_at_second_order():
    errors, hs = [], []
    for n in (6, 12, 24):
        m = box(n, 1.0)
        bnd = _boundary_nodes(m)
        sol = LaplaceOperator(m.points, m.tets, solver="amg", tol=1e-12).solve([(bnd, _harmonic(m.points[bnd]))])
        errors.append(_l2_error(m, sol.values))
        hs.append(1.0 / n)
    orders = np.log(np.array(errors[:-1]) / errors[1:]) / np.log(2.0)
    assert errors[-1] < 2e-3
    assert np.all(orders > 1.85), orders
    assert np.all(orders < 2.3), orders


def test_stiffness_is_symmetric_with_zero_row_sums():
    m = ellipsoidal_shell(3, 8, 16)
    K = stiffness(m.points, m.tets)
    assert abs(K - K.T).max() == 0.0
    rows = np.asarray(K.sum(axis=1)).ravel()
    assert np.abs(rows).max() <= 1e-13 * np.abs(K.diagonal()).max()
    # positive semi-definite with the constants as null space
    assert np.abs(K @ np.ones(m.n_points)).max() < 1e-12
    x = np.random.default_rng(0).normal(size=m.n_points)
    assert x @ (K @ x) > 0


def test_anisotropic_stiffness_matches_scalar_for_isotropic_tensor():
    m = perturbed_box(4)
    K1 = stiffness(m.points, m.tets, np.full(m.n_tets, 2.0))
    K2 = stiffness(m.points, m.tets, np.broadcast_to(2.0 * np.eye(3), (m.n_tets, 3, 3)))
    assert abs(K1 - K2).max() < 1e-12
    assert abs(K1 - 2.0 * stiffness(m.points, m.tets)).max() < 1e-12


def test_subdomain_solve_does_not_leak_and_matches_standalone_mesh():
    m = perturbed_box(8, seed=3)
    centroid_x = m.points[m.tets].mean(axis=1)[:, 0]
    left = centroid_x < 0.5
    x0 = np.flatnonzero(np.isclose(m.points[:, 0], 0.0))
    z1 = np.flatnonzero(np.isclose(m.points[:, 2], 1.0))
    op = LaplaceOperator(m.points, m.tets, tet_mask=left, solver="direct")
    sol = op.solve([(x0, 0.0), (z1, 1.0)], fill=-7.0)
    inside = np.zeros(m.n_points, bool)
    inside[m.tets[left].ravel()] = True
    assert np.all(sol.values[~inside] == -7.0)  # nothing written outside
    assert np.all(sol.values[inside] >= 0) and np.all(sol.values[inside] <= 1)
    # the same problem on the extracted sub-mesh (renumbered) gives the same values
    nodes = np.flatnonzero(inside)
    new = np.full(m.n_points, -1)
    new[nodes] = np.arange(len(nodes))
    sub_tets = new[m.tets[left]]
    op2 = LaplaceOperator(m.points[nodes], sub_tets, solver="direct")
    z1_in, x0_in = new[z1[inside[z1]]], new[x0[inside[x0]]]
    sol2 = op2.solve([(x0_in, 0.0), (z1_in, 1.0)])
    assert np.abs(sol2.values - sol.values[nodes]).max() < 1e-12
    # zero flux across the cut: the solution on the full mesh differs (it sees the right half)
    full = LaplaceOperator(m.points, m.tets, solver="direct").solve([(x0, 0.0), (z1, 1.0)])
    assert np.abs(full.values[nodes] - sol.values[nodes]).max() > 1e-3


def test_amg_hierarchy_is_reused_for_the_same_dirichlet_set():
    m = ellipsoidal_shell(4, 24, 48)
    op = LaplaceOperator(m.points, m.tets, solver="amg")
    endo, epi = m.nodes("lv_endo"), m.nodes("epi")
    a = op.solve([(endo, 0.0), (epi, 1.0)])
    b = op.solve([(endo, 1.0), (epi, 0.0)])
    assert len(op._cache) == 1
    assert np.abs(a.values + b.values - 1.0).max() < 1e-7
    op.solve([(endo, 0.0), (m.nodes("mv"), 1.0)])
    assert len(op._cache) == 2
    assert a.iterations > 0 and a.residual < 1e-9 and a.method == "cg+amg"
    # keep=False: the same solution, and the set-up is not held (memory) nor found by the next solve
    fresh = LaplaceOperator(m.points, m.tets, solver="amg")
    c = fresh.solve([(endo, 0.0), (epi, 1.0)], keep=False)
    assert np.array_equal(c.values, a.values) and len(fresh._cache) == 0
    assert fresh.solve([(endo, 0.0), (epi, 1.0)]).iterations == c.iterations and len(fresh._cache) == 1


def test_transmural_shell_field_is_monotone_between_surfaces():
    m = ellipsoidal_shell(6, 16, 32)
    sol = LaplaceOperator(m.points, m.tets).solve([(m.nodes("lv_endo"), 0.0), (m.nodes("epi"), 1.0)])
    s = m.point_data["transmural_coordinate"]
    # the Laplace field increases with the structured transmural index along every radial line
    grid = sol.values.reshape(7, 17, 32)
    assert np.all(np.diff(grid, axis=0) > 0)
    assert np.corrcoef(s, sol.values)[0, 1] > 0.99


def test_non_convergence_fails_loudly():
    m = ellipsoidal_shell(4, 16, 32)
    K = stiffness(m.points, m.tets)
    free = np.setdiff1d(np.arange(m.n_points), m.nodes("lv_endo"))
    A = K[free][:, free]
    solve, _ = make_solver(A, "cg", tol=1e-14, maxiter=3)
    with pytest.raises(SolverError, match="did not converge"):
        solve(np.ones(A.shape[0]))


def test_part_without_dirichlet_is_reported():
    a = box(3, 1.0)
    b = box(3, 1.0, origin=(5.0, 0.0, 0.0))
    points = np.vstack([a.points, b.points])
    tets = np.vstack([a.tets, b.tets + a.n_points])
    op = LaplaceOperator(points, tets, solver="direct")
    with pytest.raises(SolverError, match="touch no Dirichlet"):
        op.solve([(a.nodes("x0"), 0.0), (a.nodes("x1"), 1.0)])


def test_empty_dirichlet_set_is_an_error():
    m = box(3)
    op = LaplaceOperator(m.points, m.tets)
    with pytest.raises(Exception, match="empty"):
        op.solve([(np.array([], dtype=int), 0.0)])
