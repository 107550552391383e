"""Files every tool reads (issue 12, item 1).

Every format otrbm writes is read back with meshio, pyvista and VTK's own reader
classes: no exception (meshio used to exit the interpreter on otrbm's string
field data), the right numbers of points and tets, the data arrays on the tets,
an unmistakable ``cell_kind`` / NaN / -1 on the other cells, and otrbm's own
round trip still exact. Files of earlier otrbm versions (string field data) still read.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import io_sample_mesh, legacy_otrbm_grid
from otrbm.io import from_meshio, read_mesh, write_mesh
from otrbm.io.interop import CELL_KIND, LAYOUT_FIELD
from otrbm.mesh.core import Mesh
from otrbm.meshing.shapes import ellipsoidal_shell

GRID_FORMATS = [".vtu", ".vtk"]
ALL_FORMATS = [".vtu", ".vtk", ".msh"]


@pytest.fixture
def sample() -> Mesh:
    return io_sample_mesh()


def flat(a) -> np.ndarray:
    a = np.asarray(a)
    return a.reshape(len(a), -1)


def same_values(a, b) -> bool:
    """Equal values whatever the dtype / byte order / (n,) vs (n, 1) shape."""
    return np.array_equal(flat(a).astype(np.float64), flat(b).astype(np.float64))


def assert_exact(a: Mesh, b: Mesh, data: str = "exact") -> None:
    assert np.array_equal(a.points, b.points) and np.array_equal(a.tets, b.tets)
    assert np.array_equal(a.faces, b.faces) and np.array_equal(a.face_tags, b.face_tags)
    assert a.tags == b.tags
    assert {k: v.tolist() for k, v in a.point_sets.items()} == {k: v.tolist() for k, v in b.point_sets.items()}
    for kind in ("point_data", "cell_data", "face_data"):
        da, db = getattr(a, kind), getattr(b, kind)
        assert da.keys() == db.keys(), kind
        for k in da:
            if data == "exact":
                assert (db[k].dtype, db[k].shape) == (da[k].dtype, da[k].shape), (kind, k)
                assert np.array_equal(da[k], db[k]), (kind, k)
            else:
                assert same_values(da[k], db[k]), (kind, k)


def meshio_blocks(m, cell_type: str, name: str | None = None) -> np.ndarray:
    """Connectivity (or the cell array ``name``) of every block of ``cell_type``, concatenated."""
    idx = [i for i, b in enumerate(m.cells) if b.type == cell_type]
    parts = [m.cells[i].data if name is None else m.cell_data[name][i] for i in idx]
    return np.concatenate(parts) if parts else np.zeros(0)


# ---------------------------------------------------------------------- meshio
@pytest.mark.parametrize("ext", ALL_FORMATS)
def test_meshio_reads_every_file(sample, tmp_path, ext):
    import meshio

    path = tmp_path / f"m{ext}"
    write_mesh(sample, path)
    m = meshio.read(path)  # used to exit the interpreter (SystemExit) / raise KeyError
    assert np.array_equal(m.points, sample.points)
    assert np.array_equal(meshio_blocks(m, "tetra"), sample.tets)
    assert len(meshio_blocks(m, "triangle")) == sample.n_faces
    for name, a in sample.cell_data.items():
        assert same_values(meshio_blocks(m, "tetra", name), a), name
        on_faces = flat(meshio_blocks(m, "triangle", name)).astype(np.float64)
        missing = np.isnan(on_faces) if ext == ".msh" or a.dtype.kind == "f" else None
        if missing is None:  # integers: -1 (signed) or the largest value (unsigned, bool as uint8)
            missing = on_faces == (-1 if a.dtype.kind == "i" else 255)
        assert missing.all(), f"{name} reads as data on the boundary triangles"
    for name, a in sample.point_data.items():
        assert same_values(m.point_data[name], a), name
    order = np.argsort(sample.face_tags, kind="stable") if ext == ".msh" else np.arange(sample.n_faces)
    assert same_values(meshio_blocks(m, "triangle", "face:area"), sample.face_data["area"][order])
    assert np.isnan(flat(meshio_blocks(m, "tetra", "face:area"))).all()
    if ext == ".msh":  # gmsh physical names, meshio's own convention
        assert m.field_data["x1"].tolist() == [sample.tags["x1"], 2]
        assert m.field_data["lv_apex"].tolist()[1] == 0
    else:
        for kind, value in (("tetra", 0), ("triangle", 1), ("vertex", 2)):
            assert np.all(meshio_blocks(m, kind, CELL_KIND) == value)
        assert same_values(meshio_blocks(m, "triangle", "tag"), sample.face_tags)
    if ext == ".vtu":  # numeric field data, names in the array names
        assert m.field_data["tag:x1"].tolist() == [sample.tags["x1"], 2]
        assert m.field_data["tag:empty"].tolist() == [40, 2]
        assert m.field_data["shape:point:tensor"].tolist() == [3, 3]
        assert all(np.issubdtype(np.asarray(v).dtype, np.number) for v in m.field_data.values())


@pytest.mark.parametrize("ext", ALL_FORMATS)
def test_meshio_object_of_a_file_converts_back(sample, tmp_path, ext):
    import meshio

    write_mesh(sample, tmp_path / f"m{ext}")
    back = from_meshio(meshio.read(tmp_path / f"m{ext}"))
    if ext == ".vtu":  # field data survive: names, shapes and dtypes come back exactly
        assert_exact(sample, back)
        return
    assert np.array_equal(back.points, sample.points) and np.array_equal(back.tets, sample.tets)
    assert sorted(back.face_tags.tolist()) == sorted(sample.face_tags.tolist())
    for name, a in sample.cell_data.items():
        assert same_values(back.cell_data[name], a), name
    if ext == ".msh":
        assert set(back.tags) == set(sample.tags) and set(back.point_sets) == set(sample.point_sets)
    else:  # meshio's legacy reader drops data-set field data: numbers without names
        assert set(back.tags.values()) == set(np.unique(sample.face_tags).tolist())


# --------------------------------------------------------------------- pyvista
@pytest.mark.parametrize("ext", ALL_FORMATS)
def test_pyvista_reads_every_file(sample, tmp_path, ext):
    import pyvista as pv

    path = tmp_path / f"m{ext}"
    write_mesh(sample, path)
    grid = pv.read(path)
    tets = np.asarray(grid.celltypes) == pv.CellType.TETRA
    assert grid.n_points == sample.n_points and tets.sum() == sample.n_tets
    for name, a in sample.cell_data.items():
        assert same_values(np.asarray(grid.cell_data[name])[tets], a), name
    if ext in GRID_FORMATS:  # ParaView recipe of the docstring: Threshold on cell_kind 0..0
        volume = grid.threshold((0, 0), scalars=CELL_KIND)
        assert volume.n_cells == sample.n_tets and set(np.unique(volume.celltypes)) == {pv.CellType.TETRA}
        assert same_values(volume.cell_data["sheet"], sample.cell_data["sheet"])
        assert grid.extract_cells_by_type(pv.CellType.TETRA).n_cells == sample.n_tets
        boundary = grid.threshold((1, 1), scalars=CELL_KIND)
        assert boundary.n_cells == sample.n_faces and np.isnan(boundary.cell_data["sheet"]).all()


# ------------------------------------------------------------- VTK's readers
@pytest.mark.parametrize("ext", GRID_FORMATS)
def test_vtk_reader_classes_read_every_file(sample, tmp_path, ext):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOLegacy import vtkUnstructuredGridReader
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    path = tmp_path / f"m{ext}"
    write_mesh(sample, path)
    reader = vtkXMLUnstructuredGridReader() if ext == ".vtu" else vtkUnstructuredGridReader()
    reader.SetFileName(str(path))
    if ext == ".vtk":
        reader.ReadAllScalarsOn()
        reader.ReadAllFieldsOn()
    reader.Update()
    out = reader.GetOutput()
    assert out.GetNumberOfPoints() == sample.n_points
    types = vtk_to_numpy(out.GetCellTypes())
    assert (types == 10).sum() == sample.n_tets
    cd = out.GetCellData()
    for name, a in sample.cell_data.items():
        assert cd.GetArray(name) is not None, name
        assert same_values(vtk_to_numpy(cd.GetArray(name))[types == 10], a), name
    kinds = np.repeat([0, 1, 2], [sample.n_tets, sample.n_faces, 3])  # tets, boundary faces, point-set vertices
    assert np.array_equal(vtk_to_numpy(cd.GetArray(CELL_KIND)), kinds)
    fd = out.GetFieldData()
    names = [fd.GetAbstractArray(i).GetName() for i in range(fd.GetNumberOfArrays())]
    assert LAYOUT_FIELD in names and "tag:x0" in names and "point_set:lv_apex" in names
    assert all(fd.GetAbstractArray(i).IsNumeric() for i in range(fd.GetNumberOfArrays())), "string field data"


# ------------------------------------------------------------- otrbm itself
@pytest.mark.parametrize("ext", ALL_FORMATS)
def test_otrbm_round_trip_still_exact(sample, tmp_path, ext):
    write_mesh(sample, tmp_path / f"m{ext}")
    assert_exact(sample, read_mesh(tmp_path / f"m{ext}"), data="exact" if ext != ".msh" else "values")


def test_vtu_files_are_read_and_written_without_pyvista(sample, tmp_path):
    # otrbm reads and writes .vtu through VTK's arrays alone (pyvista's import costs 0.12-0.19 s a command):
    # the same file bytes as through pyvista, and the same mesh as pyvista's object of the file gives
    import subprocess
    import sys

    import pyvista as pv

    from otrbm.io.vtk import encode_vtk
    from otrbm.mesh.core import from_pyvista
    from otrbm.mesh.interop import to_vtk
    from otrbm.mesh.vtk_grid import GridView

    write_mesh(sample, tmp_path / "m.vtu")
    # the reference: the same arrays put into a grid by pyvista's own constructor and setters (as otrbm did
    # before), not by otrbm.mesh.vtk_grid
    arrays = GridView.of(to_vtk(sample))
    sizes = np.diff(arrays.offset)
    starts = arrays.offset[:-1]
    legacy = np.concatenate([np.concatenate([[k], arrays.cell_connectivity[a:a + k]]) for a, k in zip(starts, sizes)])
    reference = pv.UnstructuredGrid(legacy, arrays.celltypes, np.array(arrays.points))
    for target, source in ((reference.point_data, arrays.point_data), (reference.cell_data, arrays.cell_data),
                           (reference.field_data, arrays.field_data)):
        for name, values in source.items():
            target[name] = np.array(values)
    via_pyvista = encode_vtk(reference, ".vtu", compression="none")
    assert (tmp_path / "m.vtu").read_bytes() == via_pyvista
    assert_exact(from_pyvista(pv.read(tmp_path / "m.vtu")), read_mesh(tmp_path / "m.vtu"))
    code = ("import sys; from otrbm.io import read_mesh, write_mesh; "
            f"m = read_mesh({str(tmp_path / 'm.vtu')!r}); write_mesh(m, {str(tmp_path / 'n.vtu')!r}); "
            "print('pyvista' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    assert (tmp_path / "n.vtu").read_bytes() == via_pyvista


def test_pyvista_grid_has_its_own_points(sample):
    grid = sample.to_pyvista()
    before = sample.points.copy()
    grid.points[:] += 1.0  # moving the grid's points leaves the mesh where it was
    assert np.array_equal(sample.points, before)


def test_vtk_grid_with_a_bit_array_goes_through_pyvista(sample):
    # numpy cannot view VTK bit arrays: such a grid is read through pyvista, as before
    from vtkmodules.vtkCommonCore import vtkBitArray

    from otrbm.mesh.core import from_pyvista
    from otrbm.mesh.interop import to_vtk
    from otrbm.mesh.vtk_grid import GridView

    grid = to_vtk(sample)
    assert GridView.of(grid) is not None
    bits = vtkBitArray()
    bits.SetName("flags")
    bits.SetNumberOfTuples(grid.GetNumberOfPoints())
    grid.GetPointData().AddArray(bits)
    assert GridView.of(grid) is None
    back = from_pyvista(grid)
    assert np.array_equal(back.points, sample.points) and "flags" in back.point_data


def test_opencarp_files_are_plain_text_tables(sample, tmp_path):
    """No general mesh reader reads openCARP: the files are checked as what they are, numeric text tables."""
    sample.cell_data["fiber"] = sample.cell_data["sheet"]
    write_mesh(sample, tmp_path / "h.pts")
    pts = np.loadtxt(tmp_path / "h.pts", skiprows=1)
    elem = np.loadtxt(tmp_path / "h.elem", skiprows=1, usecols=(1, 2, 3, 4, 5), dtype=np.int64)
    lon = np.loadtxt(tmp_path / "h.lon", skiprows=1)
    assert pts.shape == (sample.n_points, 3) and np.allclose(pts, sample.points * 1000)
    assert np.array_equal(elem[:, :4], sample.tets) and lon.shape == (sample.n_tets, 6)  # fibre and sheet
    back = read_mesh(tmp_path / "h")
    assert np.array_equal(back.tets, sample.tets) and set(back.tags) == set(sample.tags)
    assert np.array_equal(back.cell_data["fiber"], sample.cell_data["fiber"])
    assert {k: v.tolist() for k, v in back.point_sets.items()} == {"lv_apex": [5], "x0": [1, 2]}


def test_shell_with_fibres_reads_in_every_tool(tmp_path):
    """The file of the issue: fibres on a shell, ventricle = 0 on the tets must not look like LV on the faces."""
    import meshio
    import pyvista as pv

    m = ellipsoidal_shell(2, 6, 12)
    m.cell_data["ventricle"] = np.zeros(m.n_tets, np.int32)
    m.cell_data["fiber"] = np.tile([1.0, 0.0, 0.0], (m.n_tets, 1))
    write_mesh(m, tmp_path / "fibers.vtu")
    write_mesh(m, tmp_path / "fibers.vtk")
    for path in (tmp_path / "fibers.vtu", tmp_path / "fibers.vtk"):
        x = meshio.read(path)
        assert np.all(meshio_blocks(x, "triangle", "ventricle") == -1)
        assert np.isnan(meshio_blocks(x, "triangle", "fiber")).all()
        g = pv.read(path)
        assert g.threshold((0, 0), scalars=CELL_KIND).n_cells == m.n_tets
        assert_exact(m, read_mesh(path))


# --------------------------------------------------- earlier otrbm versions
@pytest.mark.parametrize("ext", GRID_FORMATS)
def test_files_of_earlier_versions_still_read(sample, tmp_path, ext):
    legacy_otrbm_grid(sample).save(tmp_path / f"old{ext}")  # legacy .vtk: version 5.1, length-prefixed strings
    assert b"otrbm_tag_names" in (tmp_path / f"old{ext}").read_bytes()
    assert_exact(sample, read_mesh(tmp_path / f"old{ext}"))


def test_reserved_cell_array_names_are_refused(sample, tmp_path):
    from otrbm.errors import MeshFormatError

    for name in ("cell_kind", "tag"):
        bad = sample.copy()
        bad.cell_data[name] = np.zeros(bad.n_tets)
        with pytest.raises(MeshFormatError, match=f"cell_data '{name}' has a name reserved"):
            write_mesh(bad, tmp_path / "m.vtu")
    assert list(tmp_path.iterdir()) == []
