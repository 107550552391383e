"""The numpy encoder of the uncompressed binary ``.vtu`` layout: the same data as VTK's own writer, read by VTK,
meshio and pyvista; VTK encodes what it does not take."""

from __future__ import annotations

import re

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

from otrbm.errors import MeshFormatError
from otrbm.io import read_mesh, write_mesh
from otrbm.io.surfaces import read_mesh_or_surface
from otrbm.io.vtk import encode_vtk
from otrbm.io.vtu_binary import arrays_of, base64_block, decode_unstructured, encode_arrays, foreign_bytes
from otrbm.mesh.interop import to_vtk
from otrbm.meshing.shapes import box


@pytest.fixture
def grid():
    """A grid with tets, triangles and vertices, field data and point/cell arrays of every dtype and 1–9 components."""
    m = box(2, 1.0)
    rng = np.random.default_rng(3)
    m.point_sets["lv_apex"] = np.array([2])
    for dt in ("int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32", "float64"):
        m.point_data[f"p_{dt}"] = (rng.normal(size=m.n_points) * 50).astype(dt)
    m.point_data["fiber"] = rng.normal(size=(m.n_points, 3))
    m.point_data["tensor"] = rng.normal(size=(m.n_points, 3, 3))
    m.cell_data["region"] = np.arange(m.n_tets) % 5
    return to_vtk(m)


def vtk_read(data: bytes, path):
    """The grid of a ``.vtu`` file's bytes as VTK's reader reads it."""
    path.write_bytes(data)
    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def vtk_arrays(data: bytes, path) -> dict:
    """Every array of a ``.vtu`` read by VTK: points, cells, and the named arrays of each section."""
    return arrays_by_name(vtk_read(data, path))


def arrays_by_name(g) -> dict:
    """Every array of a grid: points, cells, and the named arrays of each section, and the active scalars."""
    out = {"points": vtk_to_numpy(g.GetPoints().GetData()),
           "connectivity": vtk_to_numpy(g.GetCells().GetConnectivityArray()),
           "offsets": vtk_to_numpy(g.GetCells().GetOffsetsArray()), "types": vtk_to_numpy(g.GetCellTypes())}
    for kind, section in (("field", g.GetFieldData()), ("point", g.GetPointData()), ("cell", g.GetCellData())):
        for i in range(section.GetNumberOfArrays()):
            a = section.GetArray(i)  # None: a string array
            if a is not None:
                out[f"{kind}:{a.GetName()}"] = vtk_to_numpy(a)
    out["active"] = tuple(a.GetName() if a is not None else None
                          for a in (g.GetPointData().GetScalars(), g.GetCellData().GetScalars()))
    return out


def encoded(grid) -> bytes:
    """The file of :func:`encode_arrays` of a VTK grid (its pieces joined)."""
    return b"".join(encode_arrays(arrays_of(grid)))


def vtk_encoded(grid) -> bytes:
    """The same layout as VTK's own writer encodes it."""
    return encode_vtk(grid, ".vtu", compression="none", numpy=False)


def test_base64_block_is_one_stream_of_count_and_bytes():
    import base64

    for n in range(0, 7):
        a = np.arange(n, dtype=np.uint8) + 200
        assert b"".join(base64_block(a)) == base64.b64encode(np.uint64(n).tobytes() + a.tobytes())


def assert_same_arrays(ours: dict, theirs: dict) -> None:
    """Equal arrays, of the same dtypes but for the cells' (``Int32`` or VTK's 64-bit ids)."""
    assert ours.keys() == theirs.keys()
    for k in ours:
        if k == "active":
            assert ours[k] == theirs[k]
            continue
        assert ours[k].dtype == theirs[k].dtype or k in ("connectivity", "offsets"), k
        assert ours[k].shape == theirs[k].shape, k
        assert np.array_equal(ours[k], theirs[k]), k


def test_same_arrays_as_vtks_writer(grid, tmp_path):
    ours, theirs = encoded(grid), vtk_encoded(grid)
    assert b"RangeMin" in theirs and b"RangeMin" not in ours  # VTK's writer, and ours
    ours = vtk_arrays(ours, tmp_path / "ours.vtu")
    assert_same_arrays(ours, vtk_arrays(theirs, tmp_path / "vtk.vtu"))
    assert len(ours) > 20 and "point:p_uint64" in ours and ours["connectivity"].dtype == np.int32
    assert ours["point:fiber"].shape[1] == 3 and ours["point:tensor"].shape[1] == 9


def test_decoded_as_vtk_reads_it(grid, tmp_path):
    for data in (encoded(grid), vtk_encoded(grid)):  # ours, and VTK's (ranges, information keys)
        assert b"L2_NORM_RANGE" in data or b"RangeMin" not in data
        decoded = decode_unstructured(data)
        assert decoded is not None
        assert_same_arrays(arrays_by_name(decoded.to_vtk()), vtk_arrays(data, tmp_path / "d.vtu"))


def test_meshios_uncompressed_file_is_decoded(tmp_path):
    meshio = pytest.importorskip("meshio")
    m = box(2, 1.0)
    fiber = np.random.default_rng(2).normal(size=(m.n_points, 3))
    meshio.write(tmp_path / "m.vtu", meshio.Mesh(m.points, [("tetra", m.tets)], point_data={"fiber": fiber}),
                 compression=None)  # UInt32 headers
    data = (tmp_path / "m.vtu").read_bytes()
    assert b"UInt64" not in data[:300]
    decoded = decode_unstructured(data)
    assert decoded is not None and decoded.n_cells == m.n_tets
    assert_same_arrays(arrays_by_name(decoded.to_vtk()), arrays_by_name(vtk_read(data, tmp_path / "v.vtu")))
    assert np.array_equal(decoded.point_data["fiber"], fiber)


def test_other_layouts_are_left_to_vtk(tmp_path):
    m = box(2, 1.0)
    good = encoded(to_vtk(m))
    for compression in ("zlib", "lz4"):
        write_mesh(m, tmp_path / f"{compression}.vtu", compression=compression)
        assert decode_unstructured((tmp_path / f"{compression}.vtu").read_bytes()) is None
        assert read_mesh(tmp_path / f"{compression}.vtu").n_tets == m.n_tets
    assert decode_unstructured(encode_vtk(to_vtk(m), ".vtu", binary=False)) is None  # ASCII
    assert decode_unstructured(good[: len(good) // 2]) is None  # truncated
    at = good.index(b"\n", good.index(b'Name="connectivity" format="binary">')) + 12  # 2nd base64 character
    other = b"B" if good[at:at + 1] == b"A" else b"A"
    assert decode_unstructured(good[:at] + other + good[at + 1:]) is None  # a byte count that does not match
    assert decode_unstructured(good.replace(b'NumberOfPoints="', b'NumberOfPoints="1')) is None
    g = to_vtk(m)
    ends = vtk_to_numpy(g.GetCells().GetOffsetsArray())
    ends[[3, 4]] = ends[[4, 3]]  # offsets that go back
    assert decode_unstructured(encoded(g)) is None
    damaged = good[:at] + good[at + 1:]  # one base64 character fewer: not a whole stream
    assert decode_unstructured(damaged) is None
    (tmp_path / "damaged.vtu").write_bytes(damaged)
    with pytest.raises(MeshFormatError, match="damaged.vtu"):  # VTK's reader refuses it, with the file named
        read_mesh(tmp_path / "damaged.vtu")
    assert decode_unstructured(good) is not None


@pytest.mark.parametrize("junk", [b"!", b"\x00"])
def test_bytes_that_are_not_base64_are_an_error_not_numbers(tmp_path, junk):
    # a block overwritten by a disk or transfer error: VTK's reader would decode it into wrong values, silently
    m = box(3, 1.0)
    m.point_data["fiber"] = np.random.default_rng(1).normal(size=(m.n_points, 3))
    write_mesh(m, tmp_path / "good.vtu")
    good = (tmp_path / "good.vtu").read_bytes()
    text = good.index(b"\n", good.index(b'Name="fiber"')) + 20  # inside the fibre array's base64 text
    bad = good[:text] + junk * 40 + good[text + 40:]
    assert decode_unstructured(bad) is None  # its data falls short of its byte count
    assert re.match(f"the 'fiber' array holds a byte that is not base64 .* at byte {text} ", foreign_bytes(bad))
    (tmp_path / "bad.vtu").write_bytes(bad)
    with pytest.raises(MeshFormatError, match="bad.vtu: the file is damaged: the 'fiber' array .*write or copy it"):
        read_mesh(tmp_path / "bad.vtu")
    spaced = good[:text] + b"\n  " + good[text:]  # whitespace inside a stream is not damage
    assert foreign_bytes(spaced) is None and foreign_bytes(good) is None
    assert np.array_equal(decode_unstructured(spaced).point_data["fiber"], m.point_data["fiber"])
    # a surface (.vtp, which VTK's reader reads) is checked the same way
    from vtkmodules.vtkFiltersGeometry import vtkGeometryFilter

    surface = vtkGeometryFilter()
    surface.SetInputData(to_vtk(m))
    surface.Update()
    data = encode_vtk(surface.GetOutput(), ".vtp", compression="none")
    at = data.index(b"\n", data.index(b'format="binary"')) + 20
    (tmp_path / "s.vtp").write_bytes(data[:at] + junk * 40 + data[at + 40:])
    with pytest.raises(MeshFormatError, match="s.vtp: the file is damaged: the .* array holds a byte that is not"):
        read_mesh_or_surface(tmp_path / "s.vtp")
    (tmp_path / "s.vtp").write_bytes(data)
    assert len(read_mesh_or_surface(tmp_path / "s.vtp")[1]) > 0


def test_files_read_back_by_otrbm_meshio_and_pyvista(tmp_path):
    meshio = pytest.importorskip("meshio")
    pv = pytest.importorskip("pyvista")
    m = box(3, 1.0)
    m.point_data["fiber"] = np.random.default_rng(0).normal(size=(m.n_points, 3))
    write_mesh(m, tmp_path / "m.vtu")
    head = (tmp_path / "m.vtu").read_bytes()[:300]
    assert b"meshio" not in head and b'header_type="UInt64"' in head
    back = read_mesh(tmp_path / "m.vtu")
    assert np.array_equal(back.points, m.points) and np.array_equal(back.point_data["fiber"], m.point_data["fiber"])
    mm = meshio.read(tmp_path / "m.vtu")
    assert np.array_equal(mm.cells_dict["tetra"], m.tets) and np.array_equal(mm.point_data["fiber"],
                                                                             m.point_data["fiber"])
    assert mm.field_data["otrbm_layout"].size == 1
    g = pv.read(tmp_path / "m.vtu")
    assert g.n_points == m.n_points and np.array_equal(g.point_data["fiber"], m.point_data["fiber"])


def test_names_are_escaped(tmp_path):
    m = box(2, 1.0)
    m.point_data['a "b" & <c>'] = np.arange(m.n_points, dtype=np.int32)  # VTK's own writer leaves these bare
    data = encoded(to_vtk(m))
    assert np.array_equal(vtk_arrays(data, tmp_path / "q.vtu")['point:a "b" & <c>'], np.arange(m.n_points))


def test_vtk_encodes_what_numpy_does_not(grid, tmp_path):
    names = vtkStringArray()
    names.SetName("names")
    names.InsertNextValue("lv")
    grid.GetFieldData().AddArray(names)
    assert encode_arrays(arrays_of(grid)) is None  # a string array: not in the numpy layout
    data = encode_vtk(grid, ".vtu", compression="none")
    assert b'Name="names"' in data and b"RangeMin" in data  # VTK's writer
    assert vtk_arrays(data, tmp_path / "s.vtu")["points"].shape == (grid.GetNumberOfPoints(), 3)


def test_the_default_layout_is_read_and_written_without_vtk(tmp_path):
    import subprocess
    import sys

    m = box(2, 1.0)
    m.point_data["fiber"] = np.ones((m.n_points, 3))
    write_mesh(m, tmp_path / "m.vtu")
    code = ("import sys; from otrbm.io import read_mesh, write_mesh; "
            f"m = read_mesh({str(tmp_path / 'm.vtu')!r}); write_mesh(m, {str(tmp_path / 'n.vtu')!r}); "
            "print(sorted(k for k in sys.modules if k.startswith(('vtkmodules', 'pyvista'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    assert (tmp_path / "n.vtu").read_bytes() == (tmp_path / "m.vtu").read_bytes()
