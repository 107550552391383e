"""VTK unstructured grids to and from numpy, without pyvista (whose import costs 0.12–0.19 s per command).

:class:`GridView` exposes a plain ``vtkUnstructuredGrid`` (as VTK's readers return it) with the pyvista
attributes :func:`otrbm.mesh.interop.pyvista_parts` reads; :class:`GridArrays` holds the same attributes as
plain arrays (what otrbm's own ``.vtu`` coding reads and writes, without importing VTK); :func:`vtk_grid`
builds a grid from arrays for VTK's writers. The view and the built grid share memory with VTK
(``vtkmodules.util.numpy_support``), as pyvista does.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

#: VTK cell type numbers (``vtkCellType.h``)
VTK_VERTEX, VTK_TRIANGLE, VTK_TETRA = 1, 5, 10


def is_plain_grid(obj) -> bool:
    """Whether ``obj`` is a VTK unstructured grid that is not a pyvista object."""
    return type(obj).__module__.startswith("vtkmodules") and hasattr(obj, "IsA") and bool(
        obj.IsA("vtkUnstructuredGrid"))


def _arrays(data) -> dict[str, np.ndarray] | None:
    """The arrays of a ``vtkDataSetAttributes`` / ``vtkFieldData`` by name; None for an array numpy cannot view."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    out = {}
    for i in range(data.GetNumberOfArrays()):
        arr = data.GetAbstractArray(i)
        if arr is None or arr.GetName() is None:
            return None
        if arr.IsA("vtkStringArray"):
            out[arr.GetName()] = np.array([arr.GetValue(k) for k in range(arr.GetNumberOfValues())])
        elif arr.IsA("vtkDataArray") and not arr.IsA("vtkBitArray"):
            out[arr.GetName()] = vtk_to_numpy(arr)
        else:
            return None
    return out


def _cell_types(grid):
    """The grid's cell type array: ``GetCellTypes()`` from VTK 9.6 (``GetCellTypesArray`` is deprecated there),
    ``GetCellTypesArray()`` before (where ``GetCellTypes`` fills a ``vtkCellTypes`` instead)."""
    from vtkmodules.vtkCommonCore import vtkVersion

    if (vtkVersion.GetVTKMajorVersion(), vtkVersion.GetVTKMinorVersion()) >= (9, 6):
        return grid.GetCellTypes()
    return grid.GetCellTypesArray()


class GridView:
    """A ``vtkUnstructuredGrid`` seen through pyvista's names: ``points``, ``celltypes``,
    ``cell_connectivity``, ``offset``, ``n_cells``, ``point_data``, ``cell_data``, ``field_data``
    (dicts of numpy arrays viewing VTK's memory)."""

    def __init__(self, grid, point_data: dict, cell_data: dict, field_data: dict) -> None:
        from vtkmodules.util.numpy_support import vtk_to_numpy

        self._grid = grid  # keeps the viewed memory alive
        self.n_cells = grid.GetNumberOfCells()
        pts = grid.GetPoints()
        self.points = vtk_to_numpy(pts.GetData()).reshape(-1, 3) if pts is not None else np.zeros((0, 3))
        cells = grid.GetCells()
        self.celltypes = vtk_to_numpy(_cell_types(grid)) if self.n_cells else np.zeros(0, np.uint8)
        self.cell_connectivity = vtk_to_numpy(cells.GetConnectivityArray()) if self.n_cells else np.zeros(0, int)
        self.offset = vtk_to_numpy(cells.GetOffsetsArray()) if self.n_cells else np.zeros(1, int)
        self.point_data, self.cell_data, self.field_data = point_data, cell_data, field_data

    @classmethod
    def of(cls, grid) -> GridView | None:
        """The view of ``grid``, or None where an array is of a kind numpy cannot view (bit arrays)."""
        parts = [_arrays(d) for d in (grid.GetPointData(), grid.GetCellData(), grid.GetFieldData())]
        return None if any(p is None for p in parts) else cls(grid, *parts)


@dataclass
class GridArrays:
    """An unstructured grid as plain numpy arrays under pyvista's names (what
    :func:`otrbm.mesh.interop.pyvista_parts` reads and the ``.vtu`` encoder writes; no VTK object).

    ``offset`` (n_cells + 1) starts at 0; arrays are numeric, at most two-dimensional; ``active``: the
    active attributes of the point and cell data, e.g. ``{"point": {"Scalars": "fiber"}, "cell": {}}``.
    """

    points: np.ndarray
    cell_connectivity: np.ndarray
    offset: np.ndarray
    celltypes: np.ndarray
    point_data: dict[str, np.ndarray]
    cell_data: dict[str, np.ndarray]
    field_data: dict[str, np.ndarray]
    active: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_cells(self) -> int:
        return len(self.celltypes)

    def to_vtk(self):
        """The ``vtkUnstructuredGrid`` of these arrays (:func:`vtk_grid`)."""
        return vtk_grid(self.points, self.cell_connectivity, self.offset, self.celltypes, self.point_data,
                        self.cell_data, self.field_data, self.active)


def vtk_grid(points: np.ndarray, connectivity: np.ndarray, offsets: np.ndarray, types: np.ndarray,
             point_data: Mapping[str, np.ndarray], cell_data: Mapping[str, np.ndarray],
             field_data: Mapping[str, np.ndarray], active: Mapping[str, Mapping[str, str]] | None = None):
    """A ``vtkUnstructuredGrid`` of ``points`` (N, 3) and the cells ``connectivity[offsets[i]:offsets[i+1]]``
    of VTK types ``types``, with the given arrays (numeric, at most two dimensions) and the active attributes
    ``active`` (as in :class:`GridArrays`; none by default)."""
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkUnstructuredGrid

    grid = vtkUnstructuredGrid()
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, dtype=np.float64)))
    grid.SetPoints(pts)
    cells = vtkCellArray()
    cells.SetData(numpy_to_vtk(np.ascontiguousarray(offsets, dtype=np.int64)),
                  numpy_to_vtk(np.ascontiguousarray(connectivity, dtype=np.int64)))
    grid.SetCells(numpy_to_vtk(np.ascontiguousarray(types, dtype=np.uint8)), cells)
    for kind, data, arrays in (("point", grid.GetPointData(), point_data), ("cell", grid.GetCellData(), cell_data),
                               ("field", grid.GetFieldData(), field_data)):
        for name, a in arrays.items():
            arr = numpy_to_vtk(np.ascontiguousarray(a))
            arr.SetName(name)
            data.AddArray(arr)
        for attribute, name in (active or {}).get(kind, {}).items():
            getattr(data, f"SetActive{attribute}")(name)
    return grid


__all__ = ["VTK_TETRA", "VTK_TRIANGLE", "VTK_VERTEX", "GridArrays", "GridView", "is_plain_grid", "vtk_grid"]
