"""Anisotropic eikonal activation on tetrahedra: a vectorised fast iterative method (FIM) and a compiled ordered one.

Equation: ``sqrt(∇T · V ∇T) = 1`` with the squared-speed tensor
``V = v_t² I + (v_l² − v_t²) f fᵀ`` per tet (speeds in m/s = mm/ms, T in ms);
a straight segment ``e`` (mm) is crossed in ``‖e‖ = sqrt(eᵀ V⁻¹ e)`` ms.
Sources: the stimulated nodes, ``T = start``.

Discretisation (Fu, Kirby & Whitaker 2013): T is P1 on each tet, and the local
update of vertex ``v`` from the opposite face ``(a, b, c)`` is the exact
minimum over points ``p`` of that triangle of ``T(p) + ‖x_v − p‖``
(Hopf–Lax), with T linear on the triangle. The objective is convex, so the
constrained minimum is the smallest feasible one of seven closed forms:
the stationary point inside the triangle, on each of its three edges, and
its three vertices (the last three alone would be edge-graph Dijkstra).
All of them need only the six squared metric edge lengths of the tet,
``ℓ²_ij = (x_i − x_j)ᵀ V⁻¹ (x_i − x_j)``, which are computed once.

Engines (``engine=``; both stop at the same discrete fixed point, to the tolerance):

* ``"numpy"``, the reference: Jacobi sweeps restricted to the tets around the nodes that
  changed in the previous sweep and lie within a band (≈ 1.5 edge travel times) of the earliest
  of them, so the sweeps follow the front roughly in time order; a vertex is recomputed only
  when one of its tet neighbours changed and it is later than the earliest of them. Values only
  decrease, so it stops (all changes below ``tol`` ms). Every step is a numpy array operation
  over the active tets.
* ``"numba"``: a compiled label-correcting ordered method (Dijkstra with re-insertion, the same
  closed forms; :mod:`~otrbm.simulate.eikonal_kernel`), about 5–8 times faster; numba is an
  optional dependency (``pip install 'otrbm[fast]'``).
* ``"auto"`` (default): numba when it is installed, else numpy.

Nodes and tets are renumbered inside the model along a Morton curve for memory locality (the
result is the same to the bit). Memory is O(tets): 10 floats per tet (ℓ² of the six edges and a
lower bound of each vertex's height over its opposite face), the tets and the node→tet incidence.

Speeds: ``params.v_l`` / ``params.v_t``, which default to the shared conduction
velocity ``cv`` and ``cv / speed ratio`` (:mod:`otrbm.simulate.params`), the same
targets the monodomain's conductivities are calibrated to. The result's ``info``
carries the same summary fields as the monodomain's (total activation time,
fraction activated; :meth:`~otrbm.simulate.results.ActivationResult.stats`).
"""

from __future__ import annotations

import importlib.util
import sys
import time
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from ..errors import ParameterError, SolverError
from ..mesh.core import Mesh
from ..mesh.ordering import inverse, morton_order
from ..mesh.topology import TET_EDGES
from .model import EPModel
from .params import EPParams
from .results import ActivationResult
from .stimulus import Stimulus

# edge index of the local vertex pair (i, j)
_EDGE = np.full((4, 4), -1, dtype=np.int64)
for _k, (_i, _j) in enumerate(TET_EDGES):
    _EDGE[_i, _j] = _EDGE[_j, _i] = _k
#: for each local vertex v: the opposite face (a, b, c)
_OPPOSITE = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])

_CHUNK = 16_384  # tets per chunk of element-wise work: the temporaries stay in cache
#: default width of the propagation band, in median edge travel times (1–2 is fastest)
BAND_EDGES = 1.5


def metric_edge_lengths(points: np.ndarray, tets: np.ndarray, f: np.ndarray, v_l: float, v_t: float,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Squared travel times ``ℓ²`` (M, 6) in ms² of the six tet edges (order of ``TET_EDGES``).

    ``ℓ² = |e|²/v_t² + (1/v_l² − 1/v_t²)(e·f)²`` for unit fibre ``f`` per tet. ``out``: an (M, 6) array
    (or view) to write them into. Coordinates are gathered per component, (c, 4) per chunk of tets: 2x
    faster than gathering (c, 3) rows (measured at 384 k tets).
    """
    out = np.empty((len(tets), 6)) if out is None else out
    a, b = 1.0 / v_t**2, 1.0 / v_l**2 - 1.0 / v_t**2
    cols = [points[:, k] for k in range(3)]
    for s in range(0, len(tets), _CHUNK):
        t = tets[s : s + _CHUNK]
        X, Y, Z = (c[t] for c in cols)  # (c, 4) vertex coordinates
        ff = f[s : s + _CHUNK]
        proj = X * ff[:, :1] + Y * ff[:, 1:2] + Z * ff[:, 2:]  # x·f per vertex
        o = out[s : s + _CHUNK]
        for k, (i, j) in enumerate(TET_EDGES):
            ex, ey, ez = X[:, j] - X[:, i], Y[:, j] - Y[:, i], Z[:, j] - Z[:, i]
            ef = proj[:, j] - proj[:, i]
            o[:, k] = a * (ex * ex + ey * ey + ez * ez) + b * (ef * ef)
    return out


def _edge_update(Tj, Tk, A, C, Lvk):
    """Minimum over the segment from vertex j to k of ``T + distance`` to v (inf where not interior).

    ``A = ℓ²_jk``, ``C = ℓ²_vj``, ``Lvk = ℓ²_vk``. With ``dT = T_k − T_j``,
    ``B = e·w`` (polarisation), ``den = A − dT²`` and ``disc = AC − B²`` the stationary
    point is ``s = (B − dT r)/A`` with ``r = sqrt(disc/den)``, which is also the
    distance there, so the value is ``T_j + s dT + r``.
    """
    dT = Tk - Tj
    B = 0.5 * (A + C - Lvk)
    den = A - dT * dT
    r = np.sqrt(np.maximum(A * C - B * B, 0.0) / den)  # nan where den < 0 (no interior minimum)
    s = (B - dT * r) / A
    return np.where((s > 0) & (s < 1), Tj + s * dT + r, np.inf)


def _face_update(Ta, Tb, Tc, Lab, Lac, Lbc, Lva, Lvb, Lvc):
    """Minimum over the interior of triangle (a, b, c) of ``T + distance`` to v (inf where not interior)."""
    G11, G22 = Lac, Lbc
    G12 = 0.5 * (Lac + Lbc - Lab)
    det = G11 * G22 - G12 * G12
    inv = 1.0 / np.where(det > 0, det, np.nan)
    b1 = 0.5 * (Lac + Lvc - Lva)
    b2 = 0.5 * (Lbc + Lvc - Lvb)
    d1, d2 = Ta - Tc, Tb - Tc
    # G⁻¹ = [[G22, −G12], [−G12, G11]] / det
    bGb = (G22 * b1 * b1 - 2.0 * G12 * b1 * b2 + G11 * b2 * b2) * inv
    dGd = (G22 * d1 * d1 - 2.0 * G12 * d1 * d2 + G11 * d2 * d2) * inv
    r = np.maximum(Lvc - bGb, 0.0)
    sq = np.sqrt(r / np.where(dGd < 1.0, 1.0 - dGd, np.nan))
    y1, y2 = b1 - d1 * sq, b2 - d2 * sq
    l1 = (G22 * y1 - G12 * y2) * inv
    l2 = (G11 * y2 - G12 * y1) * inv
    val = Tc + l1 * d1 + l2 * d2 + sq
    ok = (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
    return np.where(ok, val, np.inf)


#: per local vertex v: the columns of ℓ² for the pairs (v,a), (v,b), (v,c), (a,b), (a,c), (b,c)
_LCOLS = np.array([[_EDGE[v, a], _EDGE[v, b], _EDGE[v, c], _EDGE[a, b], _EDGE[a, c], _EDGE[b, c]]
                   for v, (a, b, c) in enumerate(_OPPOSITE)])


def local_update(Tabc: np.ndarray, L: np.ndarray, R: np.ndarray | None = None) -> np.ndarray:
    """Tetrahedral update of a vertex v from its opposite face (a, b, c).

    ``Tabc``: (m, 3) times of a, b, c (ms, inf if unknown); ``L``: (m, 6) squared
    travel times ℓ² of the pairs (v,a), (v,b), (v,c), (a,b), (a,c), (b,c); ``R``:
    optionally (m, 3) their square roots for the first three pairs (ms). Returns the
    candidate time of v (m,) (inf where no finite neighbour).
    """
    Ta, Tb, Tc = Tabc[:, 0], Tabc[:, 1], Tabc[:, 2]
    Lva, Lvb, Lvc, Lab, Lac, Lbc = (L[:, k] for k in range(6))
    R = np.sqrt(L[:, :3]) if R is None else R
    best = np.minimum(np.minimum(Ta + R[:, 0], Tb + R[:, 1]), Tc + R[:, 2])
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        best = np.minimum(best, _edge_update(Ta, Tb, Lab, Lva, Lvb))
        best = np.minimum(best, _edge_update(Ta, Tc, Lac, Lva, Lvc))
        best = np.minimum(best, _edge_update(Tb, Tc, Lbc, Lvb, Lvc))
        best = np.minimum(best, _face_update(Ta, Tb, Tc, Lab, Lac, Lbc, Lva, Lvb, Lvc))
    return best


ENGINES = ("auto", "numba", "numpy")


def numba_available() -> bool:
    """Whether numba is installed (looked up only: it is imported when the numba engine first runs)."""
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


def resolve_engine(engine: str, model: str = "eikonal") -> str:
    """``"numba"`` or ``"numpy"`` for ``engine`` (``"auto"``: numba when it is installed) of ``model``."""
    if engine not in ENGINES:
        raise ParameterError(f"{model} engine = {engine!r} is not one of {', '.join(ENGINES)}; use e.g. engine='auto'")
    if engine == "auto":
        return "numba" if numba_available() else "numpy"
    if engine == "numba" and not numba_available():
        raise ParameterError(f"{model} engine = 'numba' needs numba, which is not installed here; "
                             "install it (pip install 'otrbm[fast]', or pip install numba) or use engine='numpy'")
    return engine


def load_kernel(index_dtype: np.dtype):
    """(the numba kernel module or None, seconds to import and compile it here, why it is None).

    The seconds are those of this call: the first in a process imports numba and compiles (or loads
    from numba's on-disk cache) the kernel for ``index_dtype``; later calls cost nothing.
    """
    t0 = time.perf_counter()
    first = f"{__package__}.eikonal_kernel" not in sys.modules
    try:
        from . import eikonal_kernel as kernel
    except ImportError as e:  # numba installed but broken (e.g. a NumPy it does not support)
        return None, 0.0, f"numba does not import: {e}"
    seconds = time.perf_counter() - t0 if first else 0.0
    return kernel, seconds + kernel.compile_seconds(index_dtype), ""


class Eikonal(EPModel):
    """Eikonal model on a mesh with fibres; :meth:`solve` computes activation times.

    ``fibers``: nodal (N, 3) or per-tet (M, 3) unit directions (sign-free);
    ``params.v_l`` / ``params.v_t``: speeds along / across the fibres (m/s).
    ``engine``: ``"numba"`` (compiled label-correcting ordered method,
    :mod:`~otrbm.simulate.eikonal_kernel`), ``"numpy"`` (the vectorised FIM, the reference) or
    ``"auto"`` (numba when it is installed, else numpy); :meth:`solve` may override it per call.
    Both stop at the same discrete fixed point of :func:`local_update` (to the tolerance).
    Internally nodes and tets are renumbered for memory locality (:func:`otrbm.mesh.ordering.morton_order`).
    """

    model = "eikonal"
    setup_timing = "setup"

    def __init__(self, mesh: Mesh, fibers: np.ndarray, params: EPParams | None = None,
                 per_tet: bool | None = None, engine: str = "auto") -> None:
        #: the engine :meth:`solve` uses by default ("numba" or "numpy")
        self.engine = resolve_engine(engine)
        self._auto = engine == "auto"
        super().__init__(mesh, fibers, params, per_tet)

    def _assemble(self, f: np.ndarray) -> None:
        mesh, p = self.mesh, self.params
        n, m = mesh.n_points, mesh.n_tets
        idx = np.int32 if 4 * m < 2**31 - 1 else np.int64
        self._perm, tord = morton_order(mesh.points, mesh.tets)
        self._tet_rank = inverse(tord)  # new index of each original tet
        tets = mesh.tets[tord]  # in the internal order, the mesh's node numbers
        # per tet: ℓ² (ms²) of the six edges (TET_EDGES), then lower bounds of its four vertices' heights
        # over their opposite faces (ms; filled by the numba engine on its first run, 0 = no bound)
        self._LH = np.zeros((m, 10))
        metric_edge_lengths(mesh.points, tets, f[tord], p.v_l, p.v_t, out=self._LH[:, :6])
        self._tets = inverse(self._perm).astype(idx)[tets]  # (M, 4) in the internal numbering
        del tets
        self._heights = False
        # node -> tets incidence (CSR, each node's tets in increasing order): a counting sort in scipy
        flat = self._tets.reshape(-1)
        tet_of = np.repeat(np.arange(m, dtype=idx), 4)
        incidence = sp.csr_matrix((np.ones(len(flat), dtype=np.int8), (flat, tet_of)), shape=(n, m))
        self._tet_of = incidence.indices.astype(idx, copy=False)
        self._indptr = incidence.indptr.astype(idx, copy=False)
        self._mark = np.zeros(m, dtype=bool)

    @property
    def L(self) -> np.ndarray:  # noqa: N802 (the equations' name; an attribute before)
        """Squared edge travel times ℓ² (M, 6), ms², per tet of the mesh (a copy)."""
        return self._LH[self._tet_rank, :6]

    @property
    def R(self) -> np.ndarray:  # noqa: N802
        """Edge travel times ℓ (M, 6), ms, per tet of the mesh (a copy)."""
        return np.sqrt(self.L)

    def _tets_around(self, nodes: np.ndarray) -> np.ndarray:
        """Sorted unique (internal) tets containing any of the internal ``nodes``."""
        starts = self._indptr[nodes].astype(np.int64)
        lens = self._indptr[nodes + 1] - starts
        total = int(lens.sum())
        if total == 0:
            return np.zeros(0, dtype=np.int64)
        offsets = np.repeat(starts - np.cumsum(lens) + lens, lens) + np.arange(total)
        self._mark[self._tet_of[offsets]] = True
        act = np.flatnonzero(self._mark)
        self._mark[act] = False
        return act

    def edge_time(self) -> float:
        """Median travel time (ms) along a tet edge."""
        size = 6 * self.mesh.n_tets
        step = max(1, size // 100_000)
        i = np.arange(0, size, step)  # the same sample as of the mesh's tet order
        return float(np.median(np.sqrt(self._LH[self._tet_rank[i // 6], i % 6])))

    def solve(self, stimuli: Stimulus | Sequence[Stimulus], band: float | None = None, tol: float = 1e-7,
              max_sweeps: int | None = None, engine: str | None = None) -> ActivationResult:
        """Activation times (ms) from ``stimuli`` (their nodes start at their ``start`` time).

        ``band`` (ms, default :data:`BAND_EDGES` median edge travel times; numpy engine only): each
        sweep propagates only the changed nodes within ``band`` of the earliest changed node, which
        keeps the work close to that of an ordered (fast-marching) method; ``inf`` gives the
        plain FIM. ``tol`` (ms): changes below it are not propagated. ``max_sweeps`` (default
        ``20 N + 100``): the iteration fails past it (numba engine: past ``max_sweeps · N`` heap pops).
        ``engine``: overrides the model's (see :class:`Eikonal`). ``info["engine"]`` says which ran
        (``"auto"`` falls back to numpy, with ``info["engine_fallback"]`` saying why, where numba is
        installed but does not import); with numba, ``info["seconds"]["jit"]`` is the time to import
        numba and compile (or load from its cache) the kernel, non-zero on a process's first call
        only, and ``info["seconds"]["solve"]`` the rest.
        """
        t0 = time.perf_counter()
        n = self.mesh.n_points
        auto = self._auto if engine is None else engine == "auto"
        engine = self.engine if engine is None else resolve_engine(engine)
        stims = self._stimuli(stimuli)
        T = np.full(n, np.inf)
        for s in stims:
            T[s.nodes] = np.minimum(T[s.nodes], s.start)
        T = T[self._perm]  # internal numbering
        max_sweeps = max_sweeps if max_sweeps is not None else 20 * n + 100
        info: dict = {"engine": engine, "v_l": self.params.v_l, "v_t": self.params.v_t}
        jit = {}
        if engine == "numba":
            kernel, jit["jit"], why = load_kernel(self._tets.dtype)
            if kernel is None and not auto:
                raise ParameterError(f"eikonal engine = 'numba': {why}; reinstall numba or use engine='numpy'")
            if kernel is None:
                info.update(engine="numpy", engine_fallback=why)
            else:
                self._march(kernel, T, tol, max_sweeps, info)
        if info["engine"] == "numpy":
            self._sweeps(T, BAND_EDGES * self.edge_time() if band is None else float(band), tol, max_sweeps, info)
        out = np.empty(n)
        out[self._perm] = T
        # the iteration settles: every node connected to a stimulus has its time
        info["stop"] = "complete"
        info.update(self._run_info(stims, solve=time.perf_counter() - t0 - sum(jit.values()), **jit))
        return self._result(out, info)

    def _march(self, kernel, T: np.ndarray, tol: float, max_sweeps: int, info: dict) -> None:
        """The numba engine on ``T`` in place (:func:`otrbm.simulate.eikonal_kernel.march`)."""
        if not self._heights:
            kernel.fill_heights(self._LH)
            self._heights = True
        max_pops = int(max_sweeps) * max(len(T), 1)
        pops, evaluations, settled = kernel.march(T, self._tets, self._LH, self._indptr, self._tet_of, float(tol),
                                                  max_pops)
        if not settled:
            raise SolverError(f"the eikonal iteration did not settle within {max_pops} heap pops "
                              f"(max_sweeps = {max_sweeps} per node)")
        info.update(band_ms=None, sweeps=None, pops=int(pops), requeued=int(pops - np.isfinite(T).sum()),
                    local_updates=int(evaluations))

    def _sweeps(self, T: np.ndarray, band: float, tol: float, max_sweeps: int, info: dict) -> None:
        """The numpy engine (banded Jacobi FIM) on ``T`` in place."""
        n = len(T)
        pending = np.isfinite(T)
        changed = np.zeros(n, dtype=bool)
        tets = self._tets
        sweeps = 0
        updates = 0
        while True:
            idx = np.flatnonzero(pending)
            if len(idx) == 0:
                break
            sweeps += 1
            if sweeps > max_sweeps:
                raise SolverError(f"the eikonal iteration did not settle within {max_sweeps} sweeps")
            Ti = T[idx]
            front = idx[Ti <= Ti.min() + band]
            pending[front] = False
            changed[front] = True
            act = self._tets_around(front)
            nt = tets[act]  # (m, 4)
            T4 = T[nt]
            ch4 = changed[nt]
            # vertex v of a tet needs an update only if one of its three neighbours changed, and
            # only if it is later than the earliest of them (every candidate exceeds that time)
            n_changed_others = ch4.sum(axis=1, keepdims=True) - ch4
            m01 = np.minimum(T4[:, 0], T4[:, 1])
            m23 = np.minimum(T4[:, 2], T4[:, 3])
            min_others = np.stack([np.minimum(T4[:, 1], m23), np.minimum(T4[:, 0], m23),
                                   np.minimum(m01, T4[:, 3]), np.minimum(m01, T4[:, 2])], axis=1)
            rows, vs = np.nonzero((n_changed_others > 0) & (T4 > min_others))
            changed[front] = False
            if len(rows) == 0:
                continue
            base = T4.shape[1] * rows[:, None]
            Tabc = np.take(T4, base + _OPPOSITE[vs])
            Lv = np.take(self._LH, 10 * act[rows][:, None] + _LCOLS[vs])
            cand = local_update(Tabc, Lv, np.sqrt(Lv[:, :3]))
            updates += len(rows)
            T_new = T.copy()
            np.minimum.at(T_new, nt[rows, vs], cand)
            improved = T_new < T - tol
            T[improved] = T_new[improved]
            pending |= improved
        info.update(band_ms=band, sweeps=sweeps, local_updates=updates)


def solve_eikonal(
    mesh: Mesh,
    fibers: np.ndarray,
    stimuli: Stimulus | Sequence[Stimulus],
    params: EPParams | None = None,
    engine: str = "auto",
) -> ActivationResult:
    """Set up and solve in one call (see :class:`Eikonal`)."""
    return Eikonal(mesh, fibers, params, engine=engine).solve(stimuli)
