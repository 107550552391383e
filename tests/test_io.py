"""Mesh I/O: lossless round trips for every format, foreign files, label mapping, errors, CLI convert."""

from __future__ import annotations

import numpy as np
import pytest

from otrbm.errors import LabelError, MeshFormatError
from otrbm.io import detect_format, from_meshio, from_pyvista, read_mesh, to_meshio, to_pyvista, write_mesh
from otrbm.mesh.core import Mesh
from otrbm.mesh.topology import boundary_faces, find_faces
from otrbm.meshing.shapes import box, ellipsoidal_shell


# ----------------------------------------------------------------- helpers
@pytest.fixture
def rich() -> Mesh:
    """Small box with tags, an empty tag, point sets and data arrays of several dtypes and shapes."""
    m = box(3, 2.0, origin=(0.1, -0.3, 1.0 / 3.0))
    rng = np.random.default_rng(1)
    m.points += rng.normal(0, 1e-3, m.points.shape)  # coordinates with all 17 digits
    m.tags["empty"] = 40
    m.point_sets["lv_apex"] = np.array([5])
    m.point_sets["x0"] = np.array([1, 2])  # same name as a face tag
    m.point_data["fiber"] = rng.normal(size=(m.n_points, 3))
    m.point_data["tensor"] = rng.normal(size=(m.n_points, 3, 3)).astype(np.float32)
    m.point_data["index"] = np.arange(m.n_points, dtype=np.int32)
    m.point_data["flag"] = np.arange(m.n_points) % 3 == 0
    m.cell_data["region"] = np.arange(m.n_tets, dtype=np.int64) % 4
    m.cell_data["sheet"] = rng.normal(size=(m.n_tets, 3))
    m.face_data["area"] = m.face_areas()
    m.face_data["region"] = np.arange(m.n_faces, dtype=np.int16)  # same name as a cell array
    return m


def assert_same(a: Mesh, b: Mesh, data: str = "exact") -> None:
    """Geometry, tags, point sets bit-exact; data ``exact`` (dtype, shape), ``values`` (float64, (n, k)) or ``none``."""
    assert np.array_equal(a.points, b.points)
    assert np.array_equal(a.tets, b.tets)
    assert np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.face_tags, b.face_tags)
    assert a.tags == b.tags
    assert a.point_sets.keys() == b.point_sets.keys()
    for k in a.point_sets:
        assert np.array_equal(a.point_sets[k], b.point_sets[k])
    if data == "none":
        return
    for kind in ("point_data", "cell_data", "face_data"):
        da, db = getattr(a, kind), getattr(b, kind)
        assert da.keys() == db.keys(), kind
        for k in da:
            if data == "exact":
                assert db[k].dtype == da[k].dtype and db[k].shape == da[k].shape, (kind, k)
                assert np.array_equal(da[k], db[k]), (kind, k)
            else:
                assert db[k].dtype == np.float64
                assert np.array_equal(np.asarray(da[k], np.float64).reshape(len(da[k]), -1).squeeze(), db[k]), (kind, k)


def face_sets(m: Mesh) -> dict[str, set]:
    """Tag name -> set of sorted node triples (order-independent comparison of tags)."""
    return {n: set(map(tuple, np.sort(m.faces_of(n), axis=1).tolist())) for n in m.tags}


# --------------------------------------------------------------- round trips
@pytest.mark.parametrize("ext", [".vtu", ".vtk"])
def test_vtk_roundtrip_lossless(rich, tmp_path, ext):
    path = tmp_path / f"m{ext}"
    write_mesh(rich, path)
    assert_same(rich, read_mesh(path))


def test_vtu_is_uncompressed_inline_binary(rich, tmp_path):
    head = _written_head(rich, tmp_path / "m.vtu")
    assert b'format="binary"' in head and b'format="ascii"' not in head and b"compressor" not in head


def test_vtu_lz4_is_appended_raw_and_reads_back(rich, tmp_path):
    head = _written_head(rich, tmp_path / "m.vtu", compression="lz4")
    assert b'format="appended"' in head and b"vtkLZ4DataCompressor" in head
    assert b'encoding="raw"' in (tmp_path / "m.vtu").read_bytes()
    assert_same(rich, read_mesh(tmp_path / "m.vtu"))


def _written_head(mesh, path, **kw) -> bytes:
    write_mesh(mesh, path, **kw)
    return path.read_bytes()[:1000]


@pytest.mark.parametrize("compression", ["zlib", "none"])
def test_vtu_compressions_roundtrip_and_meshio_reads_them(rich, tmp_path, compression):
    meshio = pytest.importorskip("meshio")
    write_mesh(rich, tmp_path / "m.vtu", compression=compression)
    head = (tmp_path / "m.vtu").read_bytes()[:400]
    assert (b"vtkZLibDataCompressor" in head) == (compression == "zlib") and b'format="appended"' not in head
    assert_same(rich, read_mesh(tmp_path / "m.vtu"))
    m = meshio.read(tmp_path / "m.vtu")
    assert np.array_equal(m.points, rich.points) and m.cells_dict["tetra"].tolist() == rich.tets.tolist()
    assert_same(rich, from_meshio(m))
    with pytest.raises(MeshFormatError, match="unknown compression"):
        write_mesh(rich, tmp_path / "x.vtu", compression="gzip")
    assert not (tmp_path / "x.vtu").exists()


def test_vtu_compression_from_the_environment(rich, tmp_path, monkeypatch):
    monkeypatch.setenv("OTRBM_VTU_COMPRESSION", "zlib")
    assert b"vtkZLibDataCompressor" in _written_head(rich, tmp_path / "m.vtu")
    assert b"vtkLZ4DataCompressor" in _written_head(rich, tmp_path / "l.vtu", compression="lz4")  # explicit wins
    monkeypatch.setenv("OTRBM_VTU_COMPRESSION", "bz2")
    with pytest.raises(MeshFormatError, match="unknown compression 'bz2' \\(from OTRBM_VTU_COMPRESSION\\)"):
        write_mesh(rich, tmp_path / "x.vtu")


def test_meshio_and_pyvista_objects_roundtrip(rich):
    assert_same(rich, from_meshio(to_meshio(rich)))
    assert_same(rich, from_pyvista(to_pyvista(rich)))
    assert_same(rich, Mesh.from_meshio(rich.to_meshio()))
    m = rich.to_meshio()
    assert [b.type for b in m.cells] == ["tetra", "triangle", "vertex"]
    assert m.field_data["lv_apex"].tolist() == [8, 0] and m.field_data["x1"].tolist() == [11, 2]
    tets_only = to_pyvista(rich, boundary=False)
    assert tets_only.n_cells == rich.n_tets and "tag" not in tets_only.cell_data


def test_msh_roundtrip(rich, tmp_path):
    write_mesh(rich, tmp_path / "m.msh")
    back = read_mesh(tmp_path / "m.msh")
    assert_same(rich, back, data="values")  # .msh stores data as float64, (n, k)
    assert back.point_data["tensor"].shape == (rich.n_points, 9)


def test_msh_is_readable_by_meshio(rich, tmp_path):
    import meshio

    write_mesh(rich, tmp_path / "m.msh")
    back = from_meshio(meshio.read(tmp_path / "m.msh"))
    assert face_sets(back) == face_sets(rich)
    assert np.array_equal(back.points, rich.points) and np.array_equal(back.tets, rich.tets)
    assert np.array_equal(back.face_data["area"], rich.face_data["area"])
    assert np.array_equal(back.cell_data["sheet"], rich.cell_data["sheet"])
    assert np.array_equal(back.point_sets["lv_apex"], [5])


def test_msh_leaves_user_gmsh_session_alone(rich, tmp_path):
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.model.add("mine")
        models, terminal = gmsh.model.list(), gmsh.option.getNumber("General.Terminal")
        write_mesh(rich, tmp_path / "m.msh")
        read_mesh(tmp_path / "m.msh")
        assert gmsh.isInitialized() and gmsh.model.getCurrent() == "mine"
        assert gmsh.model.list() == models and gmsh.option.getNumber("General.Terminal") == terminal
        assert len(gmsh.view.getTags()) == 0
    finally:
        gmsh.finalize()


def test_carp_roundtrip_um(rich, tmp_path):
    rich.cell_data["fiber"] = rich.cell_data["sheet"]
    write_mesh(rich, tmp_path / "heart.pts")
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(
        ["heart.pts", "heart.elem", "heart.lon", "heart.lv_apex.vtx", "heart.x0.vtx"]
        + [f"heart.{t}.surf" for t in rich.tags]
    )
    assert (tmp_path / "heart.pts").read_text().split("\n", 1)[0] == str(rich.n_points)
    for name in ("heart", "heart.elem", "heart.carp"):
        back = read_mesh(tmp_path / name)
        # µm <-> mm scaling: at most one rounding, not always bit-exact (see otrbm.io.carp)
        np.testing.assert_allclose(back.points, rich.points, rtol=1e-12, atol=0)
        assert np.abs(back.points - rich.points).max() <= 2 * np.spacing(np.abs(rich.points).max())
        assert np.array_equal(back.tets, rich.tets)
        assert set(back.tags) == set(rich.tags)  # names are kept, numbers are not (see otrbm.io.carp)
        assert face_sets(back) == face_sets(rich)
        assert {k: v.tolist() for k, v in back.point_sets.items()} == {"lv_apex": [5], "x0": [1, 2]}
        assert np.array_equal(back.cell_data["region"], rich.cell_data["region"])
        assert np.array_equal(back.cell_data["fiber"], rich.cell_data["fiber"])


def test_carp_mm_is_bit_exact(rich, tmp_path):
    write_mesh(rich, tmp_path / "h", format="carp", units="mm")
    back = read_mesh(tmp_path / "h.elem", units="mm")
    assert np.array_equal(back.points, rich.points)
    assert face_sets(back) == face_sets(rich)
    um = read_mesh(tmp_path / "h.elem")  # default µm: 1000x smaller
    np.testing.assert_allclose(um.points * 1000, rich.points, rtol=1e-15)


def test_carp_lon_from_point_fibres(tmp_path):
    m = box(2, 1.0)
    rng = np.random.default_rng(0)
    f = np.tile([0.0, 0.0, 1.0], (m.n_points, 1)) * rng.choice([-1.0, 1.0], (m.n_points, 1))  # axial: signs vary
    m.point_data["fiber"] = f
    m.point_data["sheet"] = np.tile([1.0, 0.0, 0.3], (m.n_points, 1))
    write_mesh(m, tmp_path / "b.pts")
    lines = (tmp_path / "b.lon").read_text().splitlines()
    assert lines[0] == "2" and len(lines) == 1 + m.n_tets
    back = read_mesh(tmp_path / "b")
    fib, sheet = back.cell_data["fiber"], back.cell_data["sheet"]
    np.testing.assert_allclose(np.abs(fib[:, 2]), 1.0)
    np.testing.assert_allclose(sheet, np.tile([1.0, 0.0, 0.0], (m.n_tets, 1)), atol=1e-15)


def test_carp_foreign_files_and_label_numbers(tmp_path):
    m = box(2, 1000.0)  # µm
    (tmp_path / "f.pts").write_text(f"{m.n_points}\n" + "\n".join(" ".join(map(repr, p)) for p in m.points.tolist()))
    np.savetxt(tmp_path / "f.elem", m.tets, fmt="Tt %d %d %d %d", header=str(m.n_tets), comments="")  # no region
    rows = [f"Tr {a} {b} {c} {t - 9}" for (a, b, c), t in zip(m.faces.tolist(), m.face_tags.tolist())]
    (tmp_path / "f.surf").write_text(f"{m.n_faces}\n" + "\n".join(rows) + "\n")
    (tmp_path / "f.apex.vtx").write_text("1\nextra\n7\n")
    (tmp_path / "f.apex.surf.vtx").write_text("1\nintra\n3\n")  # meshtool-style: not a tag
    back = read_mesh(tmp_path / "f", labels="epi=1+2,lv_endo=3,lv_apex=apex")
    np.testing.assert_allclose(back.points, m.points / 1000, rtol=1e-15)
    assert np.array_equal(back.cell_data["region"], np.zeros(m.n_tets))
    assert set(back.tags) == {"epi", "lv_endo", "tag_4", "tag_5", "tag_6"}
    assert np.array_equal(back.faces_of("lv_endo"), m.faces_of("y0"))
    assert back.point_sets["lv_apex"].tolist() == [7] and "apex.surf" not in back.point_sets


def _elem_regions(path) -> np.ndarray:
    rows = path.read_text().splitlines()[1:]
    return np.array([int(r.split()[5]) for r in rows])


def test_carp_elem_regions_from_the_fibre_regions(tmp_path):
    from otrbm.mesh.ventricles import tet_majority

    m = box(3, 2.0)
    rng = np.random.default_rng(5)
    m.point_data["region"] = rng.integers(0, 5, m.n_points).astype(np.int8)  # as `otrbm fibers` writes it
    m.point_data["ventricle"] = (m.point_data["region"] == 1).astype(np.int8)
    m.cell_data["region"] = np.full(m.n_tets, 7)  # the fibre regions win over an older cell array
    write_mesh(m, tmp_path / "h.pts")
    got = _elem_regions(tmp_path / "h.elem")
    for t, (tet, value) in enumerate(zip(m.tets, got)):  # brute force: most common code, ties to the lowest
        codes, counts = np.unique(m.point_data["region"][tet], return_counts=True)
        assert value == codes[counts == counts.max()].min(), t
    assert np.array_equal(tet_majority(np.array([4, 4, 0, 0]), np.array([[0, 1, 2, 3]])), [0])
    assert set(got.tolist()) == {0, 1, 2, 3, 4}
    assert np.array_equal(read_mesh(tmp_path / "h").cell_data["region"], got)  # read back as cell data
    del m.point_data["region"]  # baselines / older files: the ventricle array
    write_mesh(m, tmp_path / "v.pts")
    assert np.array_equal(_elem_regions(tmp_path / "v.elem"), tet_majority(m.point_data["ventricle"], m.tets))
    del m.point_data["ventricle"]
    write_mesh(m, tmp_path / "c.pts")
    assert set(_elem_regions(tmp_path / "c.elem").tolist()) == {7}


def test_carp_region_map_from_toml(tmp_path):
    m = box(2, 1.0)
    m.point_data["region"] = (np.arange(m.n_points) % 5).astype(np.int8)
    toml = tmp_path / "regions.toml"
    toml.write_text("[regions]\nLV = 1\nrv = 2\nSeptum = 3\nLVOT = 4\nRVOT = 4\n")
    write_mesh(m, tmp_path / "h.pts", regions=toml)
    lut = np.array([1, 2, 4, 4, 3])  # LV, RV, LVOT, RVOT, septum -> ids
    assert np.array_equal(_elem_regions(tmp_path / "h.elem"), lut[_elem_regions_of(m)])
    write_mesh(m, tmp_path / "d.pts", regions={"0": 10, 1: 11, "LVOT": 12, "RVOT": 13, "septum": 14})
    assert set(_elem_regions(tmp_path / "d.elem").tolist()) <= {10, 11, 12, 13, 14}
    for text, match in (("[regions]\nLV = 1\n", r"no id for region\(s\) RV \(\d+ tets\).*RV = <id>"),
                        ("[regions]\nLA = 1\n", "unknown region 'LA'.*LV, RV, LVOT, RVOT, septum"),
                        ("[regions]\nLV = 1.5\n", "LV = 1.5 is not an integer id"),
                        ("[regions]\n", "no regions mapped")):
        toml.write_text(text)
        with pytest.raises(MeshFormatError, match=match):
            write_mesh(m, tmp_path / "x.pts", regions=toml)
        assert not list(tmp_path.glob("x.*"))  # nothing written
    del m.point_data["region"]
    with pytest.raises(MeshFormatError, match="the mesh has no regions"):
        write_mesh(m, tmp_path / "x.pts", regions={"LV": 1})
    with pytest.raises(MeshFormatError, match="applies to openCARP output"):
        write_mesh(m, tmp_path / "x.vtu", regions={"LV": 1})
    m.point_data["region"] = np.full(m.n_points, 0.5)
    with pytest.raises(MeshFormatError, match="point data 'region' must hold one whole number per node"):
        write_mesh(m, tmp_path / "x.pts")
    assert not list(tmp_path.glob("x.*"))


def _elem_regions_of(m):
    from otrbm.mesh.ventricles import tet_majority

    return tet_majority(m.point_data["region"].astype(np.int64), m.tets)


def test_carp_regions_of_otrbm_fibres():
    from otrbm.io.carp import carp_regions
    from otrbm.meshing.heart import generate_heart
    from otrbm.rules import REGIONS
    from otrbm.rules.methods import compute

    m = generate_heart(size=4.0)
    out = compute(m, "otrbm").to_mesh(m, cell_data=True)
    ids, source = carp_regions(out)
    assert "point data 'region'" in source and set(ids.tolist()) == set(REGIONS)  # LV, RV, LVOT, RVOT, septum
    tv = out.cell_data["ventricle"]
    assert (ids[tv == 0] != 1).mean() > 0.97 and (ids[tv == 1] != 0).mean() > 0.97  # agrees with the ventricles


# ------------------------------------------------------- foreign VTK / gmsh
def foreign_grid(m: Mesh, tag_name: str = "CellEntityIds"):
    """pyvista grid like other tools write: tets + triangles, numbered tag array, no names."""
    import pyvista as pv

    tets = np.column_stack([np.full(m.n_tets, 4), m.tets]).ravel()
    cells = np.concatenate([tets, np.column_stack([np.full(m.n_faces, 3), m.faces]).ravel()])
    types = np.repeat([pv.CellType.TETRA, pv.CellType.TRIANGLE], [m.n_tets, m.n_faces]).astype(np.uint8)
    g = pv.UnstructuredGrid(cells, types, m.points)
    g.cell_data[tag_name] = np.concatenate([np.full(m.n_tets, 7), m.face_tags - 9])
    return g


@pytest.mark.parametrize("tag_name", ["CellEntityIds", "elemTag", "gmsh:physical", "medit:ref"])
def test_label_mapping_by_number(tmp_path, tag_name):
    m = box(2, 1.0)
    foreign_grid(m, tag_name).save(tmp_path / "f.vtu")
    raw = read_mesh(tmp_path / "f.vtu")
    assert raw.tags == {f"tag_{i}": i for i in range(1, 7)} and "region" not in raw.cell_data
    back = read_mesh(tmp_path / "f.vtu", labels="lv_endo=1,rv_endo=2,epi=3+4+5+6")
    assert back.tags == {"lv_endo": 1, "rv_endo": 2, "epi": 3}
    assert np.array_equal(back.faces_of("rv_endo"), m.faces_of("x1"))
    assert back.face_mask("epi").sum() == m.n_faces - len(m.faces_of("x0")) - len(m.faces_of("x1"))


def test_label_mapping_by_name_and_toml(tmp_path, rich):
    write_mesh(rich, tmp_path / "m.vtu")
    back = read_mesh(tmp_path / "m.vtu", labels="lv_endo=z0,epi=y0+y1,rv_apex=lv_apex")
    assert np.array_equal(back.faces_of("lv_endo"), rich.faces_of("z0"))
    assert back.tags["epi"] == 3 and back.face_mask("epi").sum() == 2 * len(rich.faces_of("y0"))
    assert back.point_sets["rv_apex"].tolist() == [5]
    (tmp_path / "l.toml").write_text('[labels]\nlv_endo = "z0"\nepi = ["y0", "y1"]\n')
    assert face_sets(read_mesh(tmp_path / "m.vtu", labels=str(tmp_path / "l.toml"))) == face_sets(back)


def test_label_mapping_unknown_tag_is_clear(tmp_path, rich):
    write_mesh(rich, tmp_path / "m.vtu")
    with pytest.raises(LabelError, match="tag 'ENDO' is not in the mesh"):
        read_mesh(tmp_path / "m.vtu", labels="lv_endo=ENDO")
    with pytest.raises(LabelError, match="tag 99 is not in the mesh"):
        read_mesh(tmp_path / "m.vtu", labels="lv_endo=99")


def test_tets_without_triangles_and_volume_regions():
    m = box(2, 1.0)
    g = foreign_grid(m)
    tets_only = g.extract_cells(np.arange(m.n_tets))
    tets_only.cell_data["CellEntityIds"] = np.arange(m.n_tets) % 2
    back = from_pyvista(tets_only)  # no triangles: the tag array gives the volume regions
    assert back.n_faces == 0 and back.tags == {}
    assert np.array_equal(back.cell_data["region"], np.arange(m.n_tets) % 2)
    g.cell_data["CellEntityIds"][: m.n_tets] = np.arange(m.n_tets) % 3 + 1
    assert np.array_equal(from_pyvista(g).cell_data["region"], np.arange(m.n_tets) % 3 + 1)


def _gmsh_box(path, order: int = 1, version: float = 4.1, binary: int = 0, physical: bool = True) -> None:
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("box")
        gmsh.model.occ.addBox(0, 0, 0, 1, 1, 2)
        gmsh.model.occ.synchronize()
        if physical:
            gmsh.model.addPhysicalGroup(2, [1, 2], 1, "ENDO")
            gmsh.model.addPhysicalGroup(2, [3], 2)  # unnamed
            gmsh.model.addPhysicalGroup(2, [4, 5, 6], 5, "OUTER")
            gmsh.model.addPhysicalGroup(1, [1], 9, "an_edge")  # lines: ignored
            gmsh.model.addPhysicalGroup(0, [1], 8, "corner")
            gmsh.model.addPhysicalGroup(3, [1], 7, "myo")
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.5)
        gmsh.model.mesh.generate(3)
        if order > 1:
            gmsh.model.mesh.setOrder(order)
        gmsh.option.setNumber("Mesh.MshFileVersion", version)
        gmsh.option.setNumber("Mesh.Binary", binary)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


@pytest.mark.parametrize("version,binary", [(4.1, 0), (4.1, 1), (2.2, 0)])
def test_read_gmsh_generated_file(tmp_path, version, binary):
    _gmsh_box(tmp_path / "g.msh", version=version, binary=binary)
    m = read_mesh(tmp_path / "g.msh")
    assert m.tags == {"ENDO": 1, "tag_2": 2, "OUTER": 5}
    assert list(m.point_sets) == ["corner"] and len(m.point_sets["corner"]) == 1
    assert np.isin(m.points[m.point_sets["corner"][0]], [0.0, 1.0, 2.0]).all()  # a box corner
    assert np.all(find_faces(m.tets, m.faces, m.n_points) >= 0)
    assert m.n_faces == len(boundary_faces(m.tets, m.n_points)[0])
    assert m.volume() == pytest.approx(2.0)
    mapped = read_mesh(tmp_path / "g.msh", labels="lv_endo=ENDO,epi=OUTER+2,lv_apex=corner")
    assert mapped.tags == {"lv_endo": 1, "epi": 3} and mapped.has_tag("lv_apex")
    assert mapped.face_mask("epi").sum() == m.n_faces - m.face_mask("ENDO").sum()


def test_read_gmsh_file_without_physical_groups(tmp_path):
    _gmsh_box(tmp_path / "g.msh", physical=False)  # gmsh saves every element: points, lines, triangles
    m = read_mesh(tmp_path / "g.msh")
    assert m.tags == {f"tag_{i}": i for i in range(1, 7)} and m.point_sets == {}  # surface entity numbers
    assert m.n_faces == len(boundary_faces(m.tets, m.n_points)[0])


def _gmsh_numbered_points(path) -> None:
    """A box whose physical groups are numbers only: surfaces 1, 2, 3 and points 41, 42, 8."""
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("box")
        gmsh.model.occ.addBox(0, 0, 0, 1, 1, 2)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [1, 2], 1)
        gmsh.model.addPhysicalGroup(2, [3], 2)
        gmsh.model.addPhysicalGroup(2, [4, 5, 6], 3)
        for entity, number in ((1, 41), (2, 42), (3, 8)):
            gmsh.model.addPhysicalGroup(0, [entity], number)
        gmsh.model.addPhysicalGroup(3, [1], 7)
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.5)
        gmsh.model.mesh.generate(3)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


def test_label_point_sets_by_the_numbers_of_the_file(tmp_path):
    _gmsh_numbered_points(tmp_path / "g.msh")
    raw = read_mesh(tmp_path / "g.msh")
    assert set(raw.point_sets) == {"tag_41", "tag_42", "tag_8"} and raw.tags == {"tag_1": 1, "tag_2": 2, "tag_3": 3}
    m = read_mesh(tmp_path / "g.msh", labels="lv_endo=1,rv_endo=2,epi=3,lv_apex=41,rv_apex=42")
    assert m.point_sets["lv_apex"].tolist() == raw.point_sets["tag_41"].tolist()
    assert m.point_sets["rv_apex"].tolist() == raw.point_sets["tag_42"].tolist()
    assert m.has_tag("lv_endo") and set(m.point_sets) == {"tag_8", "lv_apex", "rv_apex"}
    (tmp_path / "l.toml").write_text("[labels]\nlv_apex = 41\nrv_apex = 8\n")
    t = read_mesh(tmp_path / "g.msh", labels=str(tmp_path / "l.toml"))
    assert t.point_sets["lv_apex"].tolist() == raw.point_sets["tag_41"].tolist()
    assert t.point_sets["rv_apex"].tolist() == raw.point_sets["tag_8"].tolist()  # 8: a point set, not a face tag
    # written again, an unnamed set keeps its number, so the same mapping works on the copy
    for name in ("again.msh", "again.vtu"):
        write_mesh(raw, tmp_path / name)
        back = read_mesh(tmp_path / name, labels="lv_apex=42")
        assert back.point_sets["lv_apex"].tolist() == raw.point_sets["tag_42"].tolist(), name
    with pytest.raises(LabelError, match=r"tag 43 is not in the mesh.*tag_41 \(point set #41\)"):
        read_mesh(tmp_path / "g.msh", labels="lv_apex=43")
    with pytest.raises(LabelError, match=r"sends tag 'tag_41' \(point set #41\) to both lv_apex and rv_apex"):
        read_mesh(tmp_path / "g.msh", labels="lv_apex=41,rv_apex=tag_41")
    with pytest.raises(LabelError, match="sends tag 1 to both lv_endo and epi"):
        read_mesh(tmp_path / "g.msh", labels="lv_endo=1,epi=1")


@pytest.mark.parametrize("own_numbering", [False, True])
def test_read_vtu_with_separate_surface(tmp_path, rich, own_numbering):
    import pyvista as pv

    to_pyvista(rich, boundary=False).save(tmp_path / "tets.vtu")
    surf = pv.PolyData(rich.points, np.column_stack([np.full(rich.n_faces, 3), rich.faces]).ravel())
    surf.cell_data["CellEntityIds"] = rich.face_tags
    surf.cell_data["area"] = rich.face_data["area"]
    if own_numbering:  # drop unused points, renumber the rest
        surf = surf.clean()
        assert surf.n_points < rich.n_points
    surf.field_data["otrbm_tag_names"] = [f"{k}={v}" for k, v in rich.tags.items()]
    surf.save(tmp_path / "tags.vtp")
    back = read_mesh(tmp_path / "tets.vtu", surface=tmp_path / "tags.vtp")
    assert face_sets(back) == {k: v for k, v in face_sets(rich).items() if v}
    assert {k: v for k, v in back.tags.items()} == {k: v for k, v in rich.tags.items() if k != "empty"}
    np.testing.assert_allclose(back.face_data["area"], back.face_areas(), rtol=1e-12)  # data follow their faces


def test_read_vtu_with_stl_surfaces(tmp_path):
    import pyvista as pv

    m = ellipsoidal_shell(2, 6, 12)
    to_pyvista(m, boundary=False).save(tmp_path / "tets.vtu")
    for name in ("lv_endo", "epi"):
        f = m.faces_of(name)
        pv.PolyData(m.points, np.column_stack([np.full(len(f), 3), f]).ravel()).clean().save(tmp_path / f"{name}.stl")
    back = read_mesh(tmp_path / "tets.vtu", surface=[tmp_path / "lv_endo.stl", tmp_path / "epi.stl"])
    assert back.tags == {"lv_endo": 1, "epi": 3}
    assert face_sets(back) == {k: face_sets(m)[k] for k in ("lv_endo", "epi")}
    wrong = box(2, 10.0)
    to_pyvista(wrong, boundary=False).save(tmp_path / "other.vtu")
    with pytest.raises(MeshFormatError, match="not on the volume boundary"):
        read_mesh(tmp_path / "other.vtu", surface=tmp_path / "epi.stl")


# -------------------------------------------------------------------- errors
def test_unknown_extension_and_missing_file(tmp_path, rich):
    with pytest.raises(MeshFormatError, match=r"unknown mesh format '\.obj'.*\.vtu"):
        read_mesh(tmp_path / "m.obj")
    with pytest.raises(MeshFormatError, match="surface format"):
        detect_format(tmp_path / "m.stl")
    with pytest.raises(MeshFormatError, match="unknown mesh format"):
        write_mesh(rich, tmp_path / "m.obj")
    assert not (tmp_path / "m.obj").exists()
    with pytest.raises(MeshFormatError, match="file not found"):
        read_mesh(tmp_path / "missing.vtu")
    with pytest.raises(MeshFormatError, match="file not found"):
        read_mesh(tmp_path / "missing.pts")


@pytest.mark.parametrize(
    "name,content,message",
    [
        ("g.vtu", b"garbage\x00\x01", "not a readable VTK mesh"),
        ("g.vtk", b"# vtk DataFile Version 5.1\nvtk output\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS 9", "readable"),
        ("g.msh", b"this is not gmsh\n", "not a Gmsh mesh file"),
        ("g.msh", b"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 4 1 4\n3 1 0 4\n", "Gmsh|no tetrahedra"),
        ("g.pts", b"\x89PNG\x00\xff\xfe", "binary data"),
        ("g.pts", b"hello\n1 2 3\n", "is not a count"),
    ],
)
def test_garbage_and_truncated_files(tmp_path, name, content, message):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(MeshFormatError, match=message) as err:
        read_mesh(tmp_path / name)
    assert name in str(err.value)


def test_truncated_files_written_by_otrbm(tmp_path, rich):
    for ext in (".vtu", ".vtk", ".msh"):
        write_mesh(rich, tmp_path / f"m{ext}")
        data = (tmp_path / f"m{ext}").read_bytes()
        (tmp_path / f"t{ext}").write_bytes(data[: len(data) // 4])
        with pytest.raises(MeshFormatError, match=f"t{ext}"):
            read_mesh(tmp_path / f"t{ext}")
    write_mesh(rich, tmp_path / "c.pts")
    text = (tmp_path / "c.pts").read_text()
    (tmp_path / "c.pts").write_text(text[: len(text) // 2])
    with pytest.raises(MeshFormatError, match=f"expected {rich.n_points} rows"):
        read_mesh(tmp_path / "c")


def test_wrong_element_types(tmp_path):
    import pyvista as pv

    m = box(1, 1.0)
    write_mesh(m, tmp_path / "b.pts")
    (tmp_path / "b.elem").write_text("1\nHx 0 1 2 3 4 5 6 7 0\n")
    with pytest.raises(MeshFormatError, match=r"element type\(s\) \['Hx'\].*tetrahedra"):
        read_mesh(tmp_path / "b")
    hexa = pv.ImageData(dimensions=(3, 3, 3)).cast_to_unstructured_grid()
    hexa.save(tmp_path / "h.vtu")
    with pytest.raises(MeshFormatError, match="VOXEL"):
        read_mesh(tmp_path / "h.vtu")
    _gmsh_box(tmp_path / "q.msh", order=2)
    with pytest.raises(MeshFormatError, match="unsupported element type.*10"):
        read_mesh(tmp_path / "q.msh")
    surf = pv.Sphere().triangulate()
    surf.save(tmp_path / "s.vtk")
    with pytest.raises(MeshFormatError, match="no tetrahedra"):
        read_mesh(tmp_path / "s.vtk")


def test_failing_writes_leave_no_file(tmp_path, rich, monkeypatch):

    bad = rich.copy()
    bad.point_data["name"] = np.array(["a"] * bad.n_points)
    with pytest.raises(MeshFormatError, match="numbers only"):
        write_mesh(bad, tmp_path / "m.msh")  # fails after gmsh wrote the mesh part
    bad.tags["a.b"] = 99
    with pytest.raises(MeshFormatError, match="no dots"):
        write_mesh(bad, tmp_path / "m.pts")

    real, calls = np.savetxt, []

    def savetxt_then_fail(fname, *args, **kwargs):
        calls.append(fname)
        if len(calls) == 3:
            raise OSError("disk full")
        return real(fname, *args, **kwargs)

    monkeypatch.setattr(np, "savetxt", savetxt_then_fail)
    with pytest.raises(OSError, match="disk full"):
        write_mesh(rich, tmp_path / "c.pts")
    monkeypatch.undo()

    def write_then_fail(path, data):
        open(path, "wb").write(b"partial")
        raise RuntimeError("interrupted")

    monkeypatch.setattr("otrbm.io.vtk.write_data", write_then_fail)
    with pytest.raises(RuntimeError):
        write_mesh(rich, tmp_path / "m.vtu")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# ----------------------------------------------------------------------- CLI
def test_cli_convert(tmp_path, rich, capsys):
    from otrbm.cli.main import main

    write_mesh(rich, tmp_path / "in.msh")
    assert main(["convert", str(tmp_path / "in.msh"), str(tmp_path / "out.vtu")]) == 0
    out = capsys.readouterr().out
    assert "out.vtu" in out and f"{rich.n_tets} tets" in out and len(out.strip().splitlines()) == 1
    assert face_sets(read_mesh(tmp_path / "out.vtu")) == face_sets(rich)
    assert main(["convert", str(tmp_path / "out.vtu"), str(tmp_path / "carp" / "h.pts"), "-q",
                 "--labels", "lv_endo=x0,epi=x1"]) == 0  # fmt: skip
    assert capsys.readouterr().out == ""
    back = read_mesh(tmp_path / "carp" / "h")
    assert back.has_tag("lv_endo") and back.has_tag("epi")
    assert main(["convert", str(tmp_path / "carp" / "h.elem"), str(tmp_path / "mm.vtu"), "--units", "mm", "-q"]) == 0
    np.testing.assert_allclose(read_mesh(tmp_path / "mm.vtu").points, rich.points * 1000, rtol=1e-12)
    assert main(["convert", str(tmp_path / "out.vtu"), str(tmp_path / "x.obj")]) == 2
    assert "unknown mesh format" in capsys.readouterr().err
    assert not (tmp_path / "x.obj").exists()
