"""The ``.vtu`` layout every reader takes (binary XML, base64 inline, uncompressed), encoded and decoded with numpy.

The bytes are VTK's own layout for that mode (``vtkXMLUnstructuredGridWriter`` with ``SetDataModeToBinary``,
no compressor, ``UInt64`` headers): each ``DataArray`` holds one base64 stream of an 8-byte byte count and
the array's raw bytes, in native byte order. VTK, ParaView, pyvista and meshio read it as they read VTK's
file. What VTK adds and no reader needs is left out: the ``RangeMin``/``RangeMax`` attributes and the
``L2_NORM_RANGE`` information keys (readers compute ranges when they need them). The connectivity and
offsets are written as ``Int32`` below 2³¹ entries (VTK writes its 64-bit ids; every reader converts):
a quarter less to encode and decode.

Why not VTK's writer and reader: their base64 coding is the slow part of a write and a read. On the fibre files
of the 81 k / 248 k-node hearts (43.7 / 139.3 MB; ``benchmarks/results/vtu.md``) encoding in memory took
0.40 / 1.53 s through VTK and 0.10 / 0.38 s here (``binascii`` on views of the arrays, no copy of the data),
reading 0.66 / 1.37 s through VTK and 0.23 / 0.67 s here.

Both work on :class:`~otrbm.mesh.vtk_grid.GridArrays` (plain arrays) and import no VTK: a command that reads
and writes this layout does not load VTK at all. :func:`encode_arrays` returns ``None`` for arrays it does not
write (polyhedra, string or other non-numeric arrays), :func:`decode_unstructured` for a file in any other
layout: the caller then lets VTK encode or read it. :func:`encode_unstructured` encodes a VTK grid.
"""

from __future__ import annotations

import binascii
import re
import sys
from xml.sax.saxutils import quoteattr, unescape

import numpy as np

from ..mesh.vtk_grid import GridArrays, GridView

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


def arrays_of(grid) -> GridArrays | None:
    """The arrays of a ``vtkUnstructuredGrid`` (views of VTK's memory, :class:`~otrbm.mesh.vtk_grid.GridView`),
    with its active attributes; ``None`` for a bit array (string arrays are kept: :func:`encode_arrays` then
    declines). Component names are not kept."""
    view = GridView.of(grid)
    if view is None:
        return None
    active = {}
    for kind, data in (("point", grid.GetPointData()), ("cell", grid.GetCellData())):
        chosen = {a: getattr(data, f"Get{a}")() for a in _ATTRIBUTES}
        active[kind] = {a: arr.GetName() for a, arr in chosen.items() if arr is not None and arr.GetName()}
    return GridArrays(view.points, view.cell_connectivity, view.offset, view.celltypes, view.point_data,
                      view.cell_data, view.field_data, active)


def _encodable(g: GridArrays) -> bool:
    named = [*g.point_data.values(), *g.cell_data.values(), *g.field_data.values(), g.points, g.cell_connectivity]
    return (all(np.asarray(a).dtype in VTU_TYPES and 1 <= np.ndim(a) <= 2 for a in named)
            and not (np.asarray(g.celltypes) == _POLYHEDRON).any())


def encode_arrays(g: GridArrays) -> list[bytes] | None:  # long: the file's sections in order
    """The ``.vtu`` file of a grid (see the module docstring) as pieces to write one after the other (joining
    them would copy the file once more), or ``None`` for arrays it does not write (then VTK encodes the grid)."""
    if not _encodable(g):
        return None
    points, connectivity, types = np.asarray(g.points), np.asarray(g.cell_connectivity), np.asarray(g.celltypes)
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
    parts = [b'<?xml version="1.0"?>\n',
             f'<VTKFile type="UnstructuredGrid" version="1.0" byte_order="{order}" header_type="UInt64">\n'
             .encode(), b"  <UnstructuredGrid>\n"]
    if g.field_data:
        parts.append(b"    <FieldData>\n")
        for name, values in g.field_data.items():
            parts += _array(name, np.asarray(values), " " * 6, tuples=True)
        parts.append(b"    </FieldData>\n")
    parts.append(f'    <Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(types)}">\n'.encode())
    for tag, kind, arrays in (("PointData", "point", g.point_data), ("CellData", "cell", g.cell_data)):
        active = "".join(f" {a}={quoteattr(name)}" for a, name in g.active.get(kind, {}).items())
        parts.append(f"      <{tag}{active}>\n".encode())
        for name, values in arrays.items():
            parts += _array(name, np.asarray(values), " " * 8)
        parts.append(f"      </{tag}>\n".encode())
    parts.append(b"      <Points>\n")
    parts += _array("Points", points.reshape(len(points), -1), " " * 8)
    parts.append(b"      </Points>\n      <Cells>\n")
    index = np.int32 if len(connectivity) < 2**31 and len(points) < 2**31 else np.int64
    ends = np.asarray(g.offset)[1:]  # the leading 0 is not in the file
    for name, values in (("connectivity", connectivity.astype(index, copy=False)),
                         ("offsets", ends.astype(index, copy=False)), ("types", types.astype(np.uint8, copy=False))):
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
#: a byte no base64 stream holds (whitespace aside)
_NOT_BASE64 = re.compile(rb"[^A-Za-z0-9+/=\s]")
_DATA_ARRAY = re.compile(rb"<DataArray\b([^>]*)>")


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
    try:
        raw = binascii.a2b_base64(memoryview(data)[start : end if text_end < 0 else text_end])
    except binascii.Error:  # a damaged stream: VTK's reader says what (foreign bytes: refuse_foreign_bytes, before it)
        return None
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


def foreign_bytes(data: bytes) -> str | None:
    """Where the base64 text of an inline binary ``DataArray`` of a VTK XML file holds a byte that base64 does not
    have (a block overwritten by a disk or transfer error), said in words; ``None`` where none does.

    VTK's reader decodes such bytes into numbers without a word (200 bytes of ``!`` in the ``alpha`` array of a
    4.9 k-node fibre file: 1332 wrong values); :func:`decode_unstructured` refuses the array (its data falls short
    of its byte count) and leaves it to VTK's reader, so readers check with this first."""
    for m in _DATA_ARRAY.finditer(data):
        attrs = _attributes(m.group(1))
        if attrs.get("format") != "binary" or "offset" in attrs or m.group(1).rstrip().endswith(b"/"):
            continue
        start = m.end()
        stop = data.find(b"<", start)
        if (bad := _NOT_BASE64.search(data, start, len(data) if stop < 0 else stop)) is not None:
            return (f"the {attrs.get('Name', '')!r} array holds a byte that is not base64 "
                    f"({bytes(data[bad.start():bad.start() + 1])!r} at byte {bad.start()} of the file)")
    return None


def decode_unstructured(data: bytes) -> GridArrays | None:  # long: one pass over the file's elements
    """The grid's arrays from the bytes of a ``.vtu`` file in the layout :func:`encode_arrays` writes (any
    writer's: uncompressed, inline binary, one piece, native byte order), or ``None`` for any other file
    (compressed, appended, ASCII, polyhedra, truncated...), which VTK's reader then reads. No VTK import.

    Every array's byte count is checked against its data, and the point and cell counts and every point and cell
    array's length against the piece's.
    ``read_mesh`` is 2–3x faster this way than through VTK's reader (see the module docstring)."""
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
            or (len(ends) and (ends[-1] != len(conn) or ends[0] < 0 or (np.diff(ends) < 0).any()))
            or (types == _POLYHEDRON).any()):
        return None
    if any(len(a) != n for key, n in (("PointData", len(xyz)), ("CellData", len(types)))
           for a in sections[key].values()):
        return None  # an array short of its points or cells: VTK's reader reports it
    return GridArrays(xyz, conn.astype(np.int64, copy=False), np.concatenate([[0], ends]),
                      types.astype(np.uint8, copy=False), sections["PointData"], sections["CellData"],
                      sections["FieldData"], {"point": active["PointData"], "cell": active["CellData"]})
