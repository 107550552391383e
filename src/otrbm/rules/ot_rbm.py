"""The OT-RBM rules stage (Doste et al. 2019): local basis, α/β rules per ventricle and outflow tract, septum.

:func:`compute_fibers` = :func:`fibers_from_fields` (:func:`otrbm.rules.ot_fields.solve_ot_fields`):
the fields stage solves the Laplace problems, this stage builds the basis e_l, e_t,
e_c (Eq. 2; zero or degenerate directions repaired from valid neighbours), the
angles α/β linear in depth d and w (Eqs. 3–4; the outflow-tract angle taken as the
equivalent axis nearest the ventricle's, ``interpolation.outflow_axis``), the septal
blend α_final = α(1 − σ) + α_septal σ (Eq. 5) and the rotation
(:mod:`otrbm.rules.rotation`). Equations and conventions: method notes §3.

Septal modes: ``continuity`` — α_septal on the LV side is the LV rule's value at the
nearest interface node (along mesh edges); on the RV side it is that same fibre
expressed in the RV basis (the LV angle corrected by the rotation between the LV and
RV bases), so the two sides meet without a jump. β is blended the same way (the
paper writes Eq. 5 for α only; without β the tilt would jump). ``discontinuity`` adds
a prescribed angle on the RV side; ``none`` skips the blend.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from ..mesh.core import Mesh
from ..mesh.topology import TET_EDGES
from ..mesh.ventricles import LV, REGION_NAMES, RV, VentricleFields
from .ot_fields import OTFields, solve_ot_fields, transmural_depth
from .params import AngleSet, FiberParams
from .repair import fill_from_neighbours, repair_directions
from .result import RuleResult
from .rotation import axis_angle_deg, helix_angle, measured_angles, normalize, orthonormal_basis, rotate_basis

#: region codes of the ``region`` output array
REGIONS = dict(REGION_NAMES)


@dataclass(kw_only=True)
class FiberResult(RuleResult):
    """OT-RBM fibres and every intermediate field, as plain arrays (N = nodes).

    Besides :class:`~otrbm.rules.result.RuleResult`'s arrays (``alpha``, ``beta`` in the
    paper's convention): ``phi``, ``w``, ``sigma``, ``psi_basal``, ``psi_ot``, ``psi``
    (N,); ``region`` codes in :data:`REGIONS` (outflow tract where w <
    ``regions.ot_w_threshold``, septum where σ ≥ ``regions.septum_sigma_threshold``,
    else the ventricle); ``interface_nodes``/``interface_faces``: the septal
    interface; ``septal_jump``: angle (degrees) between the LV-side and RV-side limits
    of the fibre at each interface node (0 with septal continuity).
    """

    method: str = "otrbm"
    phi: np.ndarray
    w: np.ndarray
    sigma: np.ndarray
    psi_basal: np.ndarray
    psi_ot: np.ndarray
    psi: np.ndarray
    interface_nodes: np.ndarray
    interface_faces: np.ndarray
    septal_jump: np.ndarray

    REGIONS: ClassVar[dict[int, str]] = REGIONS
    POINT_FIELDS: ClassVar[tuple[str, ...]] = ("fiber", "sheet", "normal", "phi", "depth", "w", "sigma", "psi_basal",
                                               "psi_ot", "ventricle", "region", "alpha", "beta", "helix", "e_l",
                                               "e_t", "e_c")

    def ventricle_fields(self) -> VentricleFields:
        """The ventricle decomposition (node/tet ventricle, w, septal interface) for regions and sites."""
        return VentricleFields.from_result(self)

    def _extra_summary(self) -> dict:
        jump = self.septal_jump
        if not len(jump):
            return {"septal_jump_deg": None}
        return {"septal_jump_deg": {"p50": float(np.percentile(jump, 50)), "p95": float(np.percentile(jump, 95))}}


def _nearest_axis(a1: float, a0: float, b0: float) -> tuple[float, float]:
    """The representative (α0 + 180k, ±β0) of the fibre axis (α0, β0) whose α is nearest a1."""
    k = round((a1 - a0) / 180.0)
    return a0 + 180.0 * k, (-b0 if k % 2 else b0)


def _angles(rule: AngleSet, ot: AngleSet, w: np.ndarray, d: np.ndarray,
            nearest: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """α, β (degrees) linear in w (1 → ventricle rule, 0 → outflow tract) and in depth d (0 endo, 1 epi).

    With ``nearest`` the outflow-tract values are first replaced by the equivalent
    axis nearest the ventricle's values (``interpolation.outflow_axis``).
    """
    oa_endo, ob_endo, oa_epi, ob_epi = ot.alpha_endo, ot.beta_endo, ot.alpha_epi, ot.beta_epi
    if nearest:
        oa_endo, ob_endo = _nearest_axis(rule.alpha_endo, oa_endo, ob_endo)
        oa_epi, ob_epi = _nearest_axis(rule.alpha_epi, oa_epi, ob_epi)
    a_endo = w * rule.alpha_endo + (1 - w) * oa_endo
    a_epi = w * rule.alpha_epi + (1 - w) * oa_epi
    b_endo = w * rule.beta_endo + (1 - w) * ob_endo
    b_epi = w * rule.beta_epi + (1 - w) * ob_epi
    return a_endo * (1 - d) + a_epi * d, b_endo * (1 - d) + b_epi * d


def compute_fibers(mesh: Mesh, params: FiberParams | None = None) -> FiberResult:
    """Run the OT-RBM on a labelled mesh (tags as in :data:`otrbm.mesh.tags.FIBER_TAGS`).

    Examples
    --------
    >>> from otrbm.meshing.heart import generate_heart
    >>> r = compute_fibers(generate_heart(size=3.0))
    >>> bool(np.allclose(np.linalg.norm(r.fiber, axis=1), 1.0))
    True
    """
    t0 = time.perf_counter()
    fields = solve_ot_fields(mesh, params)
    result = fibers_from_fields(fields, params)
    result.timings["total"] = time.perf_counter() - t0
    return result


def fibers_from_fields(fields: OTFields, params: FiberParams | None = None) -> FiberResult:
    """The rules stage on solved fields: basis, α/β, septal blend, rotation.

    ``params`` gives the rules (angles, interpolation, septum, trabeculae, regions);
    the field settings (transmural values, longitudinal mode) are those the fields
    were solved with (``fields.params``). Cheap next to the solves: apply several rule
    sets to one :class:`OTFields` for a sensitivity study.
    """
    p = params or fields.params
    f = fields
    timings = dict(f.timings)
    t0 = time.perf_counter()
    node_v, phi = f.ventricle, f.phi

    t = time.perf_counter()
    adj = functools.partial(_same_ventricle_adjacency, f.edges, node_v)  # built only if a repair is needed
    grad_psi, bad_l = repair_directions(f.grad_psi, adj)
    e_l, _ = normalize(grad_psi)
    e_t, bad_t = _transverse(f.grad_phi, e_l, adj)
    e_c = np.cross(e_l, e_t)
    depth = f.depth
    timings["basis"] = time.perf_counter() - t

    t = time.perf_counter()
    alpha, beta = np.zeros(len(phi)), np.zeros(len(phi))
    rules = {LV: (p.lv, p.lvot), RV: (p.rv, p.rvot)}
    nearest = p.interpolation.outflow_axis == "nearest"
    for v in (LV, RV):
        own = node_v == v
        alpha[own], beta[own] = _angles(*rules[v], f.w[own], depth[own], nearest)
    if p.trabeculae.enabled:
        alpha = _trabeculae(alpha, depth, np.linalg.norm(f.grad_phi, axis=1), node_v, p)

    limits = _interface_limits(f, rules, p)
    septal_jump = axis_angle_deg(limits[4], limits[5])
    if p.septum.mode != "none":
        alpha, beta = _septum(alpha, beta, f.sigma, node_v, f.interface_nodes, limits, f.edges)
    fiber, sheet, normal = rotate_basis(e_l, e_t, e_c, alpha, beta)
    outward = np.where((node_v == LV)[:, None], e_t, -e_t)
    helix = helix_angle(fiber, e_l, outward)
    timings["rules"] = time.perf_counter() - t

    thr = p.regions
    region = node_v.astype(np.int8).copy()
    region[(f.sigma >= thr.septum_sigma_threshold)] = 4
    region[(f.w < thr.ot_w_threshold) & (node_v == LV)] = 2
    region[(f.w < thr.ot_w_threshold) & (node_v == RV)] = 3
    # the fields' phases overlap (threads): their wall time is ``fields``, not the sum of the phases
    timings["total"] = f.timings.get("fields", 0.0) + time.perf_counter() - t0
    return FiberResult(
        fiber=fiber, sheet=sheet, normal=normal, alpha=alpha, beta=beta, phi=phi, depth=depth, w=f.w,
        sigma=f.sigma, psi_basal=f.psi_basal, psi_ot=f.psi_ot, psi=f.psi, ventricle=node_v, region=region,
        e_l=e_l, e_t=e_t, e_c=e_c, helix=helix, interface_nodes=f.interface_nodes,
        interface_faces=f.interface_faces, septal_jump=septal_jump, tet_ventricle=f.tet_ventricle, params=p,
        repaired={"e_l": int(bad_l.sum()), "e_t": int(bad_t.sum())}, solves=list(f.solves), timings=timings,
    )


def nearest_source(graph: sp.csr_matrix, sources: np.ndarray) -> np.ndarray:
    """For every node, the index (into ``sources``) of the source nearest along the graph's edges."""
    _, _, src = dijkstra(graph, directed=False, indices=sources, min_only=True, return_predecessors=True)
    where = np.full(graph.shape[0], -1, dtype=np.int64)
    where[sources] = np.arange(len(sources))
    out = where[np.maximum(src, 0)]
    return np.where(src >= 0, out, 0)


def _same_ventricle_adjacency(edges: sp.csr_matrix, node_v: np.ndarray, needed: np.ndarray | None = None
                              ) -> sp.csr_matrix:
    """Symmetric node graph of the mesh edges (``edges``: upper triangle) within each ventricle; with
    ``needed`` (a node mask) only the edges at those nodes, so that their rows are complete (a repair reads
    no others: at 1 M nodes a few hundred rows instead of the whole graph's 0.5 s)."""
    rows = np.repeat(np.arange(edges.shape[0]), np.diff(edges.indptr))
    cols = edges.indices
    keep = node_v[rows] == node_v[cols]
    if needed is not None:
        keep &= needed[rows] | needed[cols]
    r, c = rows[keep], cols[keep]
    ones = np.ones(2 * len(r))
    return sp.csr_matrix((ones, (np.concatenate([r, c]), np.concatenate([c, r]))), shape=edges.shape)


def _transverse(grad_phi: np.ndarray, e_l: np.ndarray, adj, rel_eps: float = 1e-3):
    """e_t = ∇Φ without its e_l part; nodes where that is (nearly) zero are filled from neighbours."""
    g = grad_phi - np.einsum("ij,ij->i", e_l, grad_phi)[:, None] * e_l
    gn = np.linalg.norm(g, axis=1)
    full = np.linalg.norm(grad_phi, axis=1)
    scale = np.median(full[full > 0]) if (full > 0).any() else 1.0
    valid = (gn > rel_eps * full) & (full > 1e-9 * scale)
    bad = ~valid
    if bad.any():
        g = fill_from_neighbours(g, valid, adj)
        g = g - np.einsum("ij,ij->i", e_l, g)[:, None] * e_l
    e_t, _ = normalize(g)
    return e_t, bad


def _trabeculae(alpha, depth, gphi_norm, node_v, p: FiberParams) -> np.ndarray:
    """Pull α towards 90° near the endocardium where |∇Φ| is small (authors' code, optional)."""
    out = alpha.copy()
    tp = p.trabeculae
    for v in (LV, RV):
        own = node_v == v
        med = np.median(gphi_norm[own]) if own.any() else 0.0
        if med <= 0 or tp.depth <= 0 or tp.gradient_ratio <= 0:
            continue
        s = np.clip(1 - gphi_norm / (tp.gradient_ratio * med), 0, 1) * np.clip(1 - depth / tp.depth, 0, 1)
        s = np.where(own, s, 0.0)
        out = out * (1 - s) + 90.0 * s
    return out


def _interface_limits(f: OTFields, rules, p: FiberParams):
    """One-sided fibres at the interface nodes and the RV angles that continue the LV fibre.

    Returns ``(a_l, b_l, a_r, b_r, f_l, f_r)``: the LV rule's α, β at each interface
    node (LV basis, LV depth), the α, β that give the same fibre in the RV basis
    (read back with :func:`measured_angles`; plus the prescribed angle in
    ``discontinuity`` mode), and the LV-side and RV-side limit fibres. With
    ``septum.mode = "none"`` the RV side is the RV rule's own fibre there.
    """
    inodes = f.interface_nodes
    gp = f.grad_phi[inodes]
    el_l, et_l, ec_l = orthonormal_basis(f.interface_grad_psi[LV], gp)
    el_r, et_r, ec_r = orthonormal_basis(f.interface_grad_psi[RV], gp)
    phi = f.phi[inodes]
    d_l = transmural_depth(phi, np.full(len(inodes), LV), f.params)
    nearest = p.interpolation.outflow_axis == "nearest"
    a_l, b_l = _angles(*rules[LV], f.interface_w[LV], d_l, nearest)
    f_l, _, _ = rotate_basis(el_l, et_l, ec_l, a_l, b_l)
    if p.septum.mode == "none":
        d_r = transmural_depth(phi, np.full(len(inodes), RV), f.params)
        a_r, b_r = _angles(*rules[RV], f.interface_w[RV], d_r, nearest)
    else:
        a_r, b_r = measured_angles(f_l, el_r, et_r, ec_r)
        if p.septum.mode == "discontinuity":
            a_r = a_r + p.septum.discontinuity
    f_r, _, _ = rotate_basis(el_r, et_r, ec_r, a_r, b_r)
    return a_l, b_l, a_r, b_r, f_l, f_r


def _septum(alpha, beta, sigma, node_v, inodes, limits, graph):
    """Septal blend (paper Eq. 5): every node takes α_septal, β_septal from its nearest interface node.

    "Nearest" is measured along mesh edges (through the myocardium, never across a
    cavity), on ``graph``: the edge-length weighted node graph.

    LV nodes use the LV rule's interface values, RV nodes the RV angles that continue
    the LV fibre (:func:`_interface_limits`): the "correction angle" between the two
    bases, exact even where e_l^LV and e_l^RV are not coplanar.
    """
    a_l, b_l, a_r, b_r = limits[:4]
    sel = np.flatnonzero(sigma > 0)
    j = nearest_source(graph, inodes)[sel]  # index into inodes
    lv = node_v[sel] == LV
    a_sept = np.where(lv, a_l[j], a_r[j])
    b_sept = np.where(lv, b_l[j], b_r[j])
    # use the equivalent axis (α ± 180°, which flips β) nearest the node's own α
    k = np.round((alpha[sel] - a_sept) / 180.0)
    a_sept = a_sept + 180.0 * k
    b_sept = np.where(k.astype(np.int64) % 2 == 1, -b_sept, b_sept)
    s = sigma[sel]
    alpha, beta = alpha.copy(), beta.copy()
    alpha[sel] = alpha[sel] * (1 - s) + a_sept * s
    beta[sel] = beta[sel] * (1 - s) + b_sept * s
    return alpha, beta


def septal_edge_jump(fiber: np.ndarray, node_v: np.ndarray, tets: np.ndarray, on_epi: np.ndarray) -> np.ndarray:
    """Angle (degrees) between the fibres at the two ends of every mesh edge joining an LV node
    to an RV node away from the epicardium: the fibre jump across the septal interface."""
    e = np.sort(tets[:, TET_EDGES].reshape(-1, 2), axis=1)
    e = np.unique(e, axis=0)
    e = e[(node_v[e[:, 0]] != node_v[e[:, 1]]) & ~on_epi[e].any(axis=1)]
    return axis_angle_deg(fiber[e[:, 0]], fiber[e[:, 1]])
