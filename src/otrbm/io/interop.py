"""Conversion between :class:`~otrbm.mesh.Mesh` and meshio / pyvista objects.

Layout of the objects written here (and of otrbm's VTK and Gmsh files):

* the tetrahedra first, then one triangle per boundary face, then one vertex
  cell per node of each point set;
* an integer cell array ``tag``: 0 on the tets, the face tag on the triangles,
  the point-set number on the vertices;
* per-tet ``cell_data`` under its own name and per-face ``face_data`` under
  ``face:NAME``, both padded with zeros on the rows where they do not apply;
* tag names: meshio ``field_data`` ``{name: [number, dim]}`` (gmsh style:
  dim 2 for face tags, 0 for point sets); pyvista field data string arrays
  ``otrbm_tag_names`` / ``otrbm_point_set_names`` (``"name=number"`` entries),
  ``otrbm_array_shapes`` (``"point:name=3,3"``) and ``otrbm_bool_arrays``
  (``"cell:name"``) restoring the shapes and dtypes VTK flattens.

Readers accept objects made by other tools:

* the face tag array is the first of :data:`TAG_ARRAY_NAMES` present (tag,
  gmsh:physical, medit:ref, CellEntityIds, elemTag, cell_tags, boundary_id, ref,
  gmsh:geometrical); without one, triangles get tag 0 and vertices are dropped;
* numbers without a name become ``tag_<n>``;
* on the tets, that array becomes ``cell_data["region"]`` when it has more than
  one distinct value (several volume regions), and is dropped otherwise;
* lines, poly-lines, quads and empty cells are ignored (geometry edges, patches
  from other tools); any other cell type (hexahedra, quadratic elements, ...)
  is a :class:`~otrbm.errors.MeshFormatError`;
* array names starting with ``gmsh:`` or ``vtk`` are format bookkeeping, dropped.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import MeshFormatError, ParameterError
from ..mesh.core import Mesh
from ..mesh.tags import CANONICAL_TAGS, parse_label_map

#: names searched, in this order, for the integer tag array of the boundary triangles
TAG_ARRAY_NAMES: tuple[str, ...] = (
    "tag",
    "gmsh:physical",
    "medit:ref",
    "CellEntityIds",
    "elemTag",
    "cell_tags",
    "boundary_id",
    "ref",
    "gmsh:geometrical",
)

#: prefix of per-face arrays in containers whose cell arrays span tets and faces
FACE_PREFIX = "face:"

#: cell types skipped without a warning (meshio names)
IGNORED_CELLS: frozenset[str] = frozenset({"line", "line3", "quad"})

_BOOKKEEPING = ("gmsh:", "vtk")

#: length units accepted by readers and writers, as a factor to millimetres
UNITS: dict[str, float] = {"mm": 1.0, "um": 1e-3, "µm": 1e-3, "m": 1e3}

LabelSpec = str | Mapping | None


# --------------------------------------------------------------------- helpers
def unit_factor(units: str | None, default: str = "mm") -> float:
    """Millimetres per file unit for ``units`` (``"mm"``, ``"um"``/``"µm"`` or ``"m"``)."""
    u = default if units is None else str(units)
    if u not in UNITS:
        raise ParameterError(f"unknown length unit {u!r}. Fix: use one of {sorted(UNITS)}")
    return UNITS[u]


def scale_points(points: np.ndarray, units: str | None, default: str = "mm") -> np.ndarray:
    """Convert coordinates from ``units`` to mm (division by 1000 for µm, so the result is correctly rounded)."""
    f = unit_factor(units, default)
    if f == 1.0:
        return points
    if f < 1.0:
        return points / round(1.0 / f)
    return points * f


def apply_labels(mesh: Mesh, labels: LabelSpec) -> Mesh:
    """Rename/merge tags with a label spec (string, TOML path or dict; see :func:`parse_label_map`)."""
    if labels is None or (isinstance(labels, str) and not labels.strip()):
        return mesh
    return mesh.relabel(parse_label_map(labels))


def point_set_numbers(mesh: Mesh) -> dict[str, int]:
    """Integer number of each point set, as stored in the vertex cells.

    A set that shares its name with a face tag reuses that number; otherwise its
    canonical number when free, else a fresh one. Distinct names get distinct numbers.
    """
    used = set(mesh.tags.values()) | set(np.unique(mesh.face_tags).tolist())
    fresh = max([*used, *CANONICAL_TAGS.values(), 0]) + 1
    out: dict[str, int] = {}
    for name in mesh.point_sets:
        if name in mesh.tags:
            out[name] = mesh.tags[name]
            continue
        number = CANONICAL_TAGS.get(name)
        if number is None or number in used:
            number, fresh = fresh, fresh + 1
        out[name] = number
        used.add(number)
    return out


def vertex_cells(mesh: Mesh, numbers: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated point-set nodes and their set numbers: ``(nodes (V,), numbers (V,))``."""
    sets = list(mesh.point_sets.items())
    if not sets:
        return np.zeros(0, np.int64), np.zeros(0, np.int32)
    nodes = np.concatenate([np.asarray(v, np.int64) for _, v in sets])
    tags = np.repeat(np.array([numbers[k] for k, _ in sets], np.int32), [len(v) for _, v in sets])
    return nodes, tags


def pad_rows(a: np.ndarray, before: int, after: int) -> np.ndarray:
    """``a`` with ``before`` / ``after`` zero rows added (same dtype and trailing shape)."""
    a = np.asarray(a)
    return np.concatenate(
        [np.zeros((before, *a.shape[1:]), a.dtype), a, np.zeros((after, *a.shape[1:]), a.dtype)]
    )


def is_bookkeeping(name: str) -> bool:
    return name.startswith(_BOOKKEEPING)


def find_tag_array(names) -> str | None:
    """First of :data:`TAG_ARRAY_NAMES` in ``names``."""
    present = set(names)
    return next((n for n in TAG_ARRAY_NAMES if n in present), None)


def assemble(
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
    labels: LabelSpec = None,
    source: str = "input",
) -> Mesh:
    """Build a :class:`Mesh` from raw arrays read from a file or object.

    ``tri_tag`` / ``vert_tag`` are the integer tags of the boundary triangles and
    point-set vertices; ``face_names`` / ``point_names`` name some of these
    numbers (the rest become ``tag_<n>``); vertices without tags are dropped.
    ``labels`` is applied last.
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
    for what, conn in (("tetrahedra", tets), ("triangles", tri), ("vertices", vert)):
        if conn.size and (conn.min() < 0 or conn.max() >= n):
            bad = int(np.flatnonzero(((conn < 0) | (conn >= n)).reshape(len(conn), -1).any(axis=1))[0])
            raise MeshFormatError(
                f"{source}: {what} reference nodes outside 0..{n - 1}; e.g. {what[:-1]} {bad}: "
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

    mesh = Mesh(
        points=points,
        tets=tets,
        faces=tri,
        face_tags=tri_tag,
        tags=tags,
        point_sets=point_sets,
        point_data=_checked(point_data, n, "point", source),
        cell_data=_checked(cell_data, len(tets), "cell", source),
        face_data=_checked(face_data, len(tri), "face", source),
    )
    return apply_labels(mesh, labels)


def _checked(data: Mapping[str, np.ndarray] | None, n: int, kind: str, source: str) -> dict[str, np.ndarray]:
    out = {}
    for k, v in (data or {}).items():
        v = np.asarray(v)
        if len(v) != n:
            raise MeshFormatError(f"{source}: {kind} array {k!r} has {len(v)} rows, expected {n}")
        out[str(k)] = v
    return out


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
    """Convert to a :class:`meshio.Mesh`: tetra, triangle and vertex blocks, cell array ``tag``."""
    import meshio

    numbers = point_set_numbers(mesh)
    vert, vert_tag = vertex_cells(mesh, numbers)
    cells = [("tetra", mesh.tets)]
    tag = [np.zeros(mesh.n_tets, np.int32)]
    if mesh.n_faces:
        cells.append(("triangle", mesh.faces))
        tag.append(mesh.face_tags)
    if len(vert):
        cells.append(("vertex", vert[:, None]))
        tag.append(vert_tag)
    sizes = [len(c[1]) for c in cells]
    cuts = np.cumsum(sizes)[:-1]
    rest = sum(sizes) - mesh.n_tets
    cell_data = {"tag": tag}
    for k, a in mesh.cell_data.items():
        cell_data[k] = np.split(pad_rows(a, 0, rest), cuts)
    for k, a in mesh.face_data.items():
        cell_data[FACE_PREFIX + k] = np.split(pad_rows(a, mesh.n_tets, len(vert)), cuts)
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


def from_meshio(m, labels: LabelSpec = None, source: str = "meshio mesh") -> Mesh:
    """Build a :class:`Mesh` from a :class:`meshio.Mesh` (see the module docstring for the rules)."""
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
    tag_name = find_tag_array(cell_data)
    tri_tag = vert_tag = None
    tet_data: dict[str, np.ndarray] = {}
    if tag_name is not None:
        arrays = cell_data[tag_name]
        tri_tag = gather("triangle", arrays)
        vert_tag = gather("vertex", arrays)
        tet_tag = gather("tetra", arrays)
        if len(np.unique(tet_tag)) > 1 and "region" not in cell_data:
            tet_data["region"] = tet_tag.astype(np.int64)
    face_data = {}
    for k, arrays in cell_data.items():
        if k == tag_name or is_bookkeeping(k):
            continue
        if k.startswith(FACE_PREFIX):
            if tri is not None:
                face_data[k[len(FACE_PREFIX):]] = gather("triangle", arrays)
        else:
            tet_data[k] = gather("tetra", arrays)
    face_names, point_names, _ = _split_names(getattr(m, "field_data", None))
    point_sets_extra = {str(k): np.asarray(v, np.int64) for k, v in (getattr(m, "point_sets", None) or {}).items()}
    if point_sets_extra:
        extra_nodes = np.concatenate(list(point_sets_extra.values()))
        fresh = max([*face_names.values(), *point_names.values(), *CANONICAL_TAGS.values(), 0]) + 1
        extra_numbers = {k: fresh + i for i, k in enumerate(point_sets_extra)}
        extra_tags = np.repeat(list(extra_numbers.values()), [len(v) for v in point_sets_extra.values()])
        vert = extra_nodes if vert is None else np.concatenate([vert, extra_nodes])
        vert_tag = extra_tags if vert_tag is None else np.concatenate([np.asarray(vert_tag), extra_tags])
        point_names = {**point_names, **extra_numbers}
    point_data = {k: np.asarray(v) for k, v in (m.point_data or {}).items() if not is_bookkeeping(k)}
    return assemble(
        m.points, tets, tri, tri_tag, vert, vert_tag, face_names, point_names,
        point_data, tet_data, face_data, labels=labels, source=source,
    )  # fmt: skip


# --------------------------------------------------------------------- pyvista
def _shape_entries(kind: str, data: Mapping[str, np.ndarray]) -> list[str]:
    return [f"{kind}:{k}=" + ",".join(map(str, np.shape(v)[1:])) for k, v in data.items() if np.ndim(v) >= 2]


def _bool_entries(kind: str, data: Mapping[str, np.ndarray]) -> list[str]:
    return [f"{kind}:{k}" for k, v in data.items() if np.asarray(v).dtype == bool]


def _flat(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a.reshape(len(a), -1) if a.ndim > 2 else a


def to_pyvista(mesh: Mesh, boundary: bool = True):
    """Convert to a :class:`pyvista.UnstructuredGrid`.

    With ``boundary`` (default) the grid holds the tets, then the tagged boundary
    triangles, then one vertex cell per point-set node, in the layout described in
    the module docstring. ``boundary=False`` gives the tets alone with point and
    per-tet cell data (for plotting or VTK filters).
    """
    import pyvista as pv

    numbers = point_set_numbers(mesh)
    vert, vert_tag = vertex_cells(mesh, numbers) if boundary else (np.zeros(0, np.int64), np.zeros(0, np.int32))
    faces = mesh.faces if boundary else np.zeros((0, 3), np.int64)
    m, k, v = mesh.n_tets, len(faces), len(vert)
    cells = np.concatenate(
        [
            np.column_stack([np.full(m, 4), mesh.tets]).ravel(),
            np.column_stack([np.full(k, 3), faces]).ravel(),
            np.column_stack([np.full(v, 1), vert]).ravel(),
        ]
    )
    types = np.repeat(np.array([pv.CellType.TETRA, pv.CellType.TRIANGLE, pv.CellType.VERTEX], np.uint8), [m, k, v])
    grid = pv.UnstructuredGrid(cells, types, mesh.points.copy())
    for key, a in mesh.point_data.items():
        grid.point_data[key] = _flat(a)
    if boundary:
        grid.cell_data["tag"] = np.concatenate([np.zeros(m, np.int32), mesh.face_tags[:k], vert_tag])
    for key, a in mesh.cell_data.items():
        grid.cell_data[key] = _flat(pad_rows(a, 0, k + v))
    if boundary:
        for key, a in mesh.face_data.items():
            grid.cell_data[FACE_PREFIX + key] = _flat(pad_rows(a, m, v))
        if mesh.tags:
            grid.field_data["otrbm_tag_names"] = np.array([f"{n}={t}" for n, t in mesh.tags.items()])
        if numbers:
            grid.field_data["otrbm_point_set_names"] = np.array([f"{n}={t}" for n, t in numbers.items()])
    shapes = _shape_entries("point", mesh.point_data) + _shape_entries("cell", mesh.cell_data)
    if boundary:
        shapes += _shape_entries("face", mesh.face_data)
    if shapes:
        grid.field_data["otrbm_array_shapes"] = np.array(shapes)
    bools = _bool_entries("point", mesh.point_data) + _bool_entries("cell", mesh.cell_data)
    if boundary:
        bools += _bool_entries("face", mesh.face_data)
    if bools:
        grid.field_data["otrbm_bool_arrays"] = np.array(bools)
    return grid


def name_table(field_data, key: str) -> dict[str, int]:
    if key not in field_data.keys():
        return {}
    out = {}
    for entry in np.asarray(field_data[key]).reshape(-1).tolist():
        name, _, num = str(entry).rpartition("=")
        try:
            out[name] = int(num)
        except ValueError:
            raise MeshFormatError(f"field data {key} entry {entry!r} is not NAME=NUMBER") from None
    return out


def _array_table(field_data) -> dict[tuple[str, str], tuple[tuple[int, ...] | None, bool]]:
    """``(kind, name) -> (trailing shape or None, is_bool)`` from the otrbm field data entries."""
    out: dict[tuple[str, str], tuple[tuple[int, ...] | None, bool]] = {}
    keys = field_data.keys()
    if "otrbm_array_shapes" in keys:
        for entry in np.asarray(field_data["otrbm_array_shapes"]).reshape(-1).tolist():
            head, _, dims = str(entry).rpartition("=")
            kind, _, name = head.partition(":")
            out[(kind, name)] = (tuple(int(d) for d in dims.split(",") if d), False)
    if "otrbm_bool_arrays" in keys:
        for entry in np.asarray(field_data["otrbm_bool_arrays"]).reshape(-1).tolist():
            kind, _, name = str(entry).partition(":")
            out[(kind, name)] = (out.get((kind, name), (None, True))[0], True)
    return out


def _restored(a, info: tuple[tuple[int, ...] | None, bool] | None) -> np.ndarray:
    """Copy of a VTK array with the shape and dtype recorded by :func:`to_pyvista`."""
    a = np.asarray(a).copy()
    if info is None:
        return a
    shape, is_bool = info
    if shape is not None:
        a = a.reshape(len(a), *shape)
    return a.astype(bool) if is_bool else a


def cells_of_type(grid, cell_type: int, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """``(cell indices, connectivity (k, n_nodes))`` of the cells of one VTK type (vectorised)."""
    types = np.asarray(grid.celltypes)
    idx = np.flatnonzero(types == cell_type)
    offsets = np.asarray(grid.cell_offsets if hasattr(type(grid), "cell_offsets") else grid.offset)
    conn = np.asarray(grid.cell_connectivity)
    return idx, conn[offsets[idx][:, None] + np.arange(n_nodes)].astype(np.int64)


def unstructured(obj, source: str):
    """Wrap a VTK/pyvista data set as a :class:`pyvista.UnstructuredGrid`."""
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
    import pyvista as pv

    present = set(np.unique(np.asarray(grid.celltypes)).tolist())
    bad = sorted(present - allowed - set(ignored))
    if bad:
        names = [pv.CellType(t).name for t in bad]
        raise MeshFormatError(f"{source}: unsupported VTK cell type(s) {names}. Fix: {fix}")


def from_pyvista(grid, labels: LabelSpec = None, source: str = "pyvista grid") -> Mesh:
    """Build a :class:`Mesh` from a pyvista/VTK data set (see the module docstring for the rules)."""
    grid = unstructured(grid, source)
    check_cell_types(
        grid, {10, 5, 1}, source,
        "otrbm needs linear tetrahedra (plus optional boundary triangles and vertices); "
        "convert to linear tets first (e.g. gmsh -3 -order 1 or TetGen)",
    )  # fmt: skip
    tet_idx, tets = cells_of_type(grid, 10, 4)
    tri_idx, tri = cells_of_type(grid, 5, 3)
    vert_idx, vert = cells_of_type(grid, 1, 1)
    fd = grid.field_data
    arrays = _array_table(fd)
    tag_name = find_tag_array(grid.cell_data.keys())
    tri_tag = vert_tag = None
    cell_data: dict[str, np.ndarray] = {}
    if tag_name is not None:
        tag = np.asarray(grid.cell_data[tag_name])
        tag = tag[:, 0] if tag.ndim > 1 else tag
        tri_tag, vert_tag = tag[tri_idx], tag[vert_idx]
        if len(np.unique(tag[tet_idx])) > 1 and "region" not in grid.cell_data.keys():
            cell_data["region"] = tag[tet_idx].astype(np.int64)
    face_data: dict[str, np.ndarray] = {}
    for k in grid.cell_data.keys():
        if k == tag_name or is_bookkeeping(k):
            continue
        a = np.asarray(grid.cell_data[k])
        if k.startswith(FACE_PREFIX):
            name = k[len(FACE_PREFIX):]
            face_data[name] = _restored(a[tri_idx], arrays.get(("face", name)))
        else:
            cell_data[k] = _restored(a[tet_idx], arrays.get(("cell", k)))
    point_data = {
        k: _restored(grid.point_data[k], arrays.get(("point", k)))
        for k in grid.point_data.keys()
        if not is_bookkeeping(k)
    }
    return assemble(
        np.asarray(grid.points), tets, tri, tri_tag, vert[:, 0], vert_tag,
        name_table(fd, "otrbm_tag_names"), name_table(fd, "otrbm_point_set_names"),
        point_data, cell_data, face_data, labels=labels, source=source,
    )  # fmt: skip


__all__ = [
    "FACE_PREFIX",
    "TAG_ARRAY_NAMES",
    "apply_labels",
    "from_meshio",
    "from_pyvista",
    "point_set_numbers",
    "scale_points",
    "to_meshio",
    "to_pyvista",
    "unit_factor",
]
