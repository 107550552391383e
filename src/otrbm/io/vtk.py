"""VTK XML ``.vtu`` and legacy ``.vtk`` mesh files, through VTK (pyvista).

A mesh is one UnstructuredGrid in the layout of ``docs/formats.md`` (:mod:`otrbm.mesh.interop`):
tets, then the boundary triangles, then one vertex cell per point-set node; cell arrays
``cell_kind`` and ``tag``; numeric field data. Files are written binary (``.vtu``: base64
inline, uncompressed by default, see :data:`COMPRESSIONS`) and read back losslessly: points
bit-exact, connectivity, tags, names, point sets and every data array with its dtype and shape.
Boundary tags may also come from separate surface files (``surface=``, :mod:`otrbm.io.surface_tags`).

Writing: the file is encoded in memory (:func:`encode_vtk`: numpy for the default layout,
:mod:`otrbm.io.vtu_binary`, else VTK, whose own file writer aborts the process when the disk
fills up); Python checks the free space, writes a temporary file, reads its header back
(:func:`verify_vtk`) and renames it (:mod:`otrbm.io.atomic`). Legacy files are
written as file version 4.2 with their size in the title line (:mod:`otrbm.io.legacy_vtk`).
Reading: :mod:`otrbm.io.vtk_read` (the default layout decoded with numpy; other files by VTK, its
messages captured; truncated files refused).
Limitations: see ``docs/formats.md``.

The names of those modules are re-exported here (where earlier versions defined them).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

from ..errors import MeshFormatError
from ..mesh.assemble import LabelSpec, apply_labels
from ..mesh.core import Mesh, from_pyvista
from ..mesh.interop import check_reserved, grid_arrays
from ..mesh.vtk_grid import GridArrays
from .atomic import atomic_path, check_space, incomplete_write, write_data
from .legacy_vtk import (  # noqa: F401 - re-exported
    LEGACY_TYPE_SIZES,
    LegacyInfo,
    legacy_title,
    scan_file,
    scan_legacy_vtk,
)
from .surface_tags import (  # noqa: F401 - re-exported
    MATCH_TOLERANCE,
    SURFACE_SUFFIXES,
    add_surface,
    add_surfaces,
    match_nodes,
    read_surface,
)
from .units import scale_points
from .vtk_read import (  # noqa: F401 - re-exported
    captured_vtk_messages,
    check_complete,
    decoded_arrays,
    first_error,
    read_dataset,
)
from .vtu_binary import arrays_of, encode_arrays

PathLike = str | os.PathLike

#: ``.vtu`` encodings (binary XML). ``"none"`` (the default): base64 inline, uncompressed (encoded and
#: decoded with numpy, :mod:`otrbm.io.vtu_binary`); ``"zlib"``: base64 inline, zlib level 1; ``"lz4"``: raw
#: appended data, LZ4-compressed. ParaView, pyvista and VTK read all three; meshio reads ``"none"`` and
#: ``"zlib"`` but not LZ4 (and it misreads the field data, where the tag names live, of raw appended files
#: without compression: offsets collide in its appended-data rewrite, so that layout is not offered).
#: Measured on the 81 k-node heart with its fibres (``benchmarks/results/vtu.md``, 2 cores), write / read /
#: size: none 0.15 s / 0.23 s / 43.7 MB (the same file through VTK: 0.45 s / 0.66 s); zlib 0.81 s / 0.52 s /
#: 27.6 MB; lz4 0.17 s / 0.08 s / 25.8 MB. The default is the fastest layout every tool reads;
#: ``OTRBM_VTU_COMPRESSION=lz4`` reads 2.9x faster where meshio is not needed, ``zlib`` makes smaller files.
COMPRESSIONS = ("none", "zlib", "lz4")
#: environment variable that sets the default of every ``.vtu`` write (e.g. ``zlib`` where meshio reads the files)
ENV_COMPRESSION = "OTRBM_VTU_COMPRESSION"


def vtu_compression(compression: str | None = None, source: str = "output") -> str:
    """``compression``, or the default: ``$OTRBM_VTU_COMPRESSION`` if set, else ``"none"``; checked."""
    chosen = compression or os.environ.get(ENV_COMPRESSION, "").strip().lower() or "none"
    if chosen not in COMPRESSIONS:
        where = f" (from {ENV_COMPRESSION})" if compression is None else ""
        raise MeshFormatError(f"{source}: unknown compression {chosen!r}{where}. "
                              f"Fix: use one of {', '.join(COMPRESSIONS)}")
    return chosen


def read_vtk(
    path: PathLike,
    labels: LabelSpec = None,
    surface: PathLike | Sequence[PathLike] | None = None,
    units: str | None = None,
) -> Mesh:
    """Read a ``.vtu`` / ``.vtk`` tetrahedral mesh (coordinates in ``units``, default mm).

    ``surface``: one or more surface files whose tagged triangles are added to the
    boundary faces (:mod:`otrbm.io.surface_tags`). ``labels`` is applied last.
    """
    grid = decoded_arrays(path)  # the default layout, without VTK
    if grid is None:
        grid = read_dataset(path, wrap=False, decode=False)
    mesh = from_pyvista(grid, source=str(path))
    mesh.points = scale_points(mesh.points, units)
    add_surfaces(mesh, surface, units)
    return apply_labels(mesh, labels)


def write_vtk(mesh: Mesh, path: PathLike, binary: bool = True, compression: str | None = None) -> None:
    """Write ``mesh`` to ``.vtu`` (binary XML, ``compression`` one of :data:`COMPRESSIONS`, default
    :func:`vtu_compression`) or legacy ``.vtk``, atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".vtu", ".vtk"):
        raise MeshFormatError(f"{path}: write_vtk writes .vtu or .vtk, not {path.suffix!r}")
    suffix = path.suffix.lower()
    check_reserved(mesh, str(path))
    arrays = grid_arrays(mesh)
    data = encode_pieces(arrays, suffix, binary=binary, source=str(path), compression=compression)
    size = sum(map(len, data))
    check_space(path, size)
    n_points, n_cells = arrays.n_points, arrays.n_cells
    del arrays

    def verify(tmp: Path) -> None:
        verify_vtk(tmp, path, n_points, n_cells, expected_size=size)

    with atomic_path(path, verify=verify) as tmp:
        write_data(tmp, data)


def encode_vtk(dataset, suffix: str, binary: bool = True, source: str = "output",
               compression: str | None = None, numpy: bool = True) -> bytes:
    """The file contents of a VTK data set (``.vtu``, ``.vtp`` or ``.vtk``), encoded in memory: the pieces of
    :func:`encode_pieces` joined."""
    return b"".join(encode_pieces(dataset, suffix, binary, source, compression, numpy))


def encode_pieces(dataset, suffix: str, binary: bool = True, source: str = "output",
                  compression: str | None = None, numpy: bool = True) -> list[bytes]:  # long: VTK's writer per format
    """The file contents of a VTK data set (or of :class:`~otrbm.mesh.vtk_grid.GridArrays`) as pieces to write
    one after the other: by numpy for an unstructured grid in the default ``.vtu`` layout
    (:func:`~otrbm.io.vtu_binary.encode_arrays`; VTK's layout, 3x faster, and no VTK import for ``GridArrays``),
    else (or with ``numpy=False``: VTK's own writer, the reference) one piece encoded by VTK.

    ``.vtu`` / ``.vtp``: binary XML (``compression``: one of :data:`COMPRESSIONS`), or ASCII XML;
    ``.vtk``: legacy (file version 4.2, which every reader reads) binary or ASCII.
    """
    suffix = suffix.lower()
    if numpy and suffix == ".vtu" and binary and vtu_compression(compression, source) == "none":
        arrays = dataset if isinstance(dataset, GridArrays) else arrays_of(dataset)
        pieces = encode_arrays(arrays) if arrays is not None else None
        if pieces is not None:
            return pieces
    if isinstance(dataset, GridArrays):
        dataset = dataset.to_vtk()
    if suffix in (".vtu", ".vtp"):
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter, vtkXMLUnstructuredGridWriter

        writer = vtkXMLUnstructuredGridWriter() if suffix == ".vtu" else vtkXMLPolyDataWriter()
        compression = vtu_compression(compression, source)
        if binary:
            writer.SetHeaderTypeToUInt64()  # block sizes past 4 GB (tens of millions of tets)
            if compression == "lz4":
                writer.SetDataModeToAppended()
                writer.EncodeAppendedDataOff()  # raw bytes, not base64
                writer.SetCompressorTypeToLZ4()
            else:
                writer.SetDataModeToBinary()
                if compression == "zlib":
                    writer.SetCompressorTypeToZLib()
                    writer.SetCompressionLevel(1)  # VTK's default 5: 3x slower, files 1 % smaller
                else:
                    writer.SetCompressorTypeToNone()
        else:
            writer.SetDataModeToAscii()
    elif suffix == ".vtk":
        from vtkmodules.vtkIOLegacy import vtkDataSetWriter

        writer = vtkDataSetWriter()
        writer.SetFileTypeToBinary() if binary else writer.SetFileTypeToASCII()
        writer.SetFileVersion(42)  # 4.2: meshio's 5.1 reader misreads 32-bit ints and lacks most types
        writer.SetHeader(legacy_title(0))
    else:
        raise MeshFormatError(f"{source}: cannot encode {suffix!r} (use .vtu, .vtp or .vtk)")
    writer.SetInputData(dataset)
    writer.SetWriteToOutputString(True)
    with captured_vtk_messages() as output:
        ok = writer.Write()
        error = first_error(output())
    if ok != 1 or error:
        raise MeshFormatError(
            f"{source}: VTK could not encode the mesh: {error or 'the writer failed'}. "
            "Fix: check the free memory; write .msh or openCARP instead"
        )
    data = writer.GetOutputString() if suffix != ".vtk" else writer.GetOutputStdString()
    del writer  # frees VTK's copy
    if isinstance(data, str):  # the wrapper returns str where the bytes are valid UTF-8 (exact round trip)
        data = data.encode("utf-8")
    if suffix == ".vtk":
        title = legacy_title(0).encode()
        if data.find(title, 0, 256) >= 0:  # record the size (same width: the size does not change)
            data = data.replace(title, legacy_title(len(data)).encode(), 1)
    return [data]


_PIECE = re.compile(rb'<Piece\b[^>]*?NumberOfPoints="(\d+)"[^>]*?NumberOfCells="(\d+)"')


def verify_vtk(tmp: PathLike, target: PathLike, n_points: int, n_cells: int, expected_size: int | None = None) -> None:
    """Read back what was written to ``tmp``: size, header counts, the end of the file. Raises :class:`WriteError`."""
    tmp = Path(tmp)
    size = tmp.stat().st_size
    problem = None
    if size == 0 or (expected_size is not None and size != expected_size):
        problem = f"{size} bytes on disk, {expected_size} expected"
    elif tmp.suffix.lower() in (".vtu", ".vtp"):
        with tmp.open("rb") as fh:
            head = fh.read(1 << 20)
            fh.seek(max(size - 64, 0))
            tail = fh.read()
        m = _PIECE.search(head)
        if not head.startswith((b"<?xml", b"<VTKFile")) or b"</VTKFile>" not in tail:
            problem = "the XML is incomplete"
        elif tmp.suffix.lower() == ".vtu" and (not m or (int(m.group(1)), int(m.group(2))) != (n_points, n_cells)):
            problem = f"the header does not declare {n_points} points and {n_cells} cells"
    else:
        try:
            info = scan_file(tmp)
        except MeshFormatError as exc:
            problem = str(exc).split("truncated: ", 1)[-1].split(". Fix:")[0]
        else:
            if not info.verified or (info.points, info.cells) != (n_points, n_cells):
                problem = f"its sections do not declare {n_points} points and {n_cells} cells"
    if problem:
        raise incomplete_write(target, problem)

