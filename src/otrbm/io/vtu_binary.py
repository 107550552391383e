"""The ``.vtu`` layout every reader takes (binary XML, base64 inline, uncompressed), encoded and decoded with numpy.

The bytes are VTK's own layout for that mode (``vtkXMLUnstructuredGridWriter`` with ``SetDataModeToBinary``,
no compressor, ``UInt64`` headers): each ``DataArray`` holds one base64 stream of an 8-byte byte count and
the array's raw bytes, in native byte order. VTK, ParaView, pyvista and meshio read it as they read VTK's
file. What VTK adds and no reader needs is left out: the ``RangeMin``/``RangeMax`` attributes and the
``L2_NORM_RANGE`` information keys (readers compute ranges when they need them). The connectivity and
offsets are written as ``Int32`` below 2³¹ entries (VTK writes its 64-bit ids; every reader converts):
a quarter less to encode and decode.

Why not VTK's writer and reader: their base64 coding is the slow part of a write and a read. On the fibre files
of the 81 k / 248 k-node hearts (55.6 / 174.6 MB; ``benchmarks/results/vtu.md``) encoding in memory took
0.76 / 2.54 s through VTK and 0.20 / 0.72 s here (``binascii`` on views of the arrays, no copy of the data
before the final join); reading 0.89 / 3.34 s through VTK and 0.47 / 1.66 s here.

:func:`encode_unstructured` returns ``None`` for a grid it does not take (polyhedra, string or other
non-numeric arrays, unnamed arrays), :func:`decode_unstructured` for a file in any other layout: the caller
then lets VTK encode or read it.
"""

from __future__ import annotations

import binascii
import re
import sys
from xml.sax.saxutils import quoteattr, unescape

import numpy as np

#: numpy dtype -> VTK XML type name
VTU_TYPES = {np.dtype(t): n for t, n in [
    (np.int8, "Int8"), (np.uint8, "UInt8"), (np.int16, "Int16"), (np.uint16, "UInt16"), (np.int32, "Int32"),
    (np.uint32, "UInt32"), (np.int64, "Int64"), (np.uint64, "UInt64"), (np.float32, "Float32"),
    (np.float64, "Float64")]}
_ATTRIBUTES = ("Scalars", "Vectors", "Normals", "Tensors", "TCoords")
_POLYHEDRON = 42


def base64_block(values: np.ndarray) -> list[bytes]:
    """``values``' raw bytes after their UInt64 byte count, as one base64 stream in two pieces (no copy of the
    data: the count and the first byte make 9 bytes, a whole number of base64 groups)."""
    data = memoryview(np.ascontiguousarray(values)).cast("B")
    head = np.array([data.nbytes], dtype=np.uint64).tobytes() + bytes(data[:1])
    return [binascii.b2a_base64(head, newline=False), binascii.b2a_base64(data[1:], newline=False)]


def _array(name: str, values: np.ndarray, indent: str, tuples: bool = False) -> list[bytes]:
    attrs = f'type="{VTU_TYPES[values.dtype]}" Name={quoteattr(name)}'
    if values.ndim == 2:
        attrs += f' NumberOfComponents="{values.shape[1]}"'
    if tuples:
        attrs += f' NumberOfTuples="{len(values)}"'
    return [f'{indent}<DataArray {attrs} format="binary">\n{indent}  '.encode(), *base64_block(values),
            f"\n{indent}</DataArray>\n".encode()]


def _arrays(data) -> list[tuple[str, np.ndarray]] | None:
    """``(name, values)`` of the arrays of a ``vtkFieldData``; ``None`` if one is not a named numeric array."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkDataArray

    out = []
    for i in range(data.GetNumberOfArrays()):
        a = data.GetAbstractArray(i)
        name = a.GetName() if a is not None else None
        if not isinstance(a, vtkDataArray) or not name or a.GetNumberOfComponents() < 1:
            return None
        values = vtk_to_numpy(a)  # (n,) for one component, else (n, k)
        if values.dtype not in VTU_TYPES or a.HasAComponentName():
            return None
        out.append((name, values))
    return out


def _active(data) -> str:
    """The ``Scalars="…"``-style attributes of a point or cell data section."""
    out = ""
    for kind in _ATTRIBUTES:
        a = getattr(data, f"Get{kind}")()
        if a is not None and a.GetName():
            out += f" {kind}={quoteattr(a.GetName())}"
    return out


def encode_unstructured(grid) -> list[bytes] | None:  # long: the file's sections in order
    """The ``.vtu`` file of a ``vtkUnstructuredGrid`` (see the module docstring) as pieces to write one after the
    other (joining them would copy the file once more), or ``None`` where VTK must encode it."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    cells = grid.GetCells()
    types_array = grid.GetCellTypes() if hasattr(grid, "GetCellTypes") else grid.GetCellTypesArray()
    if cells is None or types_array is None or grid.GetPoints() is None:
        return None
    types = vtk_to_numpy(types_array)
    if (types == _POLYHEDRON).any():
        return None
    sections = [_arrays(grid.GetFieldData()), _arrays(grid.GetPointData()), _arrays(grid.GetCellData())]
    if any(s is None for s in sections):
        return None
    field, point, cell = sections
    points = vtk_to_numpy(grid.GetPoints().GetData())
    connectivity = vtk_to_numpy(cells.GetConnectivityArray())
    offsets = vtk_to_numpy(cells.GetOffsetsArray())[1:]  # VTK's leading 0 is not in the file
    if points.dtype not in VTU_TYPES or connectivity.dtype not in VTU_TYPES:
        return None
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
    parts = [b'<?xml version="1.0"?>\n',
             f'<VTKFile type="UnstructuredGrid" version="1.0" byte_order="{order}" header_type="UInt64">\n'
             .encode(), b"  <UnstructuredGrid>\n"]
    if field:
        parts.append(b"    <FieldData>\n")
        for name, values in field:
            parts += _array(name, values, " " * 6, tuples=True)
        parts.append(b"    </FieldData>\n")
    parts.append(f'    <Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(types)}">\n'.encode())
    for tag, data, arrays in (("PointData", grid.GetPointData(), point), ("CellData", grid.GetCellData(), cell)):
        parts.append(f"      <{tag}{_active(data)}>\n".encode())
        for name, values in arrays:
            parts += _array(name, values, " " * 8)
        parts.append(f"      </{tag}>\n".encode())
    parts.append(b"      <Points>\n")
    parts += _array("Points", points, " " * 8)
    parts.append(b"      </Points>\n      <Cells>\n")
    index = np.int32 if len(connectivity) < 2**31 and len(points) < 2**31 else connectivity.dtype
    for name, values in (("connectivity", connectivity.astype(index, copy=False)),
                         ("offsets", offsets.astype(index, copy=False)), ("types", types)):
        parts += _array(name, values, " " * 8)
    parts.append(b"      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n")
    return parts


# ------------------------------------------------------------------ reading
_TAG = re.compile(rb"<(/?)(FieldData|PointData|CellData|Points|Cells|Piece|DataArray|AppendedData|Verts|Lines|"
                  rb"Strips|Polys)\b([^>]*)>")
_ATTR = re.compile(rb"""([A-Za-z_][\w.-]*)\s*=\s*(?:"([^"]*)"|'([^']*)')""")
_ENTITIES = {"&quot;": '"', "&apos;": "'"}
_NUMPY_TYPES = {n: t for t, n in VTU_TYPES.items()}
_HEADERS = {"UInt32": np.dtype(np.uint32), "UInt64": np.dtype(np.uint64)}


def _attributes(text: bytes) -> dict[str, str]:
    return {m.group(1).decode(): unescape((m.group(2) if m.group(2) is not None else m.group(3)).decode(), _ENTITIES)
            for m in _ATTR.finditer(text)}


def _count(attrs: dict, key: str, default: int = -1) -> int:
    """An integer attribute; -1 where it is not one."""
    try:
        return int(attrs.get(key, default))
    except ValueError:
        return -1


def maybe_inline_binary(head: bytes) -> bool:
    """Whether a ``.vtu`` file whose first bytes are ``head`` may be in the layout :func:`decode_unstructured`
    reads (no compressor, no appended or ASCII arrays among the first): a cheap test before reading it whole."""
    return (b"<VTKFile" in head and b"compressor" not in head and b'format="appended"' not in head
            and b'format="ascii"' not in head)


def _decode_array(data: bytes, start: int, attrs: dict, header: np.dtype) -> tuple[np.ndarray, int] | None:
    """The values of the ``DataArray`` whose text starts at ``start``, and the end of the element; ``None`` if it is
    not an uncompressed inline binary array of a numeric type whose byte count matches its data."""
    end = data.find(b"</DataArray>", start)
    dtype = _NUMPY_TYPES.get(attrs.get("type", ""))
    if end < 0 or dtype is None or attrs.get("format") != "binary" or "offset" in attrs:
        return None
    text_end = data.find(b"<", start, end)  # VTK puts information keys after the data
    raw = binascii.a2b_base64(memoryview(data)[start : end if text_end < 0 else text_end])
    if len(raw) < header.itemsize:
        return None
    count = int(np.frombuffer(raw, header, 1)[0])
    if count != len(raw) - header.itemsize or count % dtype.itemsize:
        return None
    values = np.frombuffer(raw, dtype, offset=header.itemsize).copy()  # writeable, owned: VTK may keep it
    k = _count(attrs, "NumberOfComponents", 1)
    if k < 1 or len(values) % k:
        return None
    return (values.reshape(-1, k) if k > 1 else values), end + len(b"</DataArray>")


def decode_unstructured(data: bytes):  # long: one pass over the file's elements
    """A ``vtkUnstructuredGrid`` from the bytes of a ``.vtu`` file in the layout :func:`encode_unstructured`
    writes (any writer's: uncompressed, inline binary, one piece, native byte order), or ``None`` for any
    other file (compressed, appended, ASCII, polyhedra, truncated...), which VTK's reader then reads.

    Every array's byte count is checked against its data, and the point and cell counts against the piece's.
    ``read_mesh`` is 2x faster this way than through VTK's reader (see the module docstring)."""
    head = re.search(rb"<VTKFile\b([^>]*)>", data[:4096])
    tail = data[-256:].rstrip()
    if head is None or not tail.endswith(b"</VTKFile>"):
        return None
    file_attrs = _attributes(head.group(1))
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
    header = _HEADERS.get(file_attrs.get("header_type", "UInt32"))
    if (file_attrs.get("type") != "UnstructuredGrid" or file_attrs.get("byte_order", order) != order
            or "compressor" in file_attrs or header is None):
        return None
    sections: dict[str, dict[str, np.ndarray]] = {s: {} for s in ("FieldData", "PointData", "CellData", "Points",
                                                                   "Cells")}
    active: dict[str, dict[str, str]] = {"PointData": {}, "CellData": {}}
    current, pieces, counts, pos = None, 0, None, head.end()
    while (m := _TAG.search(data, pos)) is not None:
        closing, name, attrs = m.group(1) == b"/", m.group(2).decode(), _attributes(m.group(3))
        pos = m.end()
        if name in ("AppendedData", "Verts", "Lines", "Strips", "Polys"):
            return None
        if name == "Piece" and not closing:
            pieces += 1
            counts = (_count(attrs, "NumberOfPoints"), _count(attrs, "NumberOfCells"))
        elif name == "DataArray" and not closing:
            if current is None or m.group(3).rstrip().endswith(b"/"):
                return None
            got = _decode_array(data, pos, attrs, header)
            if got is None or attrs.get("Name", "") in sections[current]:
                return None
            sections[current][attrs.get("Name", "")], pos = got
        elif name in sections:
            current = None if closing else name
            if name in active and not closing:
                active[name] = {k: v for k, v in attrs.items() if k in _ATTRIBUTES}
    cells, points = sections["Cells"], sections["Points"]
    if pieces != 1 or set(cells) != {"connectivity", "offsets", "types"} or len(points) != 1:
        return None
    xyz = next(iter(points.values()))
    conn, ends, types = cells["connectivity"], cells["offsets"].astype(np.int64), cells["types"]
    if (xyz.ndim != 2 or xyz.shape[1] != 3 or counts != (len(xyz), len(types)) or len(ends) != len(types)
            or (len(ends) and ends[-1] != len(conn)) or (types == _POLYHEDRON).any()):
        return None
    return _grid(xyz, conn, np.concatenate([[0], ends]), types, sections, active)


def _grid(points, connectivity, offsets, types, sections: dict, active: dict):
    """The grid of the decoded arrays (:func:`~otrbm.mesh.vtk_grid.vtk_grid`) with the file's active attributes."""
    from ..mesh.vtk_grid import vtk_grid

    grid = vtk_grid(points, connectivity, offsets, types, {}, {}, sections["FieldData"])
    from vtkmodules.util.numpy_support import numpy_to_vtk

    for name, data in (("PointData", grid.GetPointData()), ("CellData", grid.GetCellData())):
        for key, values in sections[name].items():
            arr = numpy_to_vtk(values)
            arr.SetName(key)
            data.AddArray(arr)
        for kind, key in active[name].items():
            getattr(data, f"SetActive{kind}")(key)
    return grid
