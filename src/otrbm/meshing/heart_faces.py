"""The canonical tag of every boundary face of the built-in heart, from the CAD surfaces and the valve planes.

See ``docs/methods/heart.md`` (Valve openings and tags).
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshError
from ..mesh.topology import match_rows
from .heart_layout import HeartLayout


def face_entities(faces: np.ndarray, tri: np.ndarray, tri_entity: np.ndarray, n: int) -> np.ndarray:
    """The OCC surface each boundary face was meshed on: the ``tri_entity`` of the matching row of ``tri``.

    ``n`` is the number of nodes. Raises :class:`MeshError` when a face matches no surface triangle.
    """
    hit = match_rows(faces, tri, n)
    if (hit < 0).any():
        raise MeshError(f"{int((hit < 0).sum())} boundary faces lie on no CAD surface. Fix: try another size")
    return tri_entity[hit]


def classify_faces(points: np.ndarray, faces: np.ndarray, entity: np.ndarray, s_lv: set[int], s_rv: set[int],
                   lay: HeartLayout) -> np.ndarray:
    """Canonical tag name per boundary face (vectorised; ``faces`` outward-oriented).

    Rules, later ones win: every face is ``epi``; an upward face on the base plane
    is ``mv`` inside the LV outer section and ``tv`` outside it; an outward face on
    a valve plane within the tube's outer radius is ``av`` / ``pv``; a face meshed
    on a CAD surface shared with the LV / RV cavity is ``lv_endo`` / ``rv_endo``.
    """
    p = points[faces]  # (K, 3, 3)
    centroid = p.mean(axis=1)
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    tol = 1e-6 * max(1.0, float(np.abs(points).max()))
    labels = np.full(len(faces), "epi", dtype="<U8")

    base = (np.abs(p[..., 2]).max(axis=1) < tol) & (normal[:, 2] > 0.5)
    on_lv = lay.lv.base_level(centroid[:, :2], outer=True, margin=-tol) <= 1.0
    labels[base & on_lv] = "mv"
    labels[base & ~on_lv] = "tv"
    for name, t in (("av", lay.lvot), ("pv", lay.rvot)):
        on_plane = np.abs((p - t.end) @ t.axis).max(axis=1) < tol
        near = np.linalg.norm(centroid - t.end, axis=1) <= t.r_out + tol
        labels[on_plane & near & (normal @ t.axis > 0.5)] = name
    labels[np.isin(entity, sorted(s_lv))] = "lv_endo"
    labels[np.isin(entity, sorted(s_rv))] = "rv_endo"
    return labels
