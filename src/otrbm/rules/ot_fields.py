"""The OT-RBM fields stage: every Laplace–Dirichlet field of Doste et al. (2019) on a labelled mesh.

:func:`solve_ot_fields` returns an :class:`OTFields` (paper Sec. 2.3; equations
and conventions in the method notes §2):

1. **Φ** on the whole mesh (``lv_endo`` = −2, ``rv_endo`` = +1, ``epi`` = 0). A tet is
   LV when the mean of Φ over its nodes is negative, RV otherwise; a node takes the
   sign of Φ, and a node with Φ = 0 (epicardium) the sign of its tets' mean Φ; only
   the largest connected piece of each ventricle's tets is kept (islands of a few
   tets near the grooves, which would make that ventricle's Laplace problems
   singular, go to the other ventricle). The **septal interface** is the set of
   faces between an LV tet and an RV tet with no node on ``epi``.
2. On each ventricle's tets (zero flux across the interface): Ψ_basal (apex 0,
   inflow valve 1), Ψ_OT (apex 0, outflow valve 1), w (apex 1, inflow 1, outflow 0);
   ∇Ψ = w ∇Ψ_basal + (1 − w) ∇Ψ_OT (Eq. 1), or one field apex 0 / both valves 1
   (``longitudinal.mode = "single"``, the authors' public code).
3. **σ** on the whole mesh: interface 1, both endocardia 0.

The rules stage (:func:`otrbm.rules.ot_rbm.fibers_from_fields`) turns these into
fibres; solving the fields once and applying several rule sets (the sensitivity
study) costs one set of solves.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from ..errors import LabelError
from ..fields.gradients import GradientOperator
from ..fields.laplace import LaplaceOperator, solve_logged
from ..mesh.core import Mesh
from ..mesh.tags import FIBER_TAGS, RV_TAGS, is_lv_only
from ..mesh.topology import label_interface, label_touch, without_islands
from ..mesh.ventricles import LV, RV, VentricleFields
from .params import FiberParams

_VALVES = {LV: ("lv_apex", "mv", "av"), RV: ("rv_apex", "tv", "pv")}
_NAMES = {LV: "LV", RV: "RV"}


@dataclass
class OTFields:
    """The OT-RBM's Laplace fields and what the rules need from them (N nodes, M tets).

    ``phi`` Φ; ``ventricle`` (N,) and ``tet_ventricle`` (M,) 0 LV / 1 RV;
    ``interface_faces`` (F, 3) / ``interface_nodes`` the septal interface; per node of
    its own ventricle ``psi_basal``, ``psi_ot``, ``psi`` (= w Ψ_basal + (1 − w) Ψ_OT),
    ``w`` (clipped to [0, 1]); ``sigma`` σ ∈ [0, 1]; ``grad_phi`` and ``grad_psi``
    (N, 3) nodal gradients (1/mm; ∇Ψ of the node's own ventricle, Eq. 1, not yet
    repaired); ``interface_grad_psi`` (2, I, 3) and ``interface_w`` (2, I): the LV-side
    and RV-side ∇Ψ and w at the interface nodes (each ventricle's fields extend to the
    interface); ``edges``: the mesh edges weighted by length (mm, upper triangle);
    ``params``: the settings the fields were solved with; ``solves``/``timings``: log.
    """

    phi: np.ndarray
    ventricle: np.ndarray
    tet_ventricle: np.ndarray
    interface_faces: np.ndarray
    interface_nodes: np.ndarray
    psi_basal: np.ndarray
    psi_ot: np.ndarray
    psi: np.ndarray
    w: np.ndarray
    sigma: np.ndarray
    grad_phi: np.ndarray
    grad_psi: np.ndarray
    interface_grad_psi: np.ndarray
    interface_w: np.ndarray
    edges: sp.csr_matrix
    params: FiberParams
    solves: list[dict] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def depth(self) -> np.ndarray:
        """Transmural depth d ∈ [0, 1], 0 at the node's endocardium, 1 at the epicardium (from Φ)."""
        return transmural_depth(self.phi, self.ventricle, self.params)

    def ventricle_fields(self) -> VentricleFields:
        """The ventricle decomposition used downstream (regions, sites of origin)."""
        return VentricleFields(self.ventricle, self.tet_ventricle, self.w, self.interface_faces)


def transmural_depth(phi: np.ndarray, ventricle: np.ndarray, p: FiberParams) -> np.ndarray:
    """d = (Φ − Φ_LV,endo)/(Φ_epi − Φ_LV,endo) in the LV, (Φ_RV,endo − Φ)/(Φ_RV,endo − Φ_epi) in the RV."""
    tp = p.transmural
    d = np.where(
        ventricle == LV,
        (phi - tp.phi_lv_endo) / (tp.phi_epi - tp.phi_lv_endo),
        (tp.phi_rv_endo - phi) / (tp.phi_rv_endo - tp.phi_epi),
    )
    return np.clip(d, 0.0, 1.0)


def refuse_lv_only(mesh: Mesh) -> None:
    """Raise :class:`LabelError`, saying why and what to use instead, when ``mesh`` is an LV alone."""
    if is_lv_only(mesh) and mesh.has_tag("lv_endo"):
        raise LabelError(
            f"the OT-RBM cannot run on an LV-only mesh (missing: {', '.join(RV_TAGS)}): its rules are defined "
            "for a biventricle, on both ventricles with an inflow and an outflow valve each (LV mv + av, RV tv + "
            "pv; Doste et al. 2019), and this mesh has no right ventricle. Fix: use a baseline that runs on an "
            "LV: --method bayer or --method streeter (otrbm.fibers(method='bayer' or 'streeter')); or give "
            "a biventricular mesh"
        )


def check_labels(mesh: Mesh) -> None:
    """Raise :class:`LabelError` unless the OT-RBM's tags are present and apices lie off the valves."""
    refuse_lv_only(mesh)
    mesh.require(*FIBER_TAGS)
    for apex, inflow, outflow in _VALVES.values():
        a = mesh.nodes(apex)
        for valve in (inflow, outflow):
            if np.intersect1d(a, mesh.nodes(valve)).size:
                raise LabelError(
                    f"the {apex} lies inside the {valve} valve rim (shared nodes). Fix: pick the apex "
                    "away from the valves (`otrbm label` detects it as the point farthest from the valves)"
                )


def edge_graph(K: sp.csr_matrix, points: np.ndarray) -> sp.csr_matrix:
    """Mesh edges (the off-diagonal pattern of a stiffness matrix) weighted by their length (mm).

    Each edge is stored once (upper triangle, i < j): use it as an undirected graph.
    """
    n = K.shape[0]
    rows = np.repeat(np.arange(n, dtype=K.indices.dtype), np.diff(K.indptr))
    up = K.indices > rows
    r, c = rows[up], K.indices[up]
    d = points[r] - points[c]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(r, minlength=n), out=indptr[1:])
    return sp.csr_matrix((np.sqrt(np.einsum("ij,ij->i", d, d)), c, indptr), shape=K.shape)


def _ventricles(mesh: Mesh, phi: np.ndarray, grads: GradientOperator, p: FiberParams):
    """Node and tet ventricles from the sign of Φ − Φ_epi, and the septal interface (step 1)."""
    tets, n = mesh.tets, mesh.n_points
    rel = phi - p.transmural.phi_epi
    tet_rel = rel[tets].mean(axis=1)
    tet_ventricle = without_islands((tet_rel > 0).astype(np.int8), tets, n)
    node_mean = grads.average(tet_rel)
    node_v = np.where(rel != 0, rel > 0, node_mean > 0).astype(np.int8)
    touches = label_touch(tets, tet_ventricle, n)
    node_v[(node_v == RV) & ~touches[:, RV]] = LV
    node_v[(node_v == LV) & ~touches[:, LV]] = RV
    for v in (LV, RV):
        if not (tet_ventricle == v).any():
            raise LabelError(
                f"no {_NAMES[v]} tetrahedra: Φ has no {'negative' if v == LV else 'positive'} region. "
                "Fix: check that lv_endo and rv_endo are the right surfaces"
            )
    on_epi = np.zeros(n, dtype=bool)
    on_epi[mesh.nodes("epi")] = True
    interface_faces = label_interface(tets, tet_ventricle, n, exclude=on_epi, touched=touches)
    if len(interface_faces) == 0:
        raise LabelError(
            "no septal interface: no LV tet (Φ < 0) shares a face with an RV tet (Φ > 0) inside the wall. "
            "Fix: check the rv_endo label (it must include the RV septal surface)"
        )
    return node_v, tet_ventricle, interface_faces


def _dirichlet_sets(mesh: Mesh, v: int, domain: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Apex, inflow-valve and outflow-valve nodes of ventricle ``v`` inside its domain (mask over nodes)."""
    out = []
    apex_tag, in_tag, out_tag = _VALVES[v]
    for tag in (apex_tag, in_tag, out_tag):
        nodes = mesh.nodes(tag)
        inside = nodes[domain[nodes]]
        if len(inside) == 0:
            what = "apex" if tag == apex_tag else "valve"
            consequence = "has no outflow valve" if tag == out_tag else "fields are undefined"
            raise LabelError(
                f"the {_NAMES[v]} region (Φ {'<' if v == LV else '>'} 0) contains no node of the {what} "
                f"tag {tag!r}, so the {_NAMES[v]} {consequence}. "
                f"Fix: check that {tag!r} lies on the {_NAMES[v]} and that lv_endo/rv_endo are not swapped"
            )
        out.append(inside)
    return out[0], out[1], out[2]


def _ventricle_jobs(mesh: Mesh, p: FiberParams, op: LaplaceOperator, v: int) -> list[list[tuple]]:
    """One ventricle's Dirichlet problems on its operator ``op``, as independent jobs of
    ``(field name, dirichlet, keep)``: w, Ψ_basal and Ψ_OT one job each (three node sets: no solver set-up
    is kept), or w and the single Ψ in one job (the same node set: w's set-up is kept for Ψ)."""
    domain = np.zeros(mesh.n_points, dtype=bool)
    domain[op.domain_nodes] = True
    apex, inflow, outflow = _dirichlet_sets(mesh, v, domain)
    name = _NAMES[v].lower()
    w = (f"w_{name}", [(apex, 1.0), (inflow, 1.0), (outflow, 0.0)])
    if p.longitudinal.mode == "paper":
        return [[(*w, False)], [(f"psi_basal_{name}", [(apex, 0.0), (inflow, 1.0)], False)],
                [(f"psi_ot_{name}", [(apex, 0.0), (outflow, 1.0)], False)]]
    return [[(*w, True), (f"psi_{name}", [(apex, 0.0), (inflow, 1.0), (outflow, 1.0)], False)]]


def _combine(p: FiberParams, grads: GradientOperator, mask: np.ndarray, solved: list[np.ndarray]) -> tuple:
    """w (clipped), Ψ_basal, Ψ_OT, Ψ and nodal ∇Ψ (Eq. 1) of one ventricle from its solved fields."""
    w_c = np.clip(solved[0], 0.0, 1.0)
    if p.longitudinal.mode == "paper":
        basal, ot = solved[1], solved[2]
        g = w_c[:, None] * grads.nodal(basal, mask) + (1 - w_c[:, None]) * grads.nodal(ot, mask)
        return w_c, basal, ot, w_c * basal + (1 - w_c) * ot, g
    combined = solved[1]
    return w_c, combined, combined, combined, grads.nodal(combined, mask)


class _Done:
    """A finished result with a future's ``result()`` (the one-thread path)."""

    def __init__(self, value) -> None:
        self.value = value

    def result(self):
        return self.value


@contextmanager
def _workers(parallel: bool) -> Iterator:
    """``submit(fn) -> future``: on two threads when ``parallel``, else run at once (in call order)."""
    if not parallel:
        yield lambda fn: _Done(fn())
        return
    # BLAS limited to one thread here, once for both threads: the solvers' own per-solve limits would
    # otherwise save and restore each other's setting (BLAS threads change the rounding of CG's dots)
    with threadpool_limits(1, user_api="blas"), ThreadPoolExecutor(2, thread_name_prefix="otrbm-fields") as pool:
        yield pool.submit


def _timed_solves(op: LaplaceOperator, job: list[tuple]) -> tuple[list[np.ndarray], list, float]:
    """The solves of one job, one after the other: their values, their log entries and the wall time."""
    t0, log = time.perf_counter(), []
    values = [solve_logged(op, dirichlet, name, log, keep=keep) for name, dirichlet, keep in job]
    return values, log, time.perf_counter() - t0


def _longitudinal(mesh: Mesh, p: FiberParams, grads: GradientOperator, op_all: LaplaceOperator,
                  tet_ventricle: np.ndarray, node_v: np.ndarray, interface_nodes: np.ndarray, sigma_problem,
                  log: list, timings: dict) -> tuple[dict, np.ndarray]:
    """Step 2 per ventricle (zero flux across the interface), and σ (step 3, ``sigma_problem``) beside it.

    The seven solves are independent: with ``solver.threads = 2`` (the default), two or more cores and
    the serial backend they run as separate jobs on two threads, largest first: σ (the whole mesh; while
    the ventricles' matrices are made), the LV's, the RV's. No set-up is kept that no later solve reuses,
    so at most two hierarchies are alive at once. Each ventricle's nodal gradients are taken on this
    thread once its solves are done. scipy's kernels and the compiled smoother release the GIL. The results
    are the same bit for bit as one after the other, and the log keeps the one-thread order.
    """
    pts, tets, n = mesh.points, mesh.tets, mesh.n_points
    tol, method = p.solver.tol, p.solver.method
    shared = (grads.G, grads.volumes)
    masks = [tet_ventricle == v for v in (LV, RV)]
    threads = min(p.solver.threads, os.cpu_count() or 1)
    parallel = threads > 1 and op_all.backend != "petsc"
    with _workers(parallel) as submit:
        sigma_job = submit(lambda: _timed_solves(op_all, [("sigma", sigma_problem, False)]))
        lv_op = LaplaceOperator(pts, tets, tet_mask=masks[LV], solver=method, tol=tol, gradients=shared)
        jobs = {LV: [submit(lambda j=j: _timed_solves(lv_op, j)) for j in _ventricle_jobs(mesh, p, lv_op, LV)]}
        # stiffness is additive over tets: the RV matrix is the whole-mesh one minus the LV's
        rv_op = LaplaceOperator(pts, tets, tet_mask=masks[RV], solver=method, tol=tol, gradients=shared,
                                matrix=(op_all.K - lv_op.K).tocsr())
        jobs[RV] = [submit(lambda j=j: _timed_solves(rv_op, j)) for j in _ventricle_jobs(mesh, p, rv_op, RV)]
        per_v = {}
        for v, o in ((LV, lv_op), (RV, rv_op)):
            done = [job.result() for job in jobs[v]]
            o.release()
            t0 = time.perf_counter()
            per_v[v] = _combine(p, grads, masks[v], [x for values, _, _ in done for x in values])
            timings[f"fields_{_NAMES[v].lower()}"] = sum(s for _, _, s in done) + time.perf_counter() - t0
            for _, entries, _ in done:
                log.extend(entries)
        (sigma,), sigma_log, sigma_s = sigma_job.result()
    op_all.release()  # the PETSc backend's set-up (the serial one kept none)
    log.extend(sigma_log)
    psi_basal, psi_ot, psi, w = (np.zeros(n) for _ in range(4))
    grad_psi = np.zeros((n, 3))
    i_grad = np.zeros((2, len(interface_nodes), 3))
    i_w = np.zeros((2, len(interface_nodes)))
    for v, (w_c, basal, ot, combined, g) in per_v.items():
        own = node_v == v
        psi_basal[own], psi_ot[own], psi[own], w[own] = basal[own], ot[own], combined[own], w_c[own]
        grad_psi[own] = g[own]
        i_grad[v], i_w[v] = g[interface_nodes], w_c[interface_nodes]
    timings["sigma"] = sigma_s
    return {"psi_basal": psi_basal, "psi_ot": psi_ot, "psi": psi, "w": w, "grad_psi": grad_psi, "i_grad": i_grad,
            "i_w": i_w}, np.clip(sigma, 0.0, 1.0)


def solve_ot_fields(mesh: Mesh, params: FiberParams | None = None) -> OTFields:
    """Solve Φ, the per-ventricle Ψ_basal, Ψ_OT, w and σ on a labelled mesh (8 Laplace solves).

    The mesh needs the tags of :data:`otrbm.mesh.tags.FIBER_TAGS`. Only the
    ``transmural``, ``longitudinal`` and ``solver`` settings of ``params`` matter here.

    Examples
    --------
    >>> from otrbm.meshing.heart import generate_heart
    >>> f = solve_ot_fields(generate_heart(size=3.0))
    >>> bool(f.phi.min() >= -2.0 - 1e-6 and f.phi.max() <= 1.0 + 1e-6)
    True
    """
    p = params or FiberParams()
    timings: dict[str, float] = {}
    log: list[dict] = []
    start = time.perf_counter()
    check_labels(mesh)
    pts, tets = mesh.points, mesh.tets
    tol, method = p.solver.tol, p.solver.method

    t = time.perf_counter()
    grads = GradientOperator(pts, tets)
    shared = (grads.G, grads.volumes)
    op_all = LaplaceOperator(pts, tets, solver=method, tol=tol, gradients=shared)
    tp = p.transmural
    dir_phi = []
    if tp.valve_condition == "endocardial":
        dir_phi += [(mesh.nodes(v), tp.phi_lv_endo) for v in ("mv", "av")]
        dir_phi += [(mesh.nodes(v), tp.phi_rv_endo) for v in ("tv", "pv")]
    dir_phi += [(mesh.nodes("epi"), tp.phi_epi), (mesh.nodes("lv_endo"), tp.phi_lv_endo),
                (mesh.nodes("rv_endo"), tp.phi_rv_endo)]
    phi = solve_logged(op_all, dir_phi, "phi", log, keep=False)  # σ uses other Dirichlet nodes
    op_all.release()  # the PETSc backend's set-up
    timings["phi"] = time.perf_counter() - t

    t = time.perf_counter()
    node_v, tet_ventricle, interface_faces = _ventricles(mesh, phi, grads, p)
    interface_nodes = np.unique(interface_faces)
    timings["ventricles"] = time.perf_counter() - t

    sigma_problem = [(interface_nodes, 1.0), (mesh.nodes("lv_endo"), 0.0), (mesh.nodes("rv_endo"), 0.0)]
    t = time.perf_counter()
    lon, sigma = _longitudinal(mesh, p, grads, op_all, tet_ventricle, node_v, interface_nodes, sigma_problem,
                               log, timings)
    timings["longitudinal_and_sigma"] = time.perf_counter() - t
    t = time.perf_counter()
    grad_phi = grads.nodal(phi)
    edges = edge_graph(op_all.K, pts)
    timings["gradients"] = time.perf_counter() - t
    timings["fields"] = time.perf_counter() - start  # wall time: fields_lv, fields_rv and sigma overlap
    return OTFields(
        phi=phi, ventricle=node_v, tet_ventricle=tet_ventricle, interface_faces=interface_faces,
        interface_nodes=interface_nodes, psi_basal=lon["psi_basal"], psi_ot=lon["psi_ot"], psi=lon["psi"],
        w=lon["w"], sigma=sigma,
        grad_phi=grad_phi, grad_psi=lon["grad_psi"], interface_grad_psi=lon["i_grad"], interface_w=lon["i_w"],
        edges=edges, params=p, solves=log, timings=timings,
    )


def ventricle_fields_for(mesh: Mesh, params: FiberParams | None = None) -> tuple[VentricleFields, str]:
    """The ventricle decomposition of ``mesh``: from its point data when ``otrbm fibers`` wrote it, else solved.

    Returns ``(fields, source)`` with ``source`` ``"point data"`` or ``"computed"``.
    """
    if "ventricle" in mesh.point_data and "w" in mesh.point_data:
        return VentricleFields.from_point_data(mesh), "point data"
    return solve_ot_fields(mesh, params).ventricle_fields(), "computed"
