"""Reading VTK files (``.vtu .vtp .vtk .stl``) as data sets, through VTK.

A ``.vtu`` file in the default layout (uncompressed inline binary) is decoded with numpy instead
(:func:`decoded_arrays`, 2–3x faster): :func:`read_dataset` gives the same VTK grid, and
:func:`otrbm.io.read_mesh` takes the arrays without VTK.
VTK's messages are captured, not printed (:func:`captured_vtk_messages`): an unreadable
file is a :class:`~otrbm.errors.MeshFormatError` quoting VTK's first error. A legacy
``.vtk`` file is first checked against its own header (:mod:`otrbm.io.legacy_vtk`), and
after reading every array's length is checked against the point / cell counts
(:func:`check_complete`): a truncated file is refused.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from ..errors import MeshFormatError
from .legacy_vtk import LegacyInfo, scan_file

PathLike = str | os.PathLike


@contextmanager
def captured_vtk_messages():
    """Capture VTK's error/warning text (instead of printing it); yields a callable returning it.

    VTK's global warning display is switched on meanwhile (and back after): with it off (pyvista's
    headless plotting sets that, and so does :func:`otrbm.viz.scene.plotter`) VTK reports nothing, and
    a misread file would pass as a good one.
    """
    from vtkmodules.vtkCommonCore import (
        vtkLogger,
        vtkObject,
        vtkOutputWindow,
        vtkStringOutputWindow,
    )

    previous = vtkOutputWindow.GetInstance()
    window = vtkStringOutputWindow()
    vtkOutputWindow.SetInstance(window)
    verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    warnings_shown = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOn()

    def text() -> str:  # the wrapper returns bytes where the text is not valid UTF-8 (quoted binary data)
        out = window.GetOutput()
        return out.decode("utf-8", errors="replace") if isinstance(out, bytes) else out

    try:
        yield text
    finally:
        vtkOutputWindow.SetInstance(previous)
        vtkLogger.SetStderrVerbosity(verbosity)
        vtkObject.SetGlobalWarningDisplay(warnings_shown)


#: longest VTK message quoted in an error (a misparsed binary file makes VTK quote its bytes)
MAX_MESSAGE = 160


def first_error(text: str) -> str | None:
    """The first VTK error message in captured output, without its source-location header; characters that
    are not printable (bytes of a misparsed file) shown as ``?``, at most :data:`MAX_MESSAGE` of them."""
    if "ERROR" not in text:
        return None
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("ERROR: In", "Warning: In", "Generic Warning")):
            message = "".join(ch if ch.isprintable() and ch != "\ufffd" else "?" for ch in line.split("): ", 1)[-1])
            message = message.rstrip(". ")  # the caller ends the sentence
            if "Unsupported data type: vtktype" in message:  # meshio's legacy writer, e.g. vtktypeuint8
                message += " (a type name VTK's legacy reader does not know: write .vtu instead)"
            return message if len(message) <= MAX_MESSAGE else message[:MAX_MESSAGE] + "..."
    return "VTK reported an error"


def read_dataset(path: PathLike, expected: str = "VTK mesh", wrap: bool = True, decode: bool = True):
    """Read a VTK file (``.vtu .vtp .vtk .stl``) as a pyvista object (``wrap=False``: the plain VTK data set,
    no pyvista import); a parse error is a :class:`MeshFormatError`. ``decode=False``: VTK's reader even for
    the layout :func:`decoded_arrays` decodes."""
    import importlib

    path = Path(path)
    if not path.is_file():
        raise MeshFormatError(f"{path}: file not found. Fix: check the path")
    suffix = path.suffix.lower()
    readers = {  # (VTK module, reader class); only the one needed is imported (vtkIOGeometry: 20-40 ms)
        ".vtu": ("vtkIOXML", "vtkXMLUnstructuredGridReader"),
        ".vtp": ("vtkIOXML", "vtkXMLPolyDataReader"),
        ".vtk": ("vtkIOLegacy", "vtkDataSetReader"),
        ".stl": ("vtkIOGeometry", "vtkSTLReader"),
    }
    if suffix not in readers:
        raise MeshFormatError(f"{path}: unsupported VTK extension {suffix!r}; expected one of {sorted(readers)}")
    if suffix == ".vtu" and decode:
        out = _decoded(path)
        if out is not None:
            check_complete(out, path)
            return out if not wrap else _wrap(out)
    if suffix in (".vtu", ".vtp"):
        refuse_foreign_bytes(path)
    info = scan_file(path) if suffix == ".vtk" else None
    module, name = readers[suffix]
    reader = getattr(importlib.import_module(f"vtkmodules.{module}"), name)()
    reader.SetFileName(str(path))
    if suffix == ".vtk":
        for option in ("Scalars", "Vectors", "Tensors", "Fields", "Normals", "TCoords", "ColorScalars"):
            getattr(reader, f"ReadAll{option}On")()
    with captured_vtk_messages() as output:
        reader.Update()
        out = reader.GetOutputDataObject(0)
        error = first_error(output())
    if error or out is None or out.GetNumberOfPoints() == 0:
        detail = error or "no points in the file"
        raise MeshFormatError(
            f"{path}: not a readable {expected} ({suffix} file): {detail}. "
            "Fix: check that the file is complete and really is in this format; "
            "supported mesh formats: .vtu .vtk .msh openCARP .pts/.elem"
        )
    check_complete(out, path, info)
    return out if not wrap else _wrap(out)


def _wrap(out):
    import pyvista as pv

    return pv.wrap(out)


def _decoded(path: Path):
    """The grid of a ``.vtu`` file in the uncompressed inline binary layout as a VTK grid (:func:`decoded_arrays`),
    or ``None`` (VTK reads it)."""
    arrays = decoded_arrays(path)
    return None if arrays is None else arrays.to_vtk()


def decoded_arrays(path: PathLike):
    """The arrays (:class:`~otrbm.mesh.vtk_grid.GridArrays`) of a ``.vtu`` file in the uncompressed inline
    binary layout, decoded with numpy (:func:`~otrbm.io.vtu_binary.decode_unstructured`; no VTK import), or
    ``None``: another layout, no points, or not a readable file (VTK's reader then reads it, or says why not)."""
    from .vtu_binary import decode_unstructured

    path = Path(path)
    if path.suffix.lower() != ".vtu" or not path.is_file() or (data := _inline_binary_bytes(path)) is None:
        return None
    arrays = decode_unstructured(data)
    return arrays if arrays is not None and arrays.n_points > 0 else None


def _inline_binary_bytes(path: Path) -> bytes | None:
    """The bytes of a VTK XML file that may be uncompressed inline binary (its head says so:
    :func:`~otrbm.io.vtu_binary.maybe_inline_binary`), else ``None`` without reading the rest."""
    from .vtu_binary import maybe_inline_binary

    with path.open("rb") as fh:
        if not maybe_inline_binary(fh.read(4096)):
            return None
        fh.seek(0)
        return fh.read()


def refuse_foreign_bytes(path: Path) -> None:
    """Raise :class:`MeshFormatError` when an uncompressed inline binary VTK XML file (``.vtu``, ``.vtp``) holds
    bytes that are not base64 in an array (:func:`~otrbm.io.vtu_binary.foreign_bytes`), before VTK's reader
    would take them as numbers. (Compressed arrays carry zlib's checksum; appended raw data has no such test.)"""
    from .vtu_binary import foreign_bytes

    data = _inline_binary_bytes(path)
    if data is not None and (where := foreign_bytes(data)) is not None:
        raise MeshFormatError(f"{path}: the file is damaged: {where}. Fix: write or copy it again (a disk or "
                              "transfer error; VTK's reader would take such bytes as numbers)")


def check_complete(out, path: PathLike, info: LegacyInfo | None = None) -> None:
    """Refuse a data set read short: counts against the legacy header, array lengths."""
    n_points, n_cells = out.GetNumberOfPoints(), out.GetNumberOfCells()
    fix = "Fix: the file is incomplete (an interrupted write or copy); write or copy it again"
    if info is not None and info.verified and (info.points, info.cells) != (n_points, n_cells):
        raise MeshFormatError(
            f"{path}: the file is truncated or inconsistent: its header declares {info.points} points and "
            f"{info.cells} cells, VTK read {n_points} and {n_cells}. {fix}"
        )
    for data, n, kind in ((out.GetPointData(), n_points, "point"), (out.GetCellData(), n_cells, "cell")):
        for i in range(data.GetNumberOfArrays()):
            arr = data.GetAbstractArray(i)
            if arr is not None and arr.GetNumberOfTuples() != n:
                raise MeshFormatError(
                    f"{path}: the file is truncated or inconsistent: {kind} array {arr.GetName()!r} has "
                    f"{arr.GetNumberOfTuples()} values, expected {n}. {fix}"
                )


__all__ = ["captured_vtk_messages", "check_complete", "decoded_arrays", "first_error", "read_dataset"]
