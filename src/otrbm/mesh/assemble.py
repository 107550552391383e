"""Building blocks of a :class:`~otrbm.mesh.core.Mesh` read from a file or object.

:func:`assemble_arrays` checks raw arrays (points, tets, tagged triangles and vertices,
data arrays) and names the tags: it returns the arguments of ``Mesh(...)``; the mesh itself
is made by :func:`otrbm.mesh.core.assemble`. :func:`apply_labels` renames / merges tags with
a label spec. Nothing here imports :mod:`otrbm.mesh.core` (it imports this module).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import MeshFormatError
from .tags import parse_label_map

if TYPE_CHECKING:
    from .core import Mesh

LabelSpec = str | Mapping | None


def apply_labels(mesh: Mesh, labels: LabelSpec) -> Mesh:
    """Rename/merge tags with a label spec (string, TOML path or dict; see :func:`parse_label_map`)."""
    if labels is None or (isinstance(labels, str) and not labels.strip()):
        return mesh
    return mesh.relabel(parse_label_map(labels))


def assemble_arrays(
    points: np.ndarray,
    tets: np.ndarray,
    tri: np.ndarray | None = None,
    tri_tag: np.ndarray | None = None,
    vert: np.ndarray | None = None,
    vert_tag: np.ndarray | None = None,
    face_names: Mapping[str, int] | None = None,
    point_names: Mapping[str, int] | None = None,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
    face_data: Mapping[str, np.ndarray] | None = None,
    source: str = "input",
) -> dict[str, Any]:
    """The checked ``Mesh(...)`` arguments for raw arrays read from a file or object.

    ``tri_tag`` / ``vert_tag`` are the integer tags of the boundary triangles and
    point-set vertices; ``face_names`` / ``point_names`` name some of these
    numbers (the rest become ``tag_<n>``); vertices without tags are dropped.
    ``source`` names the file or object in error messages.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise MeshFormatError(f"{source}: points have shape {points.shape}, expected (N, 3)")
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    tets = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
    if len(tets) == 0:
        raise MeshFormatError(
            f"{source}: no tetrahedra found. Fix: give a tetrahedral volume mesh "
            "(a surface goes in surface=... / --surface)"
        )
    tri = np.zeros((0, 3), np.int64) if tri is None else np.asarray(tri, np.int64).reshape(-1, 3)
    vert = np.zeros(0, np.int64) if vert is None or vert_tag is None else np.asarray(vert, np.int64).reshape(-1)
    n = len(points)
    for what, one, conn in (("tetrahedra", "tetrahedron", tets), ("triangles", "triangle", tri),
                            ("vertices", "vertex", vert)):
        if conn.size and (conn.min() < 0 or conn.max() >= n):
            bad = int(np.flatnonzero(((conn < 0) | (conn >= n)).reshape(len(conn), -1).any(axis=1))[0])
            raise MeshFormatError(
                f"{source}: {what} reference nodes outside 0..{n - 1}; e.g. {one} {bad}: "
                f"{conn[bad].tolist()}. Fix: the file is truncated or inconsistent; re-export it"
            )
    tri_tag = np.zeros(len(tri), np.int32) if tri_tag is None else np.asarray(tri_tag).astype(np.int32).reshape(-1)
    vert_tag = np.zeros(len(vert), np.int32) if vert_tag is None else np.asarray(vert_tag).astype(np.int32).reshape(-1)

    # names: explicit ones first (kept even when empty), then unnamed numbers
    tags: dict[str, int] = {}
    taken: set[int] = set()
    for name, num in (face_names or {}).items():
        if int(num) not in taken:
            tags[str(name)] = int(num)
            taken.add(int(num))
    for num in np.unique(tri_tag).tolist():
        if num not in taken:
            tags[f"tag_{num}"] = num
            taken.add(num)
    name_of_point = {int(v): str(k) for k, v in (point_names or {}).items()}
    name_of_face = {v: k for k, v in tags.items()}
    point_sets: dict[str, np.ndarray] = {name: np.zeros(0, np.int64) for name in name_of_point.values()}
    if len(vert):
        order = np.argsort(vert_tag, kind="stable")
        numbers, start = np.unique(vert_tag[order], return_index=True)
        for num, nodes in zip(numbers.tolist(), np.split(vert[order], start[1:])):
            point_sets[name_of_point.get(num) or name_of_face.get(num) or f"tag_{num}"] = nodes

    return {
        "points": points,
        "tets": tets,
        "faces": tri,
        "face_tags": tri_tag,
        "tags": tags,
        "point_sets": point_sets,
        "point_data": _checked(point_data, n, "point", source),
        "cell_data": _checked(cell_data, len(tets), "cell", source),
        "face_data": _checked(face_data, len(tri), "face", source),
    }


def _checked(data: Mapping[str, np.ndarray] | None, n: int, kind: str, source: str) -> dict[str, np.ndarray]:
    out = {}
    for k, v in (data or {}).items():
        v = np.asarray(v)
        if len(v) != n:
            raise MeshFormatError(f"{source}: {kind} array {k!r} has {len(v)} rows, expected {n}")
        out[str(k)] = v
    return out


__all__ = ["LabelSpec", "apply_labels", "assemble_arrays"]
