"""Holes through the wall of a labelled heart, and the genus of its boundary.

A biventricle's endocardium is bounded by its valve rims only. Where a wall is thinner than the resolution a
mesh was made at (a thin RV free wall in a coarse image, a marching-cubes grid coarser than the wall), the
surface can tunnel through it: the blood pool then reaches the outside, and the tunnel's endocardial faces meet
its epicardial faces around a closed loop of edges with no valve rim between them. Fibres and activation there
are silently wrong (a hole is a conduction block), so :func:`otrbm.mesh.checks.check_mesh` warns.

The genus of a closed surface (2 − χ)/2, with χ = V − E + F, counts its handles: a biventricle cut at its four
valves has one through each ventricle (in by the inflow valve, out by the outflow valve), genus 2; every hole
through the wall adds one. (:func:`genus` counts whatever the surface has, including handles a heart may have for
other reasons, e.g. a rim that joins two orifices; :func:`wall_holes` finds the endocardium–epicardium loops.)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import fmt_mm
from .core import Mesh

#: the tags whose direct contact around a closed loop is a hole through the wall
ENDO_TAGS, EPI_TAGS = ("lv_endo", "rv_endo"), ("epi",)


def genus(faces: np.ndarray) -> int:
    """The genus (2 − χ)/2 of a closed triangle surface, χ = V − E + F (meant for one closed piece: for several,
    χ is the sum of their 2 − 2g)."""
    f = np.asarray(faces)
    if len(f) == 0:
        return 0
    edges = np.unique(np.sort(f[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1), axis=0)
    chi = len(np.unique(f)) - len(edges) + len(f)
    return (2 - chi) // 2


def _shared_edges(faces: np.ndarray, n_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges shared by two faces: ``(edges (E, 2), first face, second face)`` (a non-manifold edge: consecutive
    pairs of its faces)."""
    e = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    key = e[:, 0].astype(np.int64) * n_points + e[:, 1]
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order][1:] == key[order][:-1])
    return e[order[same]], order[same] // 3, order[same + 1] // 3


def contact_loops(points: np.ndarray, faces: np.ndarray, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    """Closed loops of edges shared by a face in mask ``a`` and one in mask ``b``: the node indices of each loop.

    A piece of such edges is a loop when every node on it has exactly two of them; open pieces (where two
    surfaces meet and a third one starts) are not returned.
    """
    faces = np.asarray(faces)
    on_a, on_b = np.zeros(len(points), dtype=bool), np.zeros(len(points), dtype=bool)
    on_a[faces[a].ravel()], on_b[faces[b].ravel()] = True, True
    # an edge where they meet has both nodes on both sets: only faces with two such nodes can hold one
    near = np.flatnonzero((a | b) & ((on_a & on_b)[faces].sum(axis=1) >= 2))
    edges, f1, f2 = _shared_edges(faces[near], len(points))
    f1, f2 = near[f1], near[f2]
    touch = (a[f1] & b[f2]) | (b[f1] & a[f2])
    edges = edges[touch]
    if len(edges) == 0:
        return []
    nodes, inv = np.unique(edges, return_inverse=True)
    inv = inv.reshape(-1, 2)
    graph = sp.coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(nodes), len(nodes)))
    ncomp, label = connected_components(graph, directed=False)
    degree = np.bincount(inv.ravel(), minlength=len(nodes))
    open_piece = np.zeros(ncomp, dtype=bool)
    open_piece[label[degree != 2]] = True
    return [nodes[label == k] for k in range(ncomp) if not open_piece[k]]


def wall_holes(mesh: Mesh) -> list[np.ndarray]:
    """Holes through the wall: the closed loops (node indices) along which an endocardium meets the epicardium."""
    if not (any(t in mesh.tags for t in ENDO_TAGS) and any(t in mesh.tags for t in EPI_TAGS)):
        return []
    endo = np.logical_or.reduce([mesh.face_mask(t) for t in ENDO_TAGS if t in mesh.tags])
    epi = np.logical_or.reduce([mesh.face_mask(t) for t in EPI_TAGS if t in mesh.tags])
    return contact_loops(mesh.points, mesh.faces, endo, epi)


def wall_hole_finding(mesh: Mesh) -> tuple[str, str, int, str] | None:
    """A warning finding (see :mod:`otrbm.mesh.plausibility`) for the holes through the wall, or None."""
    loops = wall_holes(mesh)
    if not loops:
        return None
    biggest = max(loops, key=len)
    at = mesh.points[biggest].mean(axis=0)
    perimeter = float(np.linalg.norm(mesh.points[biggest] - at, axis=1).mean()) * 2 * np.pi
    return ("wall_holes", "warning", len(loops),
            f"{len(loops)} hole(s) through the wall: the endocardium meets the epicardium around a closed loop with "
            f"no valve rim between them (the largest about {perimeter:.1f} mm round, at {fmt_mm(at)}), so the blood "
            "pool reaches the outside there. The wall is thinner than the mesh's resolution there: fibres and "
            "activation around it are wrong (a hole blocks conduction). Fix: mesh from a finer or a closed "
            "segmentation (otrbm segment-to-mesh keeps thin walls closed), or repair the surface before meshing")
