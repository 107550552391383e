"""Gmsh ``.msh`` files (written as MSH 4.1 binary), through the gmsh Python API.

Physical groups carry the tags:

* 3D groups are the volume (one group ``volume`` when written by otrbm); when a
  file has several, the tet's group number becomes ``cell_data["region"]``;
* 2D groups are the face tags, by name (unnamed groups: ``tag_<n>``); a file
  without 2D groups gets its surface entity numbers as tags;
* 0D groups are point sets (one point element per node, one entity per set).

Point, per-tet and per-face arrays are stored as ``$NodeData`` / ``$ElementData``
views (per-face arrays named ``face:NAME``; element data cover all elements,
NaN on the elements where they do not apply, so that meshio reads them too and
nobody mistakes the filling for data). Limitations of the format: data
come back as float64 (integers and booleans exactly, but with that dtype),
arrays of more than two dimensions come back flattened to (n, k) and only the
first time step of a view is read. Boundary faces are written grouped by tag
(stable), so they read back in that order. Any Gmsh-readable mesh file
(MSH 2.2/4.x, ASCII/binary) can be read; lines and quads are ignored, other
non-tet elements are an error.

The gmsh API has global state: calls here are serialised with a lock, and an
already initialised gmsh session (yours) is left as it was.

Writing: Gmsh reports success even when the disk fills up and the file is cut
short, so the free space is checked first against the size the binary file will
have (:func:`msh_size`), and the written file is read back before it replaces the
target (:func:`verify_msh`: the ``$Nodes`` / ``$Elements`` counts and one
complete section per data view).
"""

from __future__ import annotations

import errno
import mmap
import os
import re
import threading
from collections.abc import Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from ..mesh.assemble import LabelSpec
from ..mesh.core import Mesh, assemble
from ..mesh.interop import point_set_numbers, vertex_cells
from ..mesh.metadata import FACE_PREFIX, pad_missing
from .atomic import WriteError, atomic_path, check_space, incomplete_write
from .units import scale_points

PathLike = str | os.PathLike

_LOCK = threading.RLock()

#: gmsh element type numbers
TET, TRIANGLE, POINT = 4, 2, 15
_IGNORED = {1: "line", 8: "line3", 3: "quad"}
_OPTIONS = ("General.Terminal", "General.Verbosity", "Mesh.Binary", "Mesh.MshFileVersion", "Mesh.SaveAll",
            "PostProcessing.SaveMesh")  # fmt: skip


def renumber_for_locality(gmsh) -> None:
    """Renumber the current model's mesh nodes by gmsh's reverse Cuthill–McKee (``computeRenumbering("RCMK")``,
    in C++): neighbouring nodes get nearby tags, so the mesh read in tag order is local in memory
    (:mod:`otrbm.mesh.ordering`)."""
    old, new = gmsh.model.mesh.computeRenumbering("RCMK")
    gmsh.model.mesh.renumberNodes(old, new)


@contextmanager
def gmsh_session(options: Mapping[str, float] | None = None, model: str | None = None):
    """Yield the ``gmsh`` module with ``options`` set (and a new ``model`` if named); restore any previous state.

    The one gmsh session manager of otrbm (file I/O, the built-in heart, tetrahedralisation):
    quiet, no user configuration files, interruptible from the main thread. A session opened
    here is finalised at the end; inside a caller's open session, the caller's current model,
    options and views are restored.
    """
    import gmsh

    with _LOCK:
        own = not gmsh.isInitialized()
        opts = {"General.Terminal": 0, "General.Verbosity": 1, **(options or {})}
        if own:
            gmsh.initialize(readConfigFiles=False, interruptible=threading.current_thread() is threading.main_thread())
            previous, saved, views = None, {}, set()
        else:
            previous = gmsh.model.getCurrent()
            saved = {k: gmsh.option.getNumber(k) for k in dict.fromkeys([*_OPTIONS, *opts])}
            views = set(gmsh.view.getTags())
        for key, value in opts.items():
            gmsh.option.setNumber(key, value)
        if model:
            gmsh.model.add(model)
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
    point_arrays = {name: _as_float(name, a, path) for name, a in mesh.point_data.items()}
    cell_arrays = {name: _as_float(name, a, path) for name, a in mesh.cell_data.items()}
    face_arrays = {name: _as_float(name, a, path)[order] for name, a in mesh.face_data.items()}
    if binary:
        element_widths = [a.shape[1] for a in (*cell_arrays.values(), *face_arrays.values())]
        check_space(path, msh_size(n, m, k, p, [a.shape[1] for a in point_arrays.values()], element_widths))
    n_views = len(point_arrays) + len(cell_arrays) + len(face_arrays)

    def verify(tmp: Path) -> None:
        verify_msh(tmp, path, n, p + k + m, n_views)

    with gmsh_session() as gmsh, atomic_path(path, verify=verify) as tmp:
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
        _gmsh_call(gmsh.write, str(tmp), target=path)
        # element data cover all elements (NaN where they do not apply): meshio requires it
        all_ids = 1 + np.arange(p + k + m)
        views = [(name, "NodeData", node_ids, a) for name, a in point_arrays.items()]
        for name, a in cell_arrays.items():
            views.append((name, "ElementData", all_ids, pad_missing(a, p + k, 0)))
        for name, a in face_arrays.items():
            views.append((FACE_PREFIX + name, "ElementData", all_ids, pad_missing(a, p, m)))
        for name, kind, ids, values in views:
            v = gmsh.view.add(name)
            gmsh.view.addHomogeneousModelData(v, 0, "otrbm", kind, ids, values.ravel(), numComponents=len(values[0]))
            _gmsh_call(gmsh.view.write, v, str(tmp), append=True, target=path)


def _gmsh_call(func, *args, target: Path, **kwargs) -> None:
    """Call a gmsh writer; its failure (a plain Exception: cannot open the file, ...) is a :class:`WriteError`."""
    try:
        func(*args, **kwargs)
    except Exception as exc:  # noqa: BLE001 - gmsh raises plain Exception with its last error
        raise WriteError(
            f"{target}: Gmsh cannot write the file: {exc}. Fix: check the free disk space and the "
            "permissions of the folder",
            errno.EIO,
            os.fspath(target),
        ) from None


def msh_size(n_nodes: int, n_tets: int, n_faces: int, n_vertices: int,
             node_widths: Sequence[int] = (), element_widths: Sequence[int] = ()) -> int:  # fmt: skip
    """Bytes of the MSH 4.1 binary file :func:`write_msh` writes (a lower bound: headers not counted)."""
    elements = n_tets + n_faces + n_vertices
    size = n_nodes * (8 + 24) + n_tets * 40 + n_faces * 32 + n_vertices * 16
    size += sum(n_nodes * (4 + 8 * w) for w in node_widths)
    size += sum(elements * (4 + 8 * w) for w in element_widths)
    return size


def verify_msh(tmp: PathLike, target: PathLike, n_nodes: int, n_elements: int, n_views: int) -> None:
    """Read back a written ``.msh``: header, node and element counts, closing tags, one section per view."""
    tmp = Path(tmp)
    size = tmp.stat().st_size
    problem = None
    if size == 0:
        problem = "the file is empty"
    else:
        with tmp.open("rb") as fh:
            data = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            problem = _msh_problem(data, n_nodes, n_elements, n_views)
        finally:
            data.close()
    if problem:
        raise incomplete_write(target, problem)


#: MSH section names (``$Name`` ... ``$EndName``)
_SECTIONS = (b"MeshFormat", b"PhysicalNames", b"Entities", b"PartitionedEntities", b"Nodes", b"Elements",
             b"Periodic", b"GhostElements", b"Parametrizations", b"NodeData", b"ElementData",
             b"ElementNodeData", b"InterpolationScheme", b"Comments")  # fmt: skip
# whole header lines only: binary data may contain "\n$" (and, with negligible odds, a whole known name)
_MARKER = re.compile(rb"\n\$(End)?(" + b"|".join(_SECTIONS) + rb")\r?(?=\n|\Z)")


def _markers(data) -> list[tuple[int, bool, bytes]]:
    """``(end position, is a $End line, section name)`` of every section line, in one pass."""
    return [(m.end(), m.group(1) is not None, m.group(2)) for m in _MARKER.finditer(data)]


def _open_sections(markers: list[tuple[int, bool, bytes]], size: int, tail: bytes) -> str | None:
    """Why the section lines show a cut file (a section opened but not closed, or not closed at the end)."""
    for name in (b"Nodes", b"Elements", b"NodeData", b"ElementData", b"ElementNodeData"):
        opened = sum(1 for _, end, n in markers if n == name and not end)
        closed = sum(1 for _, end, n in markers if n == name and end)
        if opened > closed:
            return f"{opened - closed} ${name.decode()} section(s) without ${'End' + name.decode()}"
    if markers:
        pos, is_end, name = markers[-1]
        last_open = next((n for _, end, n in reversed(markers) if not end), name)
        after = size - pos  # bytes after the last section line: whitespace only
        if not is_end or name != last_open or after > len(tail) or tail[len(tail) - after :].strip():
            return f"the last section (${last_open.decode()}) has no closing line"
    return None


def _truncation(path: Path) -> str | None:
    """Why a Gmsh file looks cut short (an open section, no closing line at the end), or ``None``.

    Gmsh itself reads a file cut inside a data view without complaint (the view is
    just missing). A file cut exactly between two sections cannot be told apart.
    """
    with path.open("rb") as fh:
        try:
            data = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:  # empty
            return "the file is empty"
    try:
        tail = data[max(len(data) - 4096, 0) :]
        return _open_sections(_markers(data), len(data), tail)
    finally:
        data.close()


def _msh_problem(data, n_nodes: int, n_elements: int, n_views: int) -> str | None:
    if data[:11] != b"$MeshFormat":
        return "no $MeshFormat header"
    head_end = data.find(b"$EndMeshFormat")
    if head_end < 0:
        return "no $EndMeshFormat"
    binary = data[11:head_end].split()[1:2] == [b"1"]
    for name, expected in ((b"Nodes", n_nodes), (b"Elements", n_elements)):
        start = data.find(b"\n$" + name + b"\n")
        if start < 0 or data.find(b"\n$End" + name, start) < 0:
            return f"the ${name.decode()} section is missing or incomplete"
        start += len(name) + 3
        if binary:
            numbers = np.frombuffer(data[start : start + 16], np.uint64)
            count = int(numbers[1]) if len(numbers) == 2 else -1
        else:
            fields = data[start : data.find(b"\n", start)].split()
            count = int(fields[1]) if len(fields) > 1 else -1
        if count != expected:
            return f"${name.decode()} declares {count}, {expected} written"
    markers = _markers(data)
    complete = sum(1 for _, end, name in markers if end and name in (b"NodeData", b"ElementData"))
    if complete != n_views:
        return f"{complete} of {n_views} data views complete"
    return _open_sections(markers, len(data), data[max(len(data) - 4096, 0) :])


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
    _check_msh_file(path)
    with gmsh_session() as gmsh:
        gmsh.model.add("otrbm_read")
        views_before = set(gmsh.view.getTags())
        _merge(gmsh, path)
        model = gmsh.model
        _check_element_types(model, path)
        node_sorted, points = _read_nodes(model)
        tet_tags, tets = _read_tets(model, node_sorted)
        groups = model.getPhysicalGroups()
        face_ids, tri, face_tag, face_names = _read_faces(model, groups, node_sorted)
        vert, vert_tag, point_names = _read_point_sets(model, groups, node_sorted)
        cell_data = _read_regions(model, groups, tet_tags)
        views = sorted(set(gmsh.view.getTags()) - views_before)
        point_data, view_cells, face_data = _read_views(gmsh, views, node_sorted, face_ids, tet_tags)
        cell_data.update(view_cells)
    return assemble(
        scale_points(points, units), tets, tri, face_tag, vert, vert_tag, face_names, point_names,
        point_data, cell_data, face_data, labels=labels, source=str(path),
    )  # fmt: skip


def _check_msh_file(path: Path) -> None:
    """Refuse a missing file, one that is not a Gmsh mesh file, and one cut short."""
    if not path.is_file():
        raise MeshFormatError(f"{path}: file not found. Fix: check the path")
    with path.open("rb") as fh:
        head = fh.read(64).lstrip()
    if not head.startswith((b"$MeshFormat", b"$Comments", b"$PhysicalNames")):
        raise MeshFormatError(
            f"{path}: not a Gmsh mesh file (it should start with $MeshFormat). "
            "Fix: check the file; supported mesh formats: .vtu .vtk .msh openCARP .pts/.elem"
        )
    problem = _truncation(path)
    if problem:
        raise MeshFormatError(
            f"{path}: not a readable Gmsh file: it is truncated ({problem}). Fix: the file is incomplete (an "
            "interrupted write or copy); write or copy it again"
        )


def _merge(gmsh, path: Path) -> None:
    """Load the file into the current model; Gmsh's failure is a :class:`MeshFormatError`."""
    try:
        gmsh.merge(str(path))  # not gmsh.open: that clears every model of a running session
    except Exception as exc:  # noqa: BLE001 - gmsh raises plain Exception with its last error
        raise MeshFormatError(
            f"{path}: Gmsh cannot read this file: {exc}. Fix: check that it is complete"
        ) from None


def _check_element_types(model, path: Path) -> None:
    """Refuse elements other than tets, triangles and the ignored ones (lines, quads)."""
    bad = sorted(
        {int(t) for d in (1, 2, 3) for t in model.mesh.getElementTypes(d)} - {TET, TRIANGLE} - set(_IGNORED)
    )
    if bad:
        names = [model.mesh.getElementProperties(t)[0] for t in bad]
        raise MeshFormatError(
            f"{path}: unsupported element type(s) {names}; otrbm needs linear tetrahedra "
            "(with boundary triangles). Fix: regenerate with linear tets (gmsh -3 -order 1)"
        )


def _read_nodes(model) -> tuple[np.ndarray, np.ndarray]:
    """``(sorted node tags, points in that order)``."""
    node_tags, coords, _ = model.mesh.getNodes()
    node_order = np.argsort(node_tags)
    return node_tags[node_order], coords.reshape(-1, 3)[node_order]


def _node_index(node_sorted: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.searchsorted(node_sorted, t)


def _read_tets(model, node_sorted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sorted tet element tags, tets as node indices in that order)``."""
    tet_tags, tet_nodes = model.mesh.getElementsByType(TET)
    tet_order = np.argsort(tet_tags)
    return tet_tags[tet_order], _node_index(node_sorted, tet_nodes.reshape(-1, 4)[tet_order])


def _read_faces(model, groups, node_sorted: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """Triangles in file order: ``(element ids, triangles, tag per triangle, tag names)``.

    Tags are the 2D physical groups; without any, the surface entity numbers.
    """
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
    return face_ids[face_order], _node_index(node_sorted, tri[face_order]), face_tag[face_order], face_names


def _read_point_sets(model, groups, node_sorted: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Point elements of the 0D physical groups: ``(node indices, set number per node, set names)``."""
    vert_parts, point_names = [], {}
    for d, num in groups:
        if d == 0:
            point_names[model.getPhysicalName(0, num) or f"tag_{num}"] = num
            for e in model.getEntitiesForPhysicalGroup(0, num):
                vert_parts.append((num, *model.mesh.getElementsByType(POINT, e)))
    vert_tag, _, vert = _stack(vert_parts, 1)
    return _node_index(node_sorted, vert[:, 0]), vert_tag, point_names


def _read_regions(model, groups, tet_tags: np.ndarray) -> dict[str, np.ndarray]:
    """``{"region": 3D group number per tet}`` when the file has several 3D groups, else ``{}``."""
    cell_data: dict[str, np.ndarray] = {}
    volumes = [num for d, num in groups if d == 3]
    if len(volumes) > 1:
        region = np.zeros(len(tet_tags), np.int64)
        for num in volumes:
            for e in model.getEntitiesForPhysicalGroup(3, num):
                ids = model.mesh.getElementsByType(TET, e)[0]
                region[np.searchsorted(tet_tags, ids)] = num
        cell_data["region"] = region
    return cell_data


def _read_views(
    gmsh, views: list[int], node_sorted: np.ndarray, face_ids: np.ndarray, tet_tags: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(point_data, cell_data, face_data)`` from the data views (first time step; other views skipped)."""
    point_data: dict[str, np.ndarray] = {}
    cell_data: dict[str, np.ndarray] = {}
    face_data: dict[str, np.ndarray] = {}
    for v in views:
        name = gmsh.option.getString(f"View[{gmsh.view.getIndex(v)}].Name")
        try:
            kind, ids, values, _, ncomp = gmsh.view.getHomogeneousModelData(v, 0)
        except Exception:  # noqa: BLE001, S112 - list-based or non-homogeneous views: not mesh data
            continue
        values = values.reshape(-1, ncomp)
        if kind == "NodeData":
            target, pos = point_data, _sorted_index(node_sorted, ids)
            size, key = len(node_sorted), name
        elif kind == "ElementData" and name.startswith(FACE_PREFIX):
            target, pos = face_data, _sorted_index(face_ids, ids)
            size, key = len(face_ids), name[len(FACE_PREFIX):]
        elif kind == "ElementData":
            target, pos = cell_data, _sorted_index(tet_tags, ids)
            size, key = len(tet_tags), name
        else:
            continue
        arr = np.zeros((size, ncomp))
        hit = pos >= 0
        arr[pos[hit]] = values[hit]
        target[key] = arr[:, 0] if ncomp == 1 else arr
    return point_data, cell_data, face_data
