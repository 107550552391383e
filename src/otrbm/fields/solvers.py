"""Sparse symmetric positive-definite solvers behind one small interface.

A backend is a factory ``make(A, tol, maxiter) -> solve(b) -> SolveInfo``.
Backends are registered by name in :data:`BACKENDS`; ``"auto"`` picks a direct
factorisation for small systems and AMG-preconditioned CG otherwise.

The linear-algebra backend is ``scipy`` (serial, the default) or ``petsc`` (MPI through
petsc4py, :mod:`otrbm.fields.petsc_backend`): asked for with ``method="petsc"`` or
``backend="petsc"``, or for every ``auto`` solve inside :func:`use_backend` (which
``petsc_backend.session()`` enters on rank 0). petsc4py is imported only then.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from ..errors import SolverError

#: below this many unknowns ``auto`` uses a direct factorisation (faster there)
DIRECT_LIMIT = 6000
#: largest coarsest AMG level (exact sparse LU there): 40 k keeps the LV of the 938 k-node heart at two levels
#: in reverse Cuthill-McKee node order, where greedy aggregation coarsens less (15.7x on the 81 k heart,
#: 17.9x in gmsh's order); with 30 k it got a third level (see :func:`_amg`)
COARSEST = 40_000
#: from this many unknowns the AMG cycle sweeps with the compiled, GIL-free kernel (when numba is installed)
COMPILED_SWEEP_MIN = 100_000
#: linear-algebra backends: serial scipy/pyamg, or PETSc over MPI ranks
BACKEND_NAMES = ("scipy", "petsc")
_ACTIVE = ["scipy"]  # a stack: use_backend() pushes


def current_backend() -> str:
    """The backend ``auto`` solves use now: ``scipy`` unless inside :func:`use_backend`."""
    return _ACTIVE[-1]


@contextmanager
def use_backend(name: str) -> Iterator[None]:
    """Make ``name`` the backend of every ``auto`` solve (Laplace and implicit diffusion) in the block."""
    resolve_backend("auto", name)
    _ACTIVE.append(name)
    try:
        yield
    finally:
        _ACTIVE.pop()


def resolve_backend(method: str = "auto", backend: str | None = None) -> str:
    """The backend a solve with ``method`` and ``backend`` runs on (``backend`` wins when given)."""
    if backend is None:
        backend = "petsc" if method == "petsc" else current_backend() if method == "auto" else "scipy"
    if backend not in BACKEND_NAMES:
        raise SolverError(f"unknown backend {backend!r}. Fix: use one of {', '.join(BACKEND_NAMES)}")
    return backend


@dataclass(frozen=True)
class SolveInfo:
    """Result of one linear solve."""

    x: np.ndarray
    iterations: int
    residual: float  # relative residual ||b - A x|| / ||b||
    method: str
    seconds: float


Solve = Callable[[np.ndarray], SolveInfo]


def _relres(A: sp.spmatrix, x: np.ndarray, b: np.ndarray) -> float:
    nb = float(np.linalg.norm(b))
    return float(np.linalg.norm(b - A @ x)) / nb if nb > 0 else float(np.linalg.norm(A @ x))


def spd_lu(A: sp.spmatrix):
    """Sparse LU of a symmetric positive-definite matrix, as SuperLU's symmetric mode.

    A minimum-degree ordering of A + Aᵀ and diagonal pivots (no pivoting is needed for
    SPD matrices): on the coarse AMG levels of the OT-RBM problems this factorises 2x
    faster and with 0.6x the fill of SuperLU's default (COLAMD with partial pivoting).
    """
    return spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


def _direct(A: sp.csr_matrix, tol: float, maxiter: int) -> Solve:
    lu = spd_lu(A)

    def solve(b: np.ndarray) -> SolveInfo:
        t = time.perf_counter()
        x = lu.solve(b)
        res = _relres(A, x, b)
        if not np.isfinite(res) or res > max(tol, 1e-8) * 1e3:
            raise SolverError(f"direct solve failed (relative residual {res:.2e}); the matrix may be singular")
        return SolveInfo(x, 1, res, "direct", time.perf_counter() - t)

    return solve


def _krylov(A: sp.csr_matrix, M, tol: float, maxiter: int, name: str) -> Solve:
    def solve(b: np.ndarray) -> SolveInfo:
        t = time.perf_counter()
        if not np.any(b):
            return SolveInfo(np.zeros_like(b), 0, 0.0, name, 0.0)
        count = [0]

        def cb(_):
            count[0] += 1

        # CG's vector operations are BLAS level 1 on ~1e5 entries: threads only add
        # synchronisation (and thrash when several processes share the cores)
        with threadpool_limits(1, user_api="blas"):
            x, info = spla.cg(A, b, rtol=tol, atol=0.0, maxiter=maxiter, M=M, callback=cb)
        res = _relres(A, x, b)
        if info != 0 or not np.isfinite(res) or res > tol * 10:
            raise SolverError(
                f"{name} did not converge: relative residual {res:.2e} after {count[0]} iterations "
                f"(tolerance {tol:.0e}). Fix: check the mesh with `otrbm check`, or try solver='direct'"
            )
        return SolveInfo(x, count[0], res, name, time.perf_counter() - t)

    return solve


def _amg(A: sp.csr_matrix, tol: float, maxiter: int) -> Solve:
    import pyamg

    # plain aggregation (no prolongator smoothing): ~10x cheaper set-up than smoothed
    # aggregation. One aggregation step coarsens 15–24x; whenever that lands at most at
    # COARSEST unknowns the hierarchy stops there: a two-level method with an exact
    # sparse-LU coarse solve, which halves the CG iterations compared with more levels
    # (measured on the OT-RBM problems: 20 instead of 40 at 100 k unknowns, 20 instead of
    # 42 at 600 k). Only larger problems get a third level, so the LU factor stays small
    # (memory) on million-node meshes. The coarsening depends on the node order (aggregation is greedy in
    # it): with COARSEST = 30 k the 938 k-node heart's LV got a third level and 37-38 iterations instead of
    # 19-21 once the mesh came in reverse Cuthill-McKee order; 40 k keeps it at two levels, at the same peak
    # memory (2199-2236 MiB against 2162-2222 MiB measured). This set-up draws no random numbers (no spectral-radius
    # estimate without prolongator smoothing; a test checks it), so it is deterministic.
    n = A.shape[0]
    levels = {"max_coarse": COARSEST} if n > COARSEST else {"max_coarse": 1, "max_levels": 2}
    ml = pyamg.smoothed_aggregation_solver(
        A, symmetry="symmetric", coarse_solver="splu", smooth=None, improve_candidates=None, **levels,
    )
    return _krylov(A, vcycle(ml), tol, maxiter, "cg+amg")


def _single(A: sp.spmatrix) -> sp.csr_matrix:
    """``A`` as float32 CSR, sharing its index arrays (only the values are copied)."""
    A = A.tocsr()
    return sp.csr_matrix((A.data.astype(np.float32), A.indices, A.indptr), shape=A.shape)


def vcycle(ml) -> spla.LinearOperator:
    """A symmetric V-cycle of a pyamg hierarchy as a CG preconditioner, in single precision.

    One forward Gauss–Seidel sweep on the way down, one backward sweep on the way
    up (so the cycle is symmetric, as CG needs) and an exact sparse-LU solve on the
    coarsest level, calling pyamg's relaxation kernel directly. Measured on the eight
    OT-RBM solves at 81 k nodes: 1.39 s with pyamg's own cycle (symmetric sweeps,
    12–20 iterations), 0.76 s with this one (15–22 iterations); pyamg's general cycle
    spends ~40 % of its time in per-call checks and copies. Intermediate levels (only
    in hierarchies of three or more levels) get four sweeps each way: they cost ~1/20 of
    the finest level's and bring the CG iterations at 0.7–0.8 M unknowns from 28–36 to
    22–28 (1 M-node OT-RBM: Φ 3.5 → 2.9 s, σ 5.2 → 4.2 s).

    The cycle runs in float32 (matrix values, vectors, coarse factor; CG itself stays in
    float64): this memory-bound code then moves 8 instead of 12 bytes per matrix entry.
    Measured on Φ at 81 k nodes: the same CG iterations at tolerances 1e-8, 1e-10 and 1e-12
    (15, 19, 23), final residuals equal to 4 digits, solution within 3e-13 of the float64
    cycle's, CG 0.147 → 0.131 s.

    The sweeps are :func:`otrbm.fields.relax_kernel.sweep` (pyamg's kernel, bit for bit, but without
    the GIL, so concurrent solves on two threads overlap) on hierarchies of at least
    :data:`COMPILED_SWEEP_MIN` unknowns when numba is installed, else pyamg's (see :func:`_smoother`).
    """
    gauss_seidel, smoothed = _smoother(ml.levels[0].A.shape[0])
    levels = [(_single(lv.A), _single(lv.P), _single(lv.R)) for lv in ml.levels[:-1]]
    sweeps = [smoothed(A) for A, _, _ in levels]
    lu = spd_lu(_single(ml.levels[-1].A))
    n0 = ml.levels[0].A.shape[0]

    def apply(b: np.ndarray) -> np.ndarray:  # a loop, not a recursion: no reference cycle to keep it alive
        b = np.ascontiguousarray(b, dtype=np.float32).ravel()
        down = []
        for k, (A, _, R) in enumerate(levels):
            x = np.zeros(A.shape[0], dtype=np.float32)
            for _ in range(1 if k == 0 else 4):
                gauss_seidel(*sweeps[k], x, b, 0, A.shape[0], 1)
            down.append((x, b))
            b = R @ (b - A @ x)
        e = lu.solve(b)
        for k in reversed(range(len(levels))):
            (A, P, _), (x, b) = levels[k], down[k]
            x += P @ e
            for _ in range(1 if k == 0 else 4):
                gauss_seidel(*sweeps[k], x, b, A.shape[0] - 1, -1, -1)
            e = x
        return e.astype(np.float64)

    return spla.LinearOperator((n0, n0), matvec=apply, dtype=np.float64)


def _smoother(n: int):
    """``(gauss_seidel, arrays)`` for a hierarchy of ``n`` unknowns: the sweep kernel and ``arrays(A)``, the
    ``(indptr, indices, data)`` it takes (unsigned index views for numba: with signed indices its bounds
    wrap-around check makes the sweep 1.5x slower, measured).

    numba's sweep runs as fast as pyamg's on one thread; it gains only where two solves overlap, and both
    then share the memory bandwidth (the sweeps are memory-bound). Measured on the OT-RBM with two threads,
    warm: 81 k nodes 2.73 → 2.62 s, 248 k 9.2 → 8.8 s, 938 k 49.5 → 46.0 s. Loading numba and its
    compiled code costs ~0.5 s once per process, more than it gains below ~100 k unknowns per solve, so
    smaller hierarchies use pyamg's sweep unless the compiled one is already loaded.
    """
    if n >= COMPILED_SWEEP_MIN or "otrbm.fields.relax_kernel" in sys.modules:
        try:
            from .relax_kernel import sweep
        except ImportError:  # numba is an optional extra (otrbm[fast])
            pass
        else:
            return sweep, lambda A: (A.indptr.view(f"u{A.indptr.itemsize}"), A.indices.view(f"u{A.indices.itemsize}"),
                                     A.data)
    from pyamg.amg_core import gauss_seidel

    return gauss_seidel, lambda A: (A.indptr, A.indices, A.data)


def _jacobi_cg(A: sp.csr_matrix, tol: float, maxiter: int) -> Solve:
    d = A.diagonal()
    M = sp.diags(1.0 / d)
    return _krylov(A, M, tol, maxiter, "cg+jacobi")


def _petsc(A: sp.csr_matrix, tol: float, maxiter: int) -> Solve:
    """CG + BoomerAMG/GAMG in PETSc over the MPI ranks (rank 0's matrix partitioned and sent to its owners)."""
    from .petsc_channel import matrix_solver

    run, name = matrix_solver(A, tol, maxiter)

    def solve(b: np.ndarray) -> SolveInfo:
        x, its, res, secs = run(b)
        return SolveInfo(x, its, res, name, secs)

    return solve


BACKENDS: dict[str, Callable[[sp.csr_matrix, float, int], Solve]] = {
    "direct": _direct,
    "amg": _amg,
    "cg": _jacobi_cg,
    "petsc": _petsc,
}


def make_solver(A: sp.spmatrix, method: str = "auto", tol: float = 1e-10, maxiter: int = 2000,
                backend: str | None = None) -> tuple[Solve, str]:
    """Prepare a solver for SPD matrix ``A`` (set-up done once). Returns ``(solve, method)``.

    With the ``petsc`` backend (``backend="petsc"``, ``method="petsc"``, or ``auto`` inside
    :func:`use_backend`) the method is ``petsc`` whatever ``method`` says.
    """
    A = sp.csr_matrix(A)
    if resolve_backend(method, backend) == "petsc":
        method = "petsc"
    if method == "auto":
        method = "direct" if A.shape[0] <= DIRECT_LIMIT else "amg"
    if method not in BACKENDS:
        raise SolverError(f"unknown solver {method!r}. Fix: use one of auto, {', '.join(BACKENDS)}")
    if A.shape[0] == 0:
        return (lambda b: SolveInfo(np.zeros(0), 0, 0.0, method, 0.0)), method
    return BACKENDS[method](A, tol, maxiter), method
