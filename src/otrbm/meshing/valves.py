"""Labelling rules 4-6: the openings of each cavity, their rims, and which valve each opening is.

See ``docs/methods/labelling.md`` (rules 4-6); the driver is :func:`otrbm.meshing.labelling.label_faces`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from ..errors import LabelError, fmt_mm, problem
from .cavities import MARGIN, nearest_distance
from .surface_graph import FaceGraph, crease_weight, min_cut

if TYPE_CHECKING:
    from .labelling import LabelReport

#: largest expected rim width, times sqrt(total boundary area) (rim area penalty 1 / W)
RIM_WIDTH = 0.1
#: openings of one ventricle are one valve when their planes agree within these
COPLANAR_DEG = 15.0
COPLANAR_OFFSET = 0.15
#: beyond a ventricle's two valves, an opening (coplanar group) shorter than this fraction of the shorter
#: valve's perimeter is a hole in the wall (a segmentation of a wall thinner than its voxels), not a valve
HOLE_FRACTION = 0.25

_VALVES = {"lv": ("mv", "av"), "rv": ("tv", "pv")}


@dataclass
class Opening:
    """One boundary loop of a cavity's endocardium and the rim faces attached to it."""

    cavity: int  #: 0 LV, 1 RV
    length: float  #: loop length (mm)
    centre: np.ndarray  #: length-weighted centre of the loop edges (mm)
    normal: np.ndarray  #: unit normal of the best-fit plane, pointing out of the cavity
    radius: float  #: mean distance of the loop edge midpoints from the centre (mm)
    nodes: np.ndarray  #: loop node indices
    rim: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  #: rim face indices


def find_openings(
    points: np.ndarray, cavity: np.ndarray, graph: FaceGraph, centroids: np.ndarray
) -> tuple[list[Opening], np.ndarray, np.ndarray]:
    """Rule 4 (loops): ``(openings, loop index per graph edge or -1, the non-endo face of each loop edge)``."""
    n = len(points)
    ca, cb = cavity[graph.a], cavity[graph.b]
    border = (ca >= 0) != (cb >= 0)
    loop_of_edge = np.full(len(graph.a), -1, dtype=np.int64)
    outer = np.where(ca >= 0, graph.b, graph.a)
    openings: list[Opening] = []
    for cav in (0, 1):  # two cavities
        sel = np.flatnonzero(border & ((ca == cav) | (cb == cav)))
        e = graph.edges[sel]
        _, lab = connected_components(sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)),
                                      directed=False)
        lab_e = lab[e[:, 0]]
        inside = centroids[cavity == cav].mean(axis=0)
        for loop in np.unique(lab_e):  # a few loops per cavity
            k = sel[lab_e == loop]
            ee = graph.edges[k]
            mid = points[ee].mean(axis=1)
            w = graph.length[k]
            centre = (mid * w[:, None]).sum(axis=0) / w.sum()
            normal = np.linalg.svd(mid - centre, full_matrices=False)[2][2]
            if (inside - centre) @ normal > 0:
                normal = -normal
            loop_of_edge[k] = len(openings)
            openings.append(Opening(cavity=cav, length=float(w.sum()), centre=centre, normal=normal,
                                    radius=float(np.linalg.norm(mid - centre, axis=1).mean()),
                                    nodes=np.unique(ee)))
    return openings, loop_of_edge, outer


def find_rims(
    cavity: np.ndarray, graph: FaceGraph, areas: np.ndarray, loop_of_edge: np.ndarray, outer: np.ndarray
) -> np.ndarray:
    """Rule 4 (rims): True for the rim faces among the non-endocardial faces (graph cut: docs/methods/labelling.md)."""
    k = len(cavity)
    free = cavity < 0
    width = RIM_WIDTH * math.sqrt(float(areas.sum()))
    at_loop = loop_of_edge >= 0
    source = np.bincount(outer[at_loop], weights=graph.length[at_loop], minlength=k)
    sink = np.where(free, areas / width, 0.0)
    both = free[graph.a] & free[graph.b]
    w = np.where(both, graph.length * crease_weight(graph.angle), 0.0)
    rim = min_cut(source, sink, graph.a, graph.b, w)
    return rim & free


def assign_rims(
    rim: np.ndarray, cavity: np.ndarray, graph: FaceGraph, centroids: np.ndarray, normals: np.ndarray,
    openings: list[Opening],
    loop_of_edge: np.ndarray, outer: np.ndarray,
) -> np.ndarray:
    """Rule 5: opening index per face (-1 if not rim); fills ``opening.rim``."""
    k = len(rim)
    keep = rim[graph.a] & rim[graph.b]
    dist = np.linalg.norm(centroids[graph.a[keep]] - centroids[graph.b[keep]], axis=1)
    adj = sp.csr_matrix((np.maximum(dist, 1e-12), (graph.a[keep], graph.b[keep])), shape=(k, k))
    at = (loop_of_edge >= 0) & rim[outer]
    best = {}
    for cav in (0, 1):
        mine = at & np.isin(loop_of_edge, [i for i, o in enumerate(openings) if o.cavity == cav])
        seeds = np.unique(outer[mine])
        if len(seeds) == 0:
            best[cav] = (np.full(k, np.inf), np.full(k, -1, dtype=np.int64))
            continue
        d, _, src = dijkstra(adj, directed=False, indices=seeds, return_predecessors=True, min_only=True)
        # the loop of each seed face: the opening of its (first) loop edge
        seed_loop = np.full(k, -1, dtype=np.int64)
        seed_loop[outer[mine][::-1]] = loop_of_edge[mine][::-1]
        best[cav] = (d, np.where(src >= 0, seed_loop[np.maximum(src, 0)], -1))
    d_lv, loop_lv = best[0]
    d_rv, loop_rv = best[1]
    # distance to the outer edge of the rim: rim faces next to the epicardium across a convex edge
    # (the wall falls away behind the rim; an outflow tract standing on a rim meets it concavely)
    epi = (cavity < 0) & ~rim
    f_rim = np.where(rim[graph.a], graph.a, graph.b)
    f_epi = np.where(rim[graph.a], graph.b, graph.a)
    convex = np.einsum("ij,ij->i", centroids[f_epi] - centroids[f_rim], normals[f_rim]) < 0
    edge_seed = ((rim[graph.a] & epi[graph.b]) | (rim[graph.b] & epi[graph.a])) & convex
    seeds = np.unique(f_rim[edge_seed])
    d_epi = dijkstra(adj, directed=False, indices=seeds, min_only=True) if len(seeds) else np.full(k, np.inf)
    to_lv = ~((d_rv < d_lv) & (d_epi < d_lv))
    which = np.where(to_lv, loop_lv, loop_rv)
    which = np.where(rim & np.isfinite(np.minimum(d_lv, d_rv)), which, -1)
    for i, o in enumerate(openings):
        o.rim = np.flatnonzero(which == i)
    return which


def _coplanar(a: Opening, b: Opening) -> bool:
    """True when ``a`` and ``b`` lie in one plane (normals within COPLANAR_DEG, offsets within COPLANAR_OFFSET)."""
    angle = math.degrees(math.acos(min(1.0, abs(float(a.normal @ b.normal)))))
    off = max(abs(float((b.centre - a.centre) @ a.normal)) / a.radius,
              abs(float((a.centre - b.centre) @ b.normal)) / b.radius)
    return angle <= COPLANAR_DEG and off <= COPLANAR_OFFSET


def _opening_distance(x: np.ndarray, o: Opening, points: np.ndarray, centroids: np.ndarray) -> float:
    """Distance (mm) from ``x`` to the opening's loop nodes and rim face centroids."""
    cand = np.concatenate([points[o.nodes], centroids[o.rim]])
    return nearest_distance(x, cand)


def name_valves(
    openings: list[Opening], points: np.ndarray, centroids: np.ndarray, landmarks: Mapping[str, np.ndarray],
    report: LabelReport,
) -> dict[int, str]:
    """Rule 6: valve name per opening index."""
    names: dict[int, str] = {}
    for cav, key in ((0, "lv"), (1, "rv")):
        _check_valve_landmarks(openings, points, centroids, landmarks, cav, key)
        inflow, outflow = _VALVES[key]
        mine, holes = _without_holes(openings, [i for i, o in enumerate(openings) if o.cavity == cav])
        for i in holes:  # the hole's wall faces are the cavity's endocardium
            names[i] = f"{key}_endo"
        if holes:
            report.holes[key] = [(float(openings[i].length), openings[i].centre) for i in holes]
        given = [v for v in (inflow, outflow) if v in landmarks]
        if given:
            _name_by_landmarks(openings, mine, given, key, points, centroids, landmarks, names)
            for v in (inflow, outflow):
                report.valve_rule[v] = "landmark" if v in landmarks else "landmark (the other opening)"
        else:
            _name_by_perimeter(openings, mine, key, names, report)
    return names


def _check_valve_landmarks(
    openings: list[Opening], points: np.ndarray, centroids: np.ndarray, landmarks: Mapping[str, np.ndarray],
    cav: int, key: str,
) -> None:
    """A valve landmark of ventricle ``key`` must be nearest to an opening of its own cavity ``cav``."""
    for v in _VALVES[key]:  # a valve landmark must be nearest to an opening of its own ventricle
        if v in landmarks and openings:
            d = [_opening_distance(landmarks[v], o, points, centroids) for o in openings]
            near = openings[int(np.argmin(d))]
            if near.cavity != cav:
                raise LabelError(
                    problem(f"landmark {v} at {fmt_mm(landmarks[v])} is nearest to an opening of the "
                            f"{'RV' if cav == 0 else 'LV'} cavity (at {fmt_mm(near.centre)})",
                            fix=f"put {v} on the {key.upper()} valve rim, or give lv/rv landmarks if the "
                            "cavities are named wrongly")
                )


def _name_by_landmarks(
    openings: list[Opening], mine: list[int], given: list[str], key: str, points: np.ndarray,
    centroids: np.ndarray, landmarks: Mapping[str, np.ndarray], names: dict[int, str],
) -> None:
    """Name the openings ``mine`` of ventricle ``key`` by the nearest ``given`` valve landmark(s) (fills ``names``)."""
    inflow, outflow = _VALVES[key]
    if len(mine) < 2:
        raise LabelError(
            problem(f"the {key.upper()} cavity has {len(mine)} opening(s); {inflow} and {outflow} need two",
                    fix="check that both valves of this ventricle are open (closed by rim faces)")
        )
    d = {v: [_opening_distance(landmarks[v], openings[i], points, centroids) for i in mine] for v in given}
    if len(given) == 2:
        for j, i in enumerate(mine):
            names[i] = min(given, key=lambda v: d[v][j])
        if len({names[i] for i in mine}) < 2:
            raise LabelError(
                problem(f"landmarks {inflow} and {outflow} pick the same opening of the {key.upper()}",
                        example=f"{inflow} at {fmt_mm(landmarks[inflow])}, "
                        f"{outflow} at {fmt_mm(landmarks[outflow])}",
                        fix="put each valve landmark on its own valve rim")
            )
    else:
        v = given[0]
        other = outflow if v == inflow else inflow
        j = int(np.argmin(d[v]))
        for jj, i in enumerate(mine):
            names[i] = v if jj == j else other


def _name_by_perimeter(
    openings: list[Opening], mine: list[int], key: str, names: dict[int, str], report: LabelReport,
) -> None:
    """Name the openings ``mine`` of ventricle ``key``: coplanar ones are one valve; the longer loop is the inflow."""
    inflow, outflow = _VALVES[key]
    groups = _coplanar_groups(openings, mine)
    if len(groups) != 2:
        where = "; ".join(
            f"perimeter {sum(openings[i].length for i in g):.0f} mm at {fmt_mm(openings[g[0]].centre)}"
            for g in groups
        )
        raise LabelError(
            problem(
                f"the {key.upper()} cavity has {len(groups)} valve opening(s), expected 2 "
                f"({inflow} and {outflow})",
                count=len(groups),
                example=where or "none",
                fix=f"give landmarks {inflow} = [x, y, z] and {outflow} = [x, y, z] (points on the valve "
                "rims); an opening that is not a valve (a hole) must be closed first",
            )
        )
    per = [sum(openings[i].length for i in g) for g in groups]
    big = int(np.argmax(per))
    if per[big] < (1.0 + MARGIN) * per[1 - big]:
        raise LabelError(
            problem(
                f"cannot tell {inflow} from {outflow}: the {key.upper()} openings have similar perimeters "
                f"({per[0]:.0f} and {per[1]:.0f} mm; the inflow valve should be at least "
                f"{100 * MARGIN:.0f} % longer)",
                example=f"openings at {fmt_mm(openings[groups[0][0]].centre)} and "
                f"{fmt_mm(openings[groups[1][0]].centre)}",
                fix=f"give landmarks {inflow} = [x, y, z] and {outflow} = [x, y, z]",
            )
        )
    for i in groups[big]:
        names[i] = inflow
    for i in groups[1 - big]:
        names[i] = outflow
    report.perimeter[inflow], report.perimeter[outflow] = per[big], per[1 - big]
    for v in (inflow, outflow):
        report.valve_rule[v] = "perimeter rule"


def _without_holes(openings: list[Opening], mine: list[int]) -> tuple[list[int], list[int]]:
    """``(valve openings, holes)`` of one cavity's openings ``mine``: with more than two coplanar groups, the
    groups shorter than :data:`HOLE_FRACTION` of the second-longest one are holes."""
    groups = _coplanar_groups(openings, mine)
    if len(groups) <= 2:
        return mine, []
    per = sorted((sum(openings[i].length for i in g) for g in groups), reverse=True)
    holes = [i for g in groups if sum(openings[i].length for i in g) < HOLE_FRACTION * per[1] for i in g]
    return [i for i in mine if i not in holes], holes


def _coplanar_groups(openings: list[Opening], mine: list[int]) -> list[list[int]]:
    """The openings ``mine`` merged into groups of coplanar ones (a handful)."""
    groups: list[list[int]] = []
    for i in mine:  # merge coplanar openings (a handful)
        for g in groups:
            if any(_coplanar(openings[i], openings[j]) for j in g):
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def valve_landmark_cavities(
    openings: list[Opening], comp_of_opening: list[int], points: np.ndarray, centroids: np.ndarray,
    landmarks: Mapping[str, np.ndarray],
) -> dict[str, int]:
    """For each valve landmark, the cavity component owning the nearest opening."""
    out = {}
    for v in ("mv", "av", "tv", "pv"):
        if v in landmarks:
            d = [_opening_distance(landmarks[v], o, points, centroids) for o in openings]
            out[v] = comp_of_opening[int(np.argmin(d))]
    return out

