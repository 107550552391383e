"""P1 finite-element Laplace–Dirichlet solves on tetrahedral meshes.

:func:`stiffness` assembles K_ij = ∫ ∇φ_i·∇φ_j over all or a subset of the
tetrahedra, vectorised (edge contributions in chunks, so memory stays linear and
small); the diagonal is set to minus the off-diagonal row sum, so rows sum to
exactly zero. :class:`LaplaceOperator` assembles once per (sub)domain and solves
any number of Dirichlet problems on it, reusing the AMG hierarchy whenever the
set of Dirichlet nodes repeats. Nodes not fixed have natural (zero-flux)
conditions; on a subdomain that includes the cut between subdomains.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import LabelError, SolverError
from ..mesh.topology import TET_EDGES
from .solvers import Solve, make_solver, resolve_backend

_CACHE_CHUNK = 16_384  # tets per chunk of element-wise work: the temporaries stay in cache


def gradient_components(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Basis-function gradients stored component-major, ``G[k, m, i] = ∂φ_i/∂x_k`` on tet m.

    Returns ``(G (3, M, 4) in 1/mm, volumes (M,) in mm³)``. Raises on zero-volume tets.
    Computed in chunks so the temporaries stay small (and in cache) on large meshes.
    """
    m = len(tets)
    G = np.empty((3, m, 4))
    vol = np.empty(m)
    for s in range(0, m, _CACHE_CHUNK):
        e = slice(s, s + _CACHE_CHUNK)
        X, Y, Z = (points[:, k][tets[e]] for k in range(3))  # (c, 4) each
        ax, ay, az = X[:, 1] - X[:, 0], Y[:, 1] - Y[:, 0], Z[:, 1] - Z[:, 0]
        bx, by, bz = X[:, 2] - X[:, 0], Y[:, 2] - Y[:, 0], Z[:, 2] - Z[:, 0]
        cx, cy, cz = X[:, 3] - X[:, 0], Y[:, 3] - Y[:, 0], Z[:, 3] - Z[:, 0]
        r1 = (by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx)  # b x c
        r2 = (cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax)  # c x a
        r3 = (ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx)  # a x b
        det = ax * r1[0] + ay * r1[1] + az * r1[2]
        if np.any(det == 0):
            raise SolverError(f"{int(np.sum(det == 0))} tetrahedra have zero volume; run `otrbm check` and remesh")
        inv = 1.0 / det
        for k in range(3):
            g = G[k, e]
            g[:, 1] = r1[k] * inv
            g[:, 2] = r2[k] * inv
            g[:, 3] = r3[k] * inv
            g[:, 0] = -(g[:, 1] + g[:, 2] + g[:, 3])
        vol[e] = np.abs(det) / 6.0
    return G, vol


def barycentric_gradients(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradients of the four P1 basis functions per tet and the unsigned volumes.

    Returns ``(grads (M, 4, 3) in 1/mm, volumes (M,) in mm³)`` (a strided view of
    :func:`gradient_components`).
    """
    G, vol = gradient_components(points, tets)
    return G.transpose(1, 2, 0), vol


def _upper_entries(
    points: np.ndarray,
    tets: np.ndarray,
    conductivity: np.ndarray | None,
    gradients: tuple[np.ndarray, np.ndarray] | None,
    tet_index: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-tet edge entries ``vol · ∇φ_a · D ∇φ_b`` of the six edges and their (lo, hi) node pairs.

    Returns ``(lo, hi, values)``, each of length 6·M. Computed in chunks small enough
    to stay in cache: the chained element-wise products then run 2–4x faster than on
    whole-mesh arrays (measured at 0.4 M and 5 M tets). ``tet_index``: ``gradients`` are a larger
    mesh's, and tet ``j`` of ``tets`` is their tet ``tet_index[j]`` (taken chunk by chunk, not copied whole).
    """
    n, m = len(points), len(tets)
    idx = np.int32 if n < 2**31 - 1 else np.int64
    lo, hi, val = np.empty((m, 6), dtype=idx), np.empty((m, 6), dtype=idx), np.empty((m, 6))
    D = None if conductivity is None else np.asarray(conductivity, dtype=np.float64)
    for s in range(0, m, _CACHE_CHUNK):
        e = slice(s, s + _CACHE_CHUNK)
        t = tets[e]
        rows = e if tet_index is None else tet_index[e]
        G, vol = gradient_components(points, t) if gradients is None else (gradients[0][:, rows], gradients[1][rows])
        d = None if D is None else D[e]
        for q, (a, b) in enumerate(TET_EDGES):
            np.minimum(t[:, a], t[:, b], out=lo[e, q], casting="unsafe")
            np.maximum(t[:, a], t[:, b], out=hi[e, q], casting="unsafe")
            if d is None or d.ndim == 1:
                v = G[0][:, a] * G[0][:, b] + G[1][:, a] * G[1][:, b] + G[2][:, a] * G[2][:, b]
                if d is not None:
                    v *= d
            else:
                v = sum(G[k][:, a] * d[:, k, l] * G[l][:, b] for k in range(3) for l in range(3))
            val[e, q] = v * vol
    return lo.reshape(-1), hi.reshape(-1), val.reshape(-1)


def stiffness(
    points: np.ndarray,
    tets: np.ndarray,
    conductivity: np.ndarray | None = None,
    gradients: tuple[np.ndarray, np.ndarray] | None = None,
    tet_index: np.ndarray | None = None,
) -> sp.csr_matrix:
    """Assemble the P1 stiffness matrix (N × N CSR, N = len(points)).

    ``conductivity`` is optional per-tet (M,) scalars or (M, 3, 3) symmetric tensors
    D (mm²/ms or dimensionless); the matrix is then ∫ ∇φ_i·D∇φ_j. Off-diagonal
    entries are summed per edge; the diagonal is minus the row sum, so rows sum
    to zero exactly. Rows of nodes not referenced by ``tets`` are empty.
    ``gradients`` optionally passes ``gradient_components(points, tets)`` already computed (or those of a larger
    mesh whose tets ``tet_index`` are ``tets``).
    """
    n = len(points)
    lo, hi, v = _upper_entries(points, tets, conductivity, gradients, tet_index)
    upper = sp.coo_matrix((v, (lo, hi)), shape=(n, n)).tocsr()  # sums duplicate edges
    del lo, hi, v
    off = (upper + upper.T).tocsr()
    K = off + sp.diags(-np.asarray(off.sum(axis=1)).ravel(), format="csr")
    K = K.tocsr()
    K.sort_indices()
    return K


@dataclass(frozen=True)
class LaplaceSolution:
    """A solved Laplace–Dirichlet problem."""

    values: np.ndarray  # (N,) nodal values; ``fill`` outside the (sub)domain
    domain_nodes: np.ndarray  # nodes of the (sub)domain
    iterations: int
    residual: float
    method: str
    seconds: float


Dirichlet = Sequence[tuple[np.ndarray, float | np.ndarray]]


class LaplaceOperator:
    """Stiffness matrix of a (sub)domain, assembled once, and its Dirichlet solves.

    Parameters
    ----------
    points, tets : the mesh (mm).
    tet_mask : optional boolean mask or index array selecting the subdomain's tets.
    solver : ``"auto"``, ``"amg"``, ``"direct"``, ``"cg"`` or ``"petsc"`` (see :mod:`otrbm.fields.solvers`).
    tol : relative residual tolerance of iterative solves.
    conductivity : optional per-tet scalars (M,) or tensors (M, 3, 3) for all tets.
    gradients : optional ``gradient_components(points, tets)`` for all tets, to skip recomputing them.
    matrix : optional stiffness of exactly these tets, already assembled (e.g. the whole-mesh
        matrix minus the other subdomain's: stiffness is additive over tets).
    backend : ``"scipy"`` or ``"petsc"`` (default: ``"petsc"`` for ``solver="petsc"`` or for ``auto``
        inside :func:`otrbm.fields.solvers.use_backend`). With PETSc the ranks partition the
        subdomain's nodes, assemble their rows and solve (``docs/petsc.md``); ``K`` is then a
        serial copy assembled on first access (the OT-RBM's rules read it).
    """

    def __init__(
        self,
        points: np.ndarray,
        tets: np.ndarray,
        tet_mask: np.ndarray | None = None,
        solver: str = "auto",
        tol: float = 1e-10,
        conductivity: np.ndarray | None = None,
        gradients: tuple[np.ndarray, np.ndarray] | None = None,
        matrix: sp.csr_matrix | None = None,
        backend: str | None = None,
    ) -> None:
        t0 = time.perf_counter()
        self.n = len(points)
        sub = tets if tet_mask is None else tets[tet_mask]
        if len(sub) == 0:
            raise LabelError("the subdomain has no tetrahedra. Fix: check the labels that define it")
        cond = conductivity if conductivity is None or tet_mask is None else np.asarray(conductivity)[tet_mask]
        self.domain_nodes = np.flatnonzero(np.bincount(sub.reshape(-1), minlength=self.n))
        self.backend = resolve_backend(solver, backend)
        self.solver = solver
        self.tol = tol
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray, sp.csr_matrix, Solve, str]] = {}
        self._parts: tuple[int, np.ndarray] | None = None  # connected parts of the domain, found on first solve
        self._K = None if matrix is None else sp.csr_matrix(matrix)
        self._dist = None
        if self.backend == "petsc":
            # the ranks assemble and hold the matrix; the serial copy is built only if `K` is read
            self._serial = (points, tets, tet_mask, cond, gradients)
            self._dist = _petsc_operator(points, sub, cond, self.domain_nodes, tol)
            ncomp, part = self._dist.components
            label = np.full(self.n, -1, dtype=np.int64)
            label[self.domain_nodes] = part
            self._parts = (ncomp, label)
        elif self._K is None:
            self._K = _subdomain_stiffness(points, tets, tet_mask, cond, gradients, sub)
        self.assembly_seconds = time.perf_counter() - t0
        self.setup_seconds = 0.0

    @property
    def K(self) -> sp.csr_matrix:  # noqa: N802 - K is the stiffness of the equations
        """The stiffness matrix (N × N CSR). With the PETSc backend it is assembled here on first access."""
        if self._K is None:
            points, tets, tet_mask, cond, gradients = self._serial
            self._K = _subdomain_stiffness(points, tets, tet_mask, cond, gradients)
            self._serial = None
        return self._K

    def release(self) -> None:
        """Drop the cached solver set-ups (AMG hierarchies, factorisations); the matrix stays."""
        self._cache.clear()
        if self._dist is not None:
            self._dist.release()

    def _require_anchored(self, fixed: np.ndarray) -> None:
        """Raise when a connected part of the (sub)domain holds no Dirichlet node (singular system).

        A part of the free nodes that touches no Dirichlet node has no edge leaving it,
        so it is a whole connected part of the domain: the parts are found once per operator.
        """
        d = self.domain_nodes
        if self._parts is None:  # on the whole matrix: nodes outside the domain are parts of their own
            self._parts = connected_components(self.K, directed=False)
        ncomp, label = self._parts
        anchored = np.zeros(ncomp, dtype=bool)
        anchored[label[fixed]] = True  # fixed nodes lie in the domain
        bad = d[~anchored[label[d]]]
        if len(bad):
            parts = len(np.unique(label[bad]))
            raise SolverError(
                f"{parts} connected part(s) of the domain ({len(bad)} nodes) touch no "
                "Dirichlet boundary, so the Laplace problem has no unique solution. Fix: tag a boundary "
                "in every part, or remove the disconnected pieces (`otrbm check` lists components)"
            )

    def _prepare(self, fixed: np.ndarray, keep: bool = True):
        key = hashlib.blake2b(fixed.tobytes(), digest_size=16).digest()
        if key not in self._cache:
            t0 = time.perf_counter()
            is_fixed = np.zeros(self.n, dtype=bool)
            is_fixed[fixed] = True
            in_domain = np.zeros(self.n, dtype=bool)
            in_domain[self.domain_nodes] = True
            free = np.flatnonzero(in_domain & ~is_fixed)
            rows = self.K[free]
            Kf, Kfd = _columns(rows, free, self.n), _columns(rows, fixed, self.n)
            del rows  # not held through the solver set-up (a matrix-sized copy; 1 M nodes: 0.18 GB)
            self._require_anchored(fixed)
            solve, method = make_solver(Kf, self.solver, self.tol)
            self.setup_seconds += time.perf_counter() - t0
            if not keep:
                return free, Kfd, Kf, solve, method
            self._cache[key] = (free, Kfd, Kf, solve, method)
        return self._cache[key]

    def solve(self, dirichlet: Dirichlet, fill: float = 0.0, keep: bool = True) -> LaplaceSolution:
        """Solve ∇²u = 0 with ``dirichlet = [(nodes, value), ...]`` (later entries win on overlap).

        ``keep``: cache the solver set-up (AMG hierarchy, factorisation) for later solves with the same
        Dirichlet nodes; ``False`` drops it after this solve (memory, when no such solve follows).

        Every connected part of the (sub)domain needs at least one Dirichlet node,
        otherwise the problem is singular and :class:`SolverError` is raised.
        """
        nodes_all, vals_all = [], []
        for nodes, value in dirichlet:
            nodes = np.asarray(nodes, dtype=np.int64).reshape(-1)
            if len(nodes) == 0:
                raise LabelError("a Dirichlet node set is empty. Fix: check the tag that defines it")
            nodes_all.append(nodes)
            vals_all.append(np.broadcast_to(np.asarray(value, dtype=np.float64), nodes.shape))
        if not nodes_all:
            raise SolverError("a Laplace problem needs at least one Dirichlet node set")
        nodes_cat = np.concatenate(nodes_all)
        vals_cat = np.concatenate(vals_all)
        # last occurrence wins: unique on the reversed arrays
        rev_nodes = nodes_cat[::-1]
        fixed, first = np.unique(rev_nodes, return_index=True)
        fixed_vals = vals_cat[::-1][first]
        inside = np.isin(fixed, self.domain_nodes, assume_unique=True)
        fixed, fixed_vals = fixed[inside], fixed_vals[inside]
        if len(fixed) == 0:
            raise LabelError("no Dirichlet node lies in this subdomain. Fix: check the labels of the subdomain")
        u = np.full(self.n, fill, dtype=np.float64)
        if self._dist is not None:
            self._require_anchored(fixed)
            u_dom, its, res, secs = self._dist.solve(np.searchsorted(self.domain_nodes, fixed), fixed_vals)
            u[self.domain_nodes] = u_dom
            self.setup_seconds = self._dist.stats.get("setup_s", 0.0)
            return self._checked(u, its, res, self._dist.method, secs)
        free, Kfd, Kf, solve, method = self._prepare(fixed, keep)
        u[fixed] = fixed_vals
        if len(free):
            info = solve(-(Kfd @ fixed_vals))
            u[free] = info.x
            its, res, secs, method = info.iterations, info.residual, info.seconds, info.method
        else:
            its, res, secs = 0, 0.0, 0.0
        return self._checked(u, its, res, method, secs)

    def _checked(self, u: np.ndarray, its: int, res: float, method: str, secs: float) -> LaplaceSolution:
        if not np.all(np.isfinite(u[self.domain_nodes])):
            raise SolverError(
                "the Laplace solution is not finite: part of the domain has no Dirichlet condition. "
                "Fix: make sure every connected part touches a tagged boundary"
            )
        return LaplaceSolution(u, self.domain_nodes, its, res, method, secs)


def _columns(A: sp.csr_matrix, cols: np.ndarray, n: int) -> sp.csr_matrix:
    """``A[:, cols]`` for ascending unique ``cols`` of a CSR matrix with sorted indices: one mask over
    the entries, no sort (the same CSR arrays as scipy's fancy indexing)."""
    new = np.full(n, -1, dtype=A.indices.dtype)
    new[cols] = np.arange(len(cols), dtype=A.indices.dtype)
    mapped = new[A.indices]
    keep = mapped >= 0
    kept_before = np.zeros(A.nnz + 1, dtype=np.int64)
    np.cumsum(keep, out=kept_before[1:])
    indptr = kept_before[A.indptr]
    out = sp.csr_matrix((A.data[keep], mapped[keep], indptr), shape=(A.shape[0], len(cols)))
    out.has_sorted_indices = True
    return out


def _subdomain_stiffness(points, tets, tet_mask, cond, gradients, sub=None) -> sp.csr_matrix:
    """:func:`stiffness` of the tets ``tet_mask`` selects (``cond`` already selected)."""
    if tet_mask is None:
        return stiffness(points, tets, cond, gradients)
    index = None
    if gradients is not None:  # the whole mesh's gradients, read chunk by chunk (a copy of the subset: ~50 B/tet)
        index = np.flatnonzero(tet_mask) if np.asarray(tet_mask).dtype == bool else np.asarray(tet_mask)
    return stiffness(points, tets[tet_mask] if sub is None else sub, cond, gradients, index)


def _petsc_operator(points: np.ndarray, sub: np.ndarray, cond, domain: np.ndarray, tol: float):
    """The PETSc handle of the stiffness of tets ``sub``, its nodes renumbered compactly (rank 0)."""
    from .petsc_channel import PetscLaplace

    compact = np.full(len(points), -1, dtype=np.int32 if len(domain) < 2**31 - 1 else np.int64)
    compact[domain] = np.arange(len(domain))
    return PetscLaplace(points[domain], compact[sub], cond, tol, stiffness)


def solve_laplace(
    points: np.ndarray,
    tets: np.ndarray,
    dirichlet: Dirichlet,
    tet_mask: np.ndarray | None = None,
    solver: str = "auto",
    tol: float = 1e-10,
) -> LaplaceSolution:
    """One-shot Laplace–Dirichlet solve (assembles, solves, discards the matrix)."""
    return LaplaceOperator(points, tets, tet_mask, solver, tol).solve(dirichlet)


def solve_logged(op: LaplaceOperator, dirichlet: Dirichlet, name: str, log: list[dict], keep: bool = True
                 ) -> np.ndarray:
    """``op.solve(dirichlet, keep=keep).values``, appending field name, iterations, residual, method and seconds
    to ``log``."""
    sol = op.solve(dirichlet, keep=keep)
    log.append({"field": name, "iterations": sol.iterations, "residual": sol.residual,
                "method": sol.method, "seconds": sol.seconds})
    return sol.values
