"""Gmsh ``.msh`` files (written as MSH 4.1 binary), through the gmsh Python API.

Physical groups carry the tags:

* 3D groups are the volume (one group ``volume`` when written by otrbm); when a
  file has several, the tet's group number becomes ``cell_data["region"]``;
* 2D groups are the face tags, by name (unnamed groups: ``tag_<n>``); a file
  without 2D groups gets its surface entity numbers as tags;
* 0D groups are point sets (one point element per node, one entity per set).

Point, per-tet and per-face arrays are stored as ``$NodeData`` / ``$ElementData``
views (per-face arrays named ``face:NAME``; element data cover all elements,
zero-padded, so that meshio reads them too). Limitations of the format: data
come back as float64 (integers and booleans exactly, but with that dtype),
arrays of more than two dimensions come back flattened to (n, k) and only the
first time step of a view is read. Boundary faces are written grouped by tag
(stable), so they read back in that order. Any Gmsh-readable mesh file
(MSH 2.2/4.x, ASCII/binary) can be read; lines and quads are ignored, other
non-tet elements are an error.

The gmsh API has global state: calls here are serialised with a lock, and an
already initialised gmsh session (yours) is left as it was.
"""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from ..mesh.core import Mesh
from .atomic import atomic_path
from .interop import FACE_PREFIX, LabelSpec, assemble, pad_rows, point_set_numbers, scale_points, vertex_cells

PathLike = str | os.PathLike

_LOCK = threading.Lock()

#: gmsh element type numbers
TET, TRIANGLE, POINT = 4, 2, 15
_IGNORED = {1: "line", 8: "line3", 3: "quad"}
_OPTIONS = ("General.Terminal", "General.Verbosity", "Mesh.Binary", "Mesh.MshFileVersion", "Mesh.SaveAll",
            "PostProcessing.SaveMesh")  # fmt: skip


@contextmanager
def gmsh_session():
    """Yield the ``gmsh`` module with a fresh model; restore any previous gmsh state afterwards."""
    import gmsh

    with _LOCK:
        own = not gmsh.isInitialized()
        if own:
            gmsh.initialize(interruptible=False)
            previous, saved, views = None, {}, set()
        else:
            previous = gmsh.model.getCurrent()
            saved = {k: gmsh.option.getNumber(k) for k in _OPTIONS}
            views = set(gmsh.view.getTags())
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 1)
        try:
            yield gmsh
        finally:
            if own:
                gmsh.finalize()
            else:
                for v in set(gmsh.view.getTags()) - views:
                    gmsh.view.remove(v)
                if gmsh.model.getCurrent() != previous:
                    gmsh.model.remove()
                    gmsh.model.setCurrent(previous)
                for k, v in saved.items():
                    gmsh.option.setNumber(k, v)


def _as_float(name: str, a: np.ndarray, path: Path) -> np.ndarray:
    a = np.asarray(a)
    if not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise MeshFormatError(f"{path}: array {name!r} of dtype {a.dtype} cannot be stored in .msh (numbers only)")
    return a.reshape(len(a), -1).astype(np.float64)


def write_msh(mesh: Mesh, path: PathLike, binary: bool = True) -> None:
    """Write ``mesh`` as Gmsh MSH 4.1 (binary by default), atomically. Coordinates are written as stored (mm)."""
    path = Path(path)
    numbers = point_set_numbers(mesh)
    if (mesh.face_tags <= 0).any() or any(v <= 0 for v in [*mesh.tags.values(), *numbers.values()]):
        raise MeshFormatError(
            f"{path}: Gmsh physical group numbers must be positive, the mesh has tag numbers <= 0. "
            "Fix: relabel the mesh (e.g. --labels) before writing .msh"
        )
    vert, vert_tag = vertex_cells(mesh, numbers)
    order = np.argsort(mesh.face_tags, kind="stable")
    faces, face_tags = mesh.faces[order], mesh.face_tags[order]
    n, m, k, p = mesh.n_points, mesh.n_tets, len(faces), len(vert)
    # element tags follow gmsh's block order (0D, 2D, 3D) so meshio maps element data correctly
    vert_ids, face_ids, tet_ids = 1 + np.arange(p), 1 + p + np.arange(k), 1 + p + k + np.arange(m)
    node_ids = 1 + np.arange(n)
    with gmsh_session() as gmsh, atomic_path(path) as tmp:
        gmsh.model.add("otrbm")
        vol = gmsh.model.addDiscreteEntity(3)
        gmsh.model.mesh.addNodes(3, vol, node_ids, mesh.points.ravel())
        gmsh.model.mesh.addElementsByType(vol, TET, tet_ids, (mesh.tets + 1).ravel())
        gmsh.model.addPhysicalGroup(3, [vol], 1, "volume")
        face_numbers = sorted(set(mesh.tags.values()) | set(np.unique(face_tags).tolist()))
        name_of = {v: k for k, v in mesh.tags.items()}
        for num in face_numbers:
            sel = face_tags == num
            entity = gmsh.model.addDiscreteEntity(2)
            if sel.any():
                gmsh.model.mesh.addElementsByType(entity, TRIANGLE, face_ids[sel], (faces[sel] + 1).ravel())
            gmsh.model.addPhysicalGroup(2, [entity], int(num), name_of.get(num, ""))
        for name, num in numbers.items():
            sel = vert_tag == num
            entity = gmsh.model.addDiscreteEntity(0)
            if sel.any():
                gmsh.model.mesh.addElementsByType(entity, POINT, vert_ids[sel], vert[sel] + 1)
            gmsh.model.addPhysicalGroup(0, [entity], int(num), name)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.option.setNumber("Mesh.Binary", int(binary))
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        gmsh.option.setNumber("PostProcessing.SaveMesh", 0)
        gmsh.write(str(tmp))
        # element data cover all elements (zero-padded): meshio requires it
        all_ids = 1 + np.arange(p + k + m)
        views = [(name, "NodeData", node_ids, _as_float(name, a, path)) for name, a in mesh.point_data.items()]
        for name, a in mesh.cell_data.items():
            views.append((name, "ElementData", all_ids, pad_rows(_as_float(name, a, path), p + k, 0)))
        for name, a in mesh.face_data.items():
            values = pad_rows(_as_float(name, a, path)[order], p, m)
            views.append((FACE_PREFIX + name, "ElementData", all_ids, values))
        for name, kind, ids, values in views:
            v = gmsh.view.add(name)
            gmsh.view.addHomogeneousModelData(v, 0, "otrbm", kind, ids, values.ravel(), numComponents=len(values[0]))
            gmsh.view.write(v, str(tmp), append=True)


def _stack(parts: list[tuple[int, np.ndarray, np.ndarray]], nodes: int) -> tuple[np.ndarray, ...]:
    """``[(tag, element ids, node ids), ...]`` -> ``(tag per element, element ids, nodes (k, nodes))``."""
    if not parts:
        return np.zeros(0, np.int32), np.zeros(0, np.uint64), np.zeros((0, nodes), np.uint64)
    tags = np.repeat([p[0] for p in parts], [len(p[1]) for p in parts]).astype(np.int32)
    return tags, np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts]).reshape(-1, nodes)


def _sorted_index(tags: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Position of each ``query`` tag in the sorted array ``tags`` (-1 where absent)."""
    if len(tags) == 0:
        return np.full(len(query), -1)
    pos = np.minimum(np.searchsorted(tags, query), len(tags) - 1)
    return np.where(tags[pos] == query, pos, -1)


def read_msh(path: PathLike, labels: LabelSpec = None, units: str | None = None) -> Mesh:
    """Read a Gmsh mesh file (coordinates in ``units``, default mm); see the module docstring."""
    path = Path(path)
    if not path.is_file():
        raise MeshFormatError(f"{path}: file not found. Fix: check the path")
    with path.open("rb") as fh:
        head = fh.read(64).lstrip()
    if not head.startswith((b"$MeshFormat", b"$Comments", b"$PhysicalNames")):
        raise MeshFormatError(
            f"{path}: not a Gmsh mesh file (it should start with $MeshFormat). "
            "Fix: check the file; supported mesh formats: .vtu .vtk .msh openCARP .pts/.elem"
        )
    with gmsh_session() as gmsh:
        gmsh.model.add("otrbm_read")
        views_before = set(gmsh.view.getTags())
        try:
            gmsh.merge(str(path))  # not gmsh.open: that clears every model of a running session
        except Exception as exc:  # gmsh raises plain Exception with its last error
            raise MeshFormatError(
                f"{path}: Gmsh cannot read this file: {exc}. Fix: check that it is complete"
            ) from None
        model = gmsh.model
        bad = sorted(
            {int(t) for d in (1, 2, 3) for t in model.mesh.getElementTypes(d)} - {TET, TRIANGLE} - set(_IGNORED)
        )
        if bad:
            names = [model.mesh.getElementProperties(t)[0] for t in bad]
            raise MeshFormatError(
                f"{path}: unsupported element type(s) {names}; otrbm needs linear tetrahedra "
                "(with boundary triangles). Fix: regenerate with linear tets (gmsh -3 -order 1)"
            )
        node_tags, coords, _ = model.mesh.getNodes()
        node_order = np.argsort(node_tags)
        node_sorted = node_tags[node_order]
        points = coords.reshape(-1, 3)[node_order]

        def node_index(t: np.ndarray) -> np.ndarray:
            return np.searchsorted(node_sorted, t)

        tet_tags, tet_nodes = model.mesh.getElementsByType(TET)
        tet_order = np.argsort(tet_tags)
        tet_tags = tet_tags[tet_order]
        tets = node_index(tet_nodes.reshape(-1, 4)[tet_order])

        groups = model.getPhysicalGroups()
        face_parts, face_names = [], {}
        if any(d == 2 for d, _ in groups):
            for d, num in groups:
                if d != 2:
                    continue
                face_names[model.getPhysicalName(2, num) or f"tag_{num}"] = num
                for e in model.getEntitiesForPhysicalGroup(2, num):
                    face_parts.append((num, *model.mesh.getElementsByType(TRIANGLE, e)))
        else:
            for _, e in model.getEntities(2):
                face_parts.append((e, *model.mesh.getElementsByType(TRIANGLE, e)))
        face_tag, face_ids, tri = _stack(face_parts, 3)
        face_order = np.argsort(face_ids, kind="stable")  # file order of the elements
        face_ids, tri, face_tag = face_ids[face_order], node_index(tri[face_order]), face_tag[face_order]

        vert_parts, point_names = [], {}
        for d, num in groups:
            if d == 0:
                point_names[model.getPhysicalName(0, num) or f"tag_{num}"] = num
                for e in model.getEntitiesForPhysicalGroup(0, num):
                    vert_parts.append((num, *model.mesh.getElementsByType(POINT, e)))
        vert_tag, _, vert = _stack(vert_parts, 1)
        vert = node_index(vert[:, 0])

        cell_data: dict[str, np.ndarray] = {}
        volumes = [num for d, num in groups if d == 3]
        if len(volumes) > 1:
            region = np.zeros(len(tets), np.int64)
            for num in volumes:
                for e in model.getEntitiesForPhysicalGroup(3, num):
                    ids = model.mesh.getElementsByType(TET, e)[0]
                    region[np.searchsorted(tet_tags, ids)] = num
            cell_data["region"] = region

        point_data: dict[str, np.ndarray] = {}
        face_data: dict[str, np.ndarray] = {}
        for v in sorted(set(gmsh.view.getTags()) - views_before):
            name = gmsh.option.getString(f"View[{gmsh.view.getIndex(v)}].Name")
            try:
                kind, ids, values, _, ncomp = gmsh.view.getHomogeneousModelData(v, 0)
            except Exception:  # list-based or non-homogeneous views: not mesh data
                continue
            values = values.reshape(-1, ncomp)
            if kind == "NodeData":
                target, pos = point_data, _sorted_index(node_sorted, ids)
                size, key = len(points), name
            elif kind == "ElementData" and name.startswith(FACE_PREFIX):
                target, pos = face_data, _sorted_index(face_ids, ids)
                size, key = len(tri), name[len(FACE_PREFIX):]
            elif kind == "ElementData":
                target, pos = cell_data, _sorted_index(tet_tags, ids)
                size, key = len(tets), name
            else:
                continue
            arr = np.zeros((size, ncomp))
            hit = pos >= 0
            arr[pos[hit]] = values[hit]
            target[key] = arr[:, 0] if ncomp == 1 else arr
    return assemble(
        scale_points(points, units), tets, tri, face_tag, vert, vert_tag, face_names, point_names,
        point_data, cell_data, face_data, labels=labels, source=str(path),
    )  # fmt: skip
