"""VTK XML ``.vtu`` and legacy ``.vtk`` files, through VTK (pyvista).

A mesh is one UnstructuredGrid in the layout of :mod:`otrbm.io.interop`: tetra
cells, then the boundary triangles, then one vertex cell per point-set node;
cell array ``tag``; tag names in the field data. Files are written binary
(``.vtu`` zlib-compressed, atomically) and read back losslessly: points bit-exact,
connectivity, tags, names, point sets and every data array with its dtype and shape.

Boundary tags may also come from separate surface files (``.vtp``, ``.vtk``,
``.stl``, ``.vtu`` triangles): ``read_vtk("heart.vtu", surface="tags.vtp")``.
Their triangles are matched to tet faces: by node index when the surface has
the volume's points, else by the nearest volume boundary node (within 1e-5 of
the bounding-box diagonal). A surface without a tag array gives one tag named
after the file (``lv_endo.stl`` -> ``lv_endo``).

VTK's messages are captured, not printed: an unreadable file is a
:class:`~otrbm.errors.MeshFormatError` quoting VTK's first error. Limitation: the
legacy binary reader does not notice a file cut short inside its last data array
(it reads short data silently); prefer ``.vtu``, whose reader does.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from ..mesh.core import Mesh
from ..mesh.tags import CANONICAL_TAGS
from ..mesh.topology import boundary_faces, find_faces
from .atomic import atomic_path
from .interop import (
    FACE_PREFIX,
    LabelSpec,
    apply_labels,
    cells_of_type,
    check_cell_types,
    find_tag_array,
    from_pyvista,
    is_bookkeeping,
    name_table,
    scale_points,
    to_pyvista,
    unstructured,
)

PathLike = str | os.PathLike

#: surface file extensions accepted by ``surface=``
SURFACE_SUFFIXES = (".vtp", ".vtk", ".stl", ".vtu")

#: surface-to-volume node matching tolerance, relative to the bounding-box diagonal
MATCH_TOLERANCE = 1e-5


@contextmanager
def _captured_vtk_messages():
    """Capture VTK's error/warning text (instead of printing it); yields a callable returning it."""
    from vtkmodules.vtkCommonCore import vtkLogger, vtkOutputWindow, vtkStringOutputWindow

    previous = vtkOutputWindow.GetInstance()
    window = vtkStringOutputWindow()
    vtkOutputWindow.SetInstance(window)
    verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        yield window.GetOutput
    finally:
        vtkOutputWindow.SetInstance(previous)
        vtkLogger.SetStderrVerbosity(verbosity)


def _first_error(text: str) -> str | None:
    """The first VTK error message in captured output, without its source-location header."""
    if "ERROR" not in text:
        return None
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("ERROR: In", "Warning: In", "Generic Warning")):
            return line.split("): ", 1)[-1]
    return "VTK reported an error"


def read_dataset(path: PathLike, expected: str = "VTK mesh"):
    """Read a VTK file (``.vtu .vtp .vtk .stl``) as a pyvista object; a parse error is a :class:`MeshFormatError`."""
    import pyvista as pv
    from vtkmodules.vtkIOGeometry import vtkSTLReader
    from vtkmodules.vtkIOLegacy import vtkDataSetReader
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLUnstructuredGridReader

    path = Path(path)
    if not path.is_file():
        raise MeshFormatError(f"{path}: file not found. Fix: check the path")
    suffix = path.suffix.lower()
    readers = {
        ".vtu": vtkXMLUnstructuredGridReader,
        ".vtp": vtkXMLPolyDataReader,
        ".vtk": vtkDataSetReader,
        ".stl": vtkSTLReader,
    }
    if suffix not in readers:
        raise MeshFormatError(f"{path}: unsupported VTK extension {suffix!r}; expected one of {sorted(readers)}")
    reader = readers[suffix]()
    reader.SetFileName(str(path))
    if suffix == ".vtk":
        for option in ("Scalars", "Vectors", "Tensors", "Fields", "Normals", "TCoords", "ColorScalars"):
            getattr(reader, f"ReadAll{option}On")()
    with _captured_vtk_messages() as output:
        reader.Update()
        out = reader.GetOutputDataObject(0)
        error = _first_error(output())
    if error or out is None or out.GetNumberOfPoints() == 0:
        detail = error or "no points in the file"
        raise MeshFormatError(
            f"{path}: not a readable {expected} ({suffix} file): {detail}. "
            "Fix: check that the file is complete and really is in this format; "
            "supported mesh formats: .vtu .vtk .msh openCARP .pts/.elem"
        )
    return pv.wrap(out)


def read_vtk(
    path: PathLike,
    labels: LabelSpec = None,
    surface: PathLike | Sequence[PathLike] | None = None,
    units: str | None = None,
) -> Mesh:
    """Read a ``.vtu`` / ``.vtk`` tetrahedral mesh (coordinates in ``units``, default mm).

    ``surface``: one or more surface files whose tagged triangles are added to the
    boundary faces (see the module docstring). ``labels`` is applied last.
    """
    mesh = from_pyvista(read_dataset(path), source=str(path))
    mesh.points = scale_points(mesh.points, units)
    add_surfaces(mesh, surface, units)
    return apply_labels(mesh, labels)


def write_vtk(mesh: Mesh, path: PathLike, binary: bool = True) -> None:
    """Write ``mesh`` to ``.vtu`` (zlib-compressed XML) or legacy ``.vtk``, atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".vtu", ".vtk"):
        raise MeshFormatError(f"{path}: write_vtk writes .vtu or .vtk, not {path.suffix!r}")
    grid = to_pyvista(mesh)
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".vtu":
            grid.save(tmp, binary=binary, compression="zlib")
        else:
            grid.save(tmp, binary=binary)


# -------------------------------------------------------------- surface files
def read_surface(path: PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, dict[str, int], dict]:
    """Triangles of a surface file: ``(points, triangles, tags or None, names, face_data)``."""
    path = Path(path)
    if path.suffix.lower() not in SURFACE_SUFFIXES:
        raise MeshFormatError(
            f"{path}: unsupported surface format {path.suffix!r}. Fix: use one of {list(SURFACE_SUFFIXES)}"
        )
    grid = unstructured(read_dataset(path, expected="surface"), str(path))
    fix = "triangulate the surface (e.g. pyvista's .triangulate())"
    check_cell_types(grid, {5, 10}, str(path), fix, ignored=frozenset({0, 1, 3, 4}))  # quads are not ignored here
    idx, tri = cells_of_type(grid, 5, 3)
    if len(tri) == 0:
        raise MeshFormatError(f"{path}: no triangles in the surface file. Fix: give a triangulated surface")
    tag_name = find_tag_array(grid.cell_data.keys())
    tags = None
    if tag_name is not None:
        tags = np.asarray(grid.cell_data[tag_name])
        tags = (tags[:, 0] if tags.ndim > 1 else tags)[idx].astype(np.int32)
    keys = [k for k in grid.cell_data.keys() if k != tag_name and not is_bookkeeping(k)]
    data = {k: np.asarray(grid.cell_data[k])[idx] for k in keys if not k.startswith(FACE_PREFIX)}
    data.update({k[len(FACE_PREFIX):]: np.asarray(grid.cell_data[k])[idx] for k in keys if k.startswith(FACE_PREFIX)})
    return np.asarray(grid.points, np.float64), tri, tags, name_table(grid.field_data, "otrbm_tag_names"), data


def match_nodes(mesh: Mesh, points: np.ndarray, source: str) -> np.ndarray:
    """Volume node index of each surface point (same numbering, else nearest boundary node)."""
    from scipy.spatial import cKDTree

    if len(points) == mesh.n_points and np.array_equal(points, mesh.points):
        return np.arange(len(points))
    bnodes = np.unique(boundary_faces(mesh.tets, mesh.n_points)[0])
    dist, near = cKDTree(mesh.points[bnodes]).query(points)
    tol = MATCH_TOLERANCE * float(np.linalg.norm(np.ptp(mesh.points, axis=0)))
    far = np.flatnonzero(dist > tol)
    if len(far):
        raise MeshFormatError(
            f"{source}: {len(far)} surface points are not on the volume boundary "
            f"(farther than {tol:.3g} mm); e.g. point {int(far[0])} at {points[far[0]].tolist()} is "
            f"{dist[far[0]]:.3g} mm away. Fix: give the surface of this volume mesh, in the same units"
        )
    return bnodes[near]


def add_surfaces(mesh: Mesh, surface: PathLike | Sequence[PathLike] | None, units: str | None = None) -> Mesh:
    """Add the tagged triangles of one or more surface files to ``mesh`` (in place)."""
    if surface is not None:
        for p in [surface] if isinstance(surface, (str, os.PathLike)) else surface:
            add_surface(mesh, p, units)
    return mesh


def add_surface(mesh: Mesh, path: PathLike, units: str | None = None) -> Mesh:
    """Add the tagged triangles of a surface file (coordinates in ``units``, default mm) to ``mesh`` in place.

    File tag numbers are kept when free, else renumbered; names come from the
    file's ``otrbm_tag_names``, else ``tag_<n>``, else (no tag array) the file stem.
    """
    path = Path(path)
    pts, tri, tags, names, data = read_surface(path)
    pts = scale_points(pts, units)
    faces = match_nodes(mesh, pts, str(path))[tri]
    owner = find_faces(mesh.tets, faces, mesh.n_points)
    bad = np.flatnonzero(owner < 0)
    if len(bad):
        raise MeshFormatError(
            f"{path}: {len(bad)} surface triangles are not faces of the tetrahedra; e.g. triangle "
            f"{int(bad[0])} with nodes at {mesh.points[faces[bad[0]]].round(6).tolist()}. "
            "Fix: extract the surface from this volume mesh (same nodes)"
        )
    if tags is None:
        stem = path.name.split(".")[0]
        number = mesh.tags.get(stem, CANONICAL_TAGS.get(stem))
        tags = np.full(len(faces), -1 if number is None else number, np.int32)
        names = {stem: int(tags[0])}
    name_of = {v: k for k, v in names.items()}
    used = set(mesh.tags.values())
    fresh = max([*used, *CANONICAL_TAGS.values(), 0]) + 1
    new_tags = np.empty_like(tags)
    for num in np.unique(tags).tolist():
        name = name_of.get(num, f"tag_{num}")
        if name in mesh.tags:
            target = mesh.tags[name]
        elif num >= 0 and num not in used:
            target = num
        else:
            target, fresh = fresh, fresh + 1
        mesh.tags[name] = target
        used.add(target)
        new_tags[tags == num] = target
    for key in list(mesh.face_data):
        arr = mesh.face_data[key]
        extra = data.get(key)
        if extra is None or extra.shape[1:] != arr.shape[1:]:
            extra = np.zeros((len(faces), *arr.shape[1:]), arr.dtype)
        mesh.face_data[key] = np.concatenate([arr, extra.astype(arr.dtype)])
    if mesh.n_faces == 0:
        mesh.face_data = {k: v for k, v in data.items()}
    mesh.faces = np.concatenate([mesh.faces, faces])
    mesh.face_tags = np.concatenate([mesh.face_tags, new_tags])
    return mesh
