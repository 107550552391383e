"""In-memory conversion between :class:`~otrbm.mesh.core.Mesh` and meshio / pyvista objects.

:func:`to_meshio` / :func:`to_pyvista` lay a mesh out as otrbm's files hold it (tets, then
boundary triangles, then point-set vertices; cell arrays ``cell_kind`` and ``tag``; numeric
field data, see :mod:`otrbm.mesh.metadata` and ``docs/formats.md``). :func:`meshio_parts` /
:func:`pyvista_parts` read such objects -- and those made by other tools -- back into the raw
arrays of :func:`otrbm.mesh.assemble.assemble_arrays`; the meshes are built by
:func:`otrbm.mesh.core.from_meshio` / :func:`~otrbm.mesh.core.from_pyvista` (also re-exported
by :mod:`otrbm.io`), since this module sits below :mod:`otrbm.mesh.core`. The reading rules
(tag array names, ``region``, ignored cell types, bookkeeping arrays) are in ``docs/formats.md``.
meshio and pyvista are imported only when a conversion needs them.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import MeshFormatError
from .metadata import (
    BOUNDARY_FACE,
    CELL_KIND,
    FACE_PREFIX,
    IGNORED_CELLS,
    POINT_SET_VERTEX,
    RESERVED_CELL_ARRAYS,
    VOLUME,
    decode_metadata,
    encode_metadata,
    find_tag_array,
    is_bookkeeping,
    pad_missing,
    restore_array,
)
from .tags import CANONICAL_TAGS
from .vtk_grid import VTK_TETRA, VTK_TRIANGLE, VTK_VERTEX, GridArrays, GridView, is_plain_grid

if TYPE_CHECKING:
    from .core import Mesh


# ------------------------------------------------------------- cell layout
def _file_number(name: str) -> int | None:
    """``n`` of a name ``tag_<n>`` (how readers name an unnamed point set or face tag number ``n``)."""
    m = re.fullmatch(r"tag_(\d{1,9})", name)
    return int(m.group(1)) if m else None


def point_set_numbers(mesh: Mesh) -> dict[str, int]:
    """Integer number of each point set, as stored in the vertex cells (and accepted by ``--labels``).

    A set that shares its name with a face tag reuses that number; a set named ``tag_<n>``
    (an unnamed set of a file) gets ``n`` back when free; otherwise its canonical number
    when free, else a fresh one. Distinct names get distinct numbers; the order is that of
    ``mesh.point_sets``.
    """
    used = set(mesh.tags.values()) | set(np.unique(mesh.face_tags).tolist())
    fixed: dict[str, int] = {}
    for name in mesh.point_sets:
        if name in mesh.tags:
            fixed[name] = mesh.tags[name]
    for name in mesh.point_sets:
        n = _file_number(name)
        if name not in fixed and n is not None and n not in used:
            fixed[name] = n
            used.add(n)
    fresh = max([*used, *CANONICAL_TAGS.values(), 0]) + 1
    out: dict[str, int] = {}
    for name in mesh.point_sets:
        number = fixed.get(name)
        if number is None:
            number = CANONICAL_TAGS.get(name)
            if number is None or number in used:
                number, fresh = fresh, fresh + 1
            used.add(number)
        out[name] = number
    return out


def vertex_cells(mesh: Mesh, numbers: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated point-set nodes and their set numbers: ``(nodes (V,), numbers (V,))``."""
    sets = list(mesh.point_sets.items())
    if not sets:
        return np.zeros(0, np.int64), np.zeros(0, np.int32)
    nodes = np.concatenate([np.asarray(v, np.int64) for _, v in sets])
    tags = np.repeat(np.array([numbers[k] for k, _ in sets], np.int32), [len(v) for _, v in sets])
    return nodes, tags


def check_reserved(mesh: Mesh, target: str) -> None:
    """Raise :class:`MeshFormatError` when ``mesh.cell_data`` uses a name the writers need themselves."""
    clash = [k for k in RESERVED_CELL_ARRAYS if k in mesh.cell_data]
    if clash:
        raise MeshFormatError(
            f"{target}: cell_data {clash[0]!r} has a name reserved for the file layout "
            f"(reserved: {', '.join(RESERVED_CELL_ARRAYS)}). Fix: rename the array"
        )


def _split_names(field_data: Mapping) -> tuple[dict[str, int], dict[str, int], dict[str, int]]:
    """meshio ``field_data`` -> (face names, point-set names, volume names), each name -> number."""
    faces, points, volumes = {}, {}, {}
    for name, value in (field_data or {}).items():
        v = np.asarray(value).reshape(-1)
        if v.size == 0 or v.size > 2 or not np.issubdtype(v.dtype, np.number):
            continue
        dim = int(v[1]) if v.size == 2 else 2
        if dim == 2:
            faces[str(name)] = int(v[0])
        elif dim == 0:
            points[str(name)] = int(v[0])
        elif dim == 3:
            volumes[str(name)] = int(v[0])
    return faces, points, volumes


# ---------------------------------------------------------------------- meshio
def to_meshio(mesh: Mesh):
    """Convert to a :class:`meshio.Mesh`: tetra, triangle and vertex blocks, cell arrays ``cell_kind`` and ``tag``.

    Per-tet and per-face arrays are filled with :func:`~.metadata.missing_value` on the
    other blocks; tag names are ``field_data = {name: [number, dim]}``.
    """
    import meshio

    check_reserved(mesh, "meshio mesh")
    numbers = point_set_numbers(mesh)
    vert, vert_tag = vertex_cells(mesh, numbers)
    cells = [("tetra", mesh.tets)]
    tag = [np.zeros(mesh.n_tets, np.int32)]
    kind = [np.full(mesh.n_tets, VOLUME, np.int32)]
    if mesh.n_faces:
        cells.append(("triangle", mesh.faces))
        tag.append(mesh.face_tags)
        kind.append(np.full(mesh.n_faces, BOUNDARY_FACE, np.int32))
    if len(vert):
        cells.append(("vertex", vert[:, None]))
        tag.append(vert_tag)
        kind.append(np.full(len(vert), POINT_SET_VERTEX, np.int32))
    sizes = [len(c[1]) for c in cells]
    cuts = np.cumsum(sizes)[:-1]
    rest = sum(sizes) - mesh.n_tets
    cell_data = {CELL_KIND: kind, "tag": tag}
    for k, a in mesh.cell_data.items():
        cell_data[k] = np.split(pad_missing(a, 0, rest), cuts)
    for k, a in mesh.face_data.items():
        cell_data[FACE_PREFIX + k] = np.split(pad_missing(a, mesh.n_tets, len(vert)), cuts)
    field_data = {name: np.array([num, 2]) for name, num in mesh.tags.items()}
    for name, num in numbers.items():
        field_data.setdefault(name, np.array([num, 0]))
    return meshio.Mesh(
        mesh.points.copy(),
        cells,
        point_data={k: v.copy() for k, v in mesh.point_data.items()},
        cell_data=cell_data,
        field_data=field_data,
    )


def _kind_matches(kind_of_type: Mapping[str, np.ndarray | None]) -> bool:
    """True when a ``cell_kind`` array is 0 on every tet, 1 on every triangle, 2 on every vertex."""
    expected = {"tetra": VOLUME, "triangle": BOUNDARY_FACE, "vertex": POINT_SET_VERTEX}
    return all(v is None or np.all(np.asarray(v) == expected[t]) for t, v in kind_of_type.items())


def meshio_parts(m, source: str = "meshio mesh") -> dict[str, Any]:
    """The raw arrays of a :class:`meshio.Mesh`: the arguments of :func:`~otrbm.mesh.core.assemble`.

    Also reads what meshio makes of otrbm's own ``.vtu`` / ``.vtk`` files (their
    numeric field data restore tag names, array shapes and booleans). The rules
    are in ``docs/formats.md``; :func:`otrbm.mesh.core.from_meshio` builds the mesh.
    """
    types = [b.type for b in m.cells]
    bad = sorted(set(types) - {"tetra", "triangle", "vertex"} - IGNORED_CELLS)
    if bad:
        raise MeshFormatError(
            f"{source}: unsupported cell type(s) {bad}; otrbm needs linear tetrahedra "
            "(with optional boundary triangles and vertices). Fix: convert to linear tets, "
            "e.g. gmsh -3 -order 1, or drop these cells"
        )
    blocks = {t: [i for i, bt in enumerate(types) if bt == t] for t in ("tetra", "triangle", "vertex")}

    def gather(t: str, arrays: list) -> np.ndarray | None:
        parts = [np.asarray(arrays[i]) for i in blocks[t]]
        return np.concatenate(parts) if parts else None

    conn = [b.data for b in m.cells]
    tets = gather("tetra", conn)
    if tets is None:
        raise MeshFormatError(f"{source}: no tetrahedra found (cell types {sorted(set(types)) or 'none'})")
    tri = gather("triangle", conn)
    vert = gather("vertex", conn)
    cell_data = dict(m.cell_data or {})
    field = getattr(m, "field_data", None) or {}
    meta = decode_metadata(field, source, fallback=False)
    arrays = meta.arrays
    tag_name = find_tag_array(cell_data)
    tri_tag = vert_tag = None
    tet_data: dict[str, np.ndarray] = {}
    if tag_name is not None:
        tag_arrays = cell_data[tag_name]
        tri_tag = gather("triangle", tag_arrays)
        vert_tag = gather("vertex", tag_arrays)
        tet_tag = gather("tetra", tag_arrays)
        if len(np.unique(tet_tag)) > 1 and "region" not in cell_data:
            tet_data["region"] = tet_tag.astype(np.int64)
    if CELL_KIND in cell_data and _kind_matches({t: gather(t, cell_data[CELL_KIND]) for t in blocks}):
        del cell_data[CELL_KIND]
    face_data = {}
    for k, block_arrays in cell_data.items():
        if k == tag_name or is_bookkeeping(k):
            continue
        if k.startswith(FACE_PREFIX):
            if tri is not None:
                name = k[len(FACE_PREFIX) :]
                face_data[name] = restore_array(gather("triangle", block_arrays), arrays.get(("face", name)), source, k)
        else:
            tet_data[k] = restore_array(gather("tetra", block_arrays), arrays.get(("cell", k)), source, k)
    if meta.otrbm:
        face_names, point_names = meta.face_names, meta.point_names
    else:
        face_names, point_names, _ = _split_names(field)
    point_sets_extra = {str(k): np.asarray(v, np.int64) for k, v in (getattr(m, "point_sets", None) or {}).items()}
    if point_sets_extra:
        extra_nodes = np.concatenate(list(point_sets_extra.values()))
        fresh = max([*face_names.values(), *point_names.values(), *CANONICAL_TAGS.values(), 0]) + 1
        extra_numbers = {k: fresh + i for i, k in enumerate(point_sets_extra)}
        extra_tags = np.repeat(list(extra_numbers.values()), [len(v) for v in point_sets_extra.values()])
        vert = extra_nodes if vert is None else np.concatenate([vert, extra_nodes])
        vert_tag = extra_tags if vert_tag is None else np.concatenate([np.asarray(vert_tag), extra_tags])
        point_names = {**point_names, **extra_numbers}
    point_data = {
        k: restore_array(v, arrays.get(("point", k)), source, k)
        for k, v in (m.point_data or {}).items()
        if not is_bookkeeping(k)
    }
    return dict(
        points=m.points, tets=tets, tri=tri, tri_tag=tri_tag, vert=vert, vert_tag=vert_tag,
        face_names=face_names, point_names=point_names,
        point_data=point_data, cell_data=tet_data, face_data=face_data,
    )  # fmt: skip


# --------------------------------------------------------------------- pyvista
def _flat(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a.reshape(len(a), -1) if a.ndim > 2 else a


def _stored(a: np.ndarray) -> np.ndarray:
    """Array as VTK stores it: booleans as uint8, more than two dimensions flattened to (n, k)."""
    a = np.asarray(a)
    return _flat(a.astype(np.uint8) if a.dtype == bool else a)


def to_pyvista(mesh: Mesh, boundary: bool = True):
    """Convert to a :class:`pyvista.UnstructuredGrid`.

    With ``boundary`` (default) the grid holds the tets, then the tagged boundary
    triangles, then one vertex cell per point-set node, in the layout of
    ``docs/formats.md`` (this is what ``.vtu`` / ``.vtk`` files contain).
    ``boundary=False`` gives the tets alone with point and per-tet cell data (for
    plotting or VTK filters).
    """
    import pyvista as pv

    grid = pv.wrap(to_vtk(mesh, boundary))
    grid.points = np.array(mesh.points, dtype=np.float64)  # its own points: moving them leaves the mesh alone
    return grid


def to_vtk(mesh: Mesh, boundary: bool = True):
    """The grid of :func:`to_pyvista` as a plain ``vtkUnstructuredGrid`` (what VTK's file writers take;
    no pyvista import)."""
    return grid_arrays(mesh, boundary).to_vtk()


def grid_arrays(mesh: Mesh, boundary: bool = True) -> GridArrays:
    """The grid of :func:`to_vtk` as plain arrays (:class:`~otrbm.mesh.vtk_grid.GridArrays`; no VTK import).
    The first point and cell arrays are the active scalars, as pyvista sets them."""
    if boundary:
        check_reserved(mesh, "pyvista grid")
    numbers = point_set_numbers(mesh) if boundary else {}
    vert, vert_tag = vertex_cells(mesh, numbers) if boundary else (np.zeros(0, np.int64), np.zeros(0, np.int32))
    faces = mesh.faces if boundary else np.zeros((0, 3), np.int64)
    m, k, v = mesh.n_tets, len(faces), len(vert)
    connectivity = np.concatenate([mesh.tets.ravel(), faces.ravel(), np.asarray(vert).ravel()])
    offsets = np.concatenate([[0], np.cumsum(np.repeat([4, 3, 1], [m, k, v]))])
    types = np.repeat(np.array([VTK_TETRA, VTK_TRIANGLE, VTK_VERTEX], np.uint8), [m, k, v])
    point_data = {key: _stored(a) for key, a in mesh.point_data.items()}
    cell_data = {}
    if boundary:
        cell_data[CELL_KIND] = np.repeat(np.array([VOLUME, BOUNDARY_FACE, POINT_SET_VERTEX], np.int32), [m, k, v])
        cell_data["tag"] = np.concatenate([np.zeros(m, np.int32), mesh.face_tags[:k], vert_tag])
    for key, a in mesh.cell_data.items():
        cell_data[key] = _stored(pad_missing(a, 0, k + v))
    arrays = {"point": mesh.point_data, "cell": mesh.cell_data}
    if boundary:
        for key, a in mesh.face_data.items():
            cell_data[FACE_PREFIX + key] = _stored(pad_missing(a, m, v))
        arrays["face"] = mesh.face_data
    meta = encode_metadata(mesh.tags if boundary else None, numbers, arrays)
    active = {kind: {"Scalars": next(iter(data))} if data else {} for kind, data in (("point", point_data),
                                                                                     ("cell", cell_data))}
    return GridArrays(np.asarray(mesh.points, dtype=np.float64), connectivity, offsets, types, point_data, cell_data,
                      meta, active)


def cells_of_type(grid, cell_type: int, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """``(cell indices, connectivity (k, n_nodes))`` of the cells of one VTK type (vectorised)."""
    types = np.asarray(grid.celltypes)
    idx = np.flatnonzero(types == cell_type)
    offsets = np.asarray(grid.cell_offsets if hasattr(type(grid), "cell_offsets") else grid.offset)
    conn = np.asarray(grid.cell_connectivity)
    return idx, conn[offsets[idx][:, None] + np.arange(n_nodes)].astype(np.int64)


def unstructured(obj, source: str):
    """Wrap a VTK/pyvista data set as a :class:`pyvista.UnstructuredGrid` (a plain VTK unstructured grid, as
    the file readers give, as a :class:`~otrbm.mesh.vtk_grid.GridView`: no pyvista import)."""
    if isinstance(obj, GridArrays):
        return obj
    if is_plain_grid(obj):
        view = GridView.of(obj)
        if view is not None:
            return view
    import pyvista as pv

    grid = obj if isinstance(obj, pv.DataSet) else pv.wrap(obj)
    if grid is None or not isinstance(grid, pv.DataSet):
        raise MeshFormatError(f"{source}: not a VTK data set (got {type(obj).__name__})")
    if not isinstance(grid, pv.UnstructuredGrid):
        grid = grid.cast_to_unstructured_grid()
    return grid


#: VTK cell types skipped without a warning: empty cells, lines, poly-lines, quads
IGNORED_VTK_CELLS: frozenset[int] = frozenset({0, 3, 4, 9})


def check_cell_types(
    grid, allowed: set[int], source: str, fix: str, ignored: frozenset[int] = IGNORED_VTK_CELLS
) -> None:
    """Raise :class:`MeshFormatError` for VTK cell types outside ``allowed`` and ``ignored``."""
    present = set(np.unique(np.asarray(grid.celltypes)).tolist())
    bad = sorted(present - allowed - set(ignored))
    if bad:
        import pyvista as pv

        names = [pv.CellType(t).name for t in bad]
        raise MeshFormatError(f"{source}: unsupported VTK cell type(s) {names}. Fix: {fix}")


def pyvista_parts(grid, source: str = "pyvista grid") -> dict[str, Any]:
    """The raw arrays of a pyvista/VTK data set: the arguments of :func:`~otrbm.mesh.core.assemble`.

    The rules are in ``docs/formats.md``; :func:`otrbm.mesh.core.from_pyvista` builds the mesh.
    """
    grid = unstructured(grid, source)
    check_cell_types(
        grid, {10, 5, 1}, source,
        "otrbm needs linear tetrahedra (plus optional boundary triangles and vertices); "
        "convert to linear tets first (e.g. gmsh -3 -order 1 or TetGen)",
    )  # fmt: skip
    tet_idx, tets = cells_of_type(grid, 10, 4)
    tri_idx, tri = cells_of_type(grid, 5, 3)
    vert_idx, vert = cells_of_type(grid, 1, 1)
    meta = decode_metadata(grid.field_data, source)
    arrays = meta.arrays
    cell_keys = list(grid.cell_data.keys())
    tag_name = find_tag_array(cell_keys)
    tri_tag = vert_tag = None
    cell_data: dict[str, np.ndarray] = {}
    if tag_name is not None:
        tag = np.asarray(grid.cell_data[tag_name])
        tag = tag[:, 0] if tag.ndim > 1 else tag
        tri_tag, vert_tag = tag[tri_idx], tag[vert_idx]
        if len(np.unique(tag[tet_idx])) > 1 and "region" not in cell_keys:
            cell_data["region"] = tag[tet_idx].astype(np.int64)
    if CELL_KIND in cell_keys:
        kind = np.asarray(grid.cell_data[CELL_KIND]).reshape(grid.n_cells, -1)[:, 0]
        if _kind_matches({"tetra": kind[tet_idx], "triangle": kind[tri_idx], "vertex": kind[vert_idx]}):
            cell_keys.remove(CELL_KIND)
    face_data: dict[str, np.ndarray] = {}
    for k in cell_keys:
        if k == tag_name or is_bookkeeping(k):
            continue
        a = np.asarray(grid.cell_data[k])
        if k.startswith(FACE_PREFIX):
            name = k[len(FACE_PREFIX) :]
            face_data[name] = restore_array(a[tri_idx], arrays.get(("face", name)), source, f"cell array {k!r}")
        else:
            cell_data[k] = restore_array(a[tet_idx], arrays.get(("cell", k)), source, f"cell array {k!r}")
    point_data = {
        k: restore_array(grid.point_data[k], arrays.get(("point", k)), source, f"point array {k!r}")
        for k in grid.point_data
        if not is_bookkeeping(k)
    }
    return dict(
        points=np.asarray(grid.points), tets=tets, tri=tri, tri_tag=tri_tag, vert=vert[:, 0], vert_tag=vert_tag,
        face_names=meta.face_names, point_names=meta.point_names,
        point_data=point_data, cell_data=cell_data, face_data=face_data,
    )  # fmt: skip


__all__ = [
    "IGNORED_VTK_CELLS",
    "cells_of_type",
    "check_cell_types",
    "check_reserved",
    "meshio_parts",
    "point_set_numbers",
    "pyvista_parts",
    "to_meshio",
    "to_pyvista",
    "unstructured",
    "vertex_cells",
]
