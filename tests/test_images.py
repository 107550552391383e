"""Label images -> labelled meshes (otrbm.meshing.image), on images voxelised here from the built-in heart.

Coarse spacing (1.2 mm) keeps these fast; the full numbers (0.5, 0.8, 1.2 mm, biv-me hearts, the
256³ timing) are in benchmarks/images.py -> benchmarks/results/images.md.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io

import numpy as np
import pytest

from conftest import DATA, shared_heart
from otrbm.errors import LabelError, MeshFormatError, ParameterError
from otrbm.io.images import LabelImage, label_image, read_label_image, write_label_image
from otrbm.meshing.image import parse_labels, segment_surface, segment_to_mesh
from otrbm.meshing.image_labels import VESSEL_BAND
from otrbm.meshing.image_phantom import fill_closed, recovery, surface_recovery, tilted_affine, voxelise

SPACING = 1.2
AFFINE = tilted_affine(SPACING, (20.0, -15.0, 30.0), shear=0.1)  # rotated and sheared


@functools.cache
def _image(split_myo: bool = True) -> LabelImage:
    return voxelise(shared_heart(2.0), AFFINE, split_myo=split_myo,
                    labels=None if split_myo else {"myo": 1, "lv_blood": 3, "rv_blood": 4, "aorta": 5, "pa": 6,
                                                   "la": 7, "ra": 8})


@functools.cache
def _surface(**kw):
    return segment_surface(_image(), size=2.0, **kw)


def _cli(module, argv):
    from otrbm.cli.progress import Reporter

    parser = argparse.ArgumentParser()
    module.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args, Reporter(quiet=True))


@pytest.fixture(scope="module")
def cli_mesh(tmp_path_factory):
    """The one tetrahedral meshing of this file: ``otrbm segment-to-mesh seg.npy --affine A.txt`` (default labels)."""
    from otrbm.cli import cmd_segment_to_mesh
    from otrbm.io import read_mesh

    d = tmp_path_factory.mktemp("segment")
    img = _image()
    np.save(d / "seg.npy", img.data)
    np.savetxt(d / "affine.txt", img.affine)
    out = d / "heart.vtu"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = _cli(cmd_segment_to_mesh, ["segment-to-mesh", str(d / "seg.npy"), "--affine", str(d / "affine.txt"),
                                        "--size", "2", "-o", str(out)])
    return rc, read_mesh(out), buf.getvalue(), d


def test_fill_closed_is_exact_on_a_cube():
    # a unit-index cube [1.5, 4.5]^3 holds the voxel centres 2, 3, 4 in each axis: 27 voxels
    p = np.array([[x, y, z] for x in (1.5, 4.5) for y in (1.5, 4.5) for z in (1.5, 4.5)], dtype=float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tri = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    inside = fill_closed(p, tri, (7, 7, 7))
    assert inside.sum() == 27 and inside[2:5, 2:5, 2:5].all()


def test_phantom_volume_matches_the_mesh():
    img, heart = _image(), shared_heart(2.0)
    myo = np.isin(img.data, [1, 2]).sum() * img.voxel_volume
    assert abs(myo / heart.volume() - 1) < 0.01
    assert set(np.unique(img.data)) == set(range(9))


def test_recovers_the_heart_from_a_rotated_sheared_image(cli_mesh):
    rc, mesh, printed, _ = cli_mesh
    rec = recovery(shared_heart(2.0), mesh)
    print(f"volume error {100 * rec.volume_error:.2f} %, tag agreement {100 * rec.tag_agreement:.1f} %, "
          f"valve errors {rec.valve_error}")
    assert rc == 0 and "labelling: image labels" in printed and "outflow cut: av" in printed
    assert abs(rec.volume_error) < 0.03
    assert rec.tag_agreement >= 0.95
    assert max(rec.valve_error.values()) <= 2 * SPACING
    for v in ("mv", "av", "tv", "pv"):
        assert f"valve {v}: centre" in printed
    for tag in ("lv_endo", "rv_endo", "epi", "mv", "av", "tv", "pv", "lv_apex", "rv_apex"):
        assert mesh.has_tag(tag)


def test_otrbm_runs_on_the_result(cli_mesh):
    import otrbm

    res = otrbm.fibers(cli_mesh[1])
    assert np.isfinite(res.fiber).all() and np.isfinite(res.sheet).all()


def test_surface_labels_and_cuts():
    # the labelled surface before tetrahedralisation: the same checks, and what the info records
    surf, info = _surface()
    rec = surface_recovery(shared_heart(2.0), surf.points, surf.faces, surf.tag_names())
    assert abs(rec.volume_error) < 0.03 and rec.tag_agreement >= 0.95
    assert max(rec.valve_error.values()) <= 2 * SPACING
    assert info.labelling.startswith("image")
    assert set(info.planes) == {"mv", "av", "tv", "pv"} and info.cut_voxels.keys() == {"av", "pv"}
    # the myocardium ends at the aorta and PA labels (within VESSEL_BAND of the planes): nothing is cut, and the
    # outflow rims are the faces bordering those labels
    assert info.cut_voxels == {"av": 0, "pv": 0} and all(0.0 <= e <= VESSEL_BAND for e in info.cut_extent.values())
    assert info.rules["blood pool"] > 0 and info.rules["vessel"] > 0 and info.rules["cut plane"] == 0
    # the rim reach was measured at every valve (here 4.8-10.2 mm: the wall + 1.5 voxels) and is reported
    assert all(2.0 < p.rim_reach < 20.0 for p in info.planes.values())
    assert sum("rim within" in line for line in info.summary()) == 4
    # every valve's vessel is labelled, so the fallback rule (facing a valve plane) labels nothing
    assert info.rules["facing a valve plane"] == 0


def test_myocardium_running_on_past_the_aortic_valve_is_cut_at_the_plane():
    # a sleeve of LV myocardium (2 voxels) around the aorta label, up to its end 6 mm beyond the valve: the
    # myocardium runs on past the plane farther than VESSEL_BAND, so the LVOT is cut there and the cut face is
    # the aortic rim. Left uncut (measured with the band at 100 mm), the sleeve adds 2.9 % to the volume.
    import scipy.ndimage as ndi

    img, heart = _image(), shared_heart(2.0)
    sleeve = ndi.binary_dilation(img.data == 5, iterations=2) & (img.data == 0)
    data = np.where(sleeve, 1, img.data)
    surf, info = segment_surface(LabelImage(data, img.affine, "aorta in a myocardial sleeve"), size=2.0)
    assert info.cut_extent["av"] > VESSEL_BAND and info.cut_voxels["av"] > 0 and info.rules["cut plane"] > 0
    assert info.cut_voxels["pv"] == 0  # the pulmonary side is as before
    assert any(line.startswith("outflow cut: av") and "beyond the plane" in line for line in info.summary())
    rec = surface_recovery(heart, surf.points, surf.faces, surf.tag_names())
    plain = surface_recovery(heart, _surface()[0].points, _surface()[0].faces, _surface()[0].tag_names())
    assert abs(rec.volume_error - plain.volume_error) < 0.005 and rec.tag_agreement >= 0.95
    assert rec.valve_error["av"] <= 2 * SPACING


def _rim_gaps(surf, planes) -> int:
    """Edges between an endocardial face of a valve's cavity and an epicardial face within that valve's rim reach."""
    from otrbm.meshing.image_labels import close_rims
    from otrbm.meshing.image_surface import face_neighbours

    nb = face_neighbours(surf.faces, len(surf.points))
    return close_rims(nb, surf.points[surf.faces].mean(axis=1), surf.codes, planes, SPACING)[1]


def test_closing_the_rims_moves_the_tricuspid_centre_onto_its_source(monkeypatch):
    # around each orifice the rim separates the endocardium from the epicardium; the face rules and the
    # clean-up leave gaps where the two touch (72 edges on this surface), and the tricuspid ring is then
    # incomplete on one side. Closing them (then cleaning again) leaves fewer and brings the centre closer
    import otrbm.meshing.image as image
    from otrbm.meshing.image_surface import clean_codes

    surf, info = _surface()
    assert info.rules["rim gap closed"] > 0
    assert info.rules["rim gap left"] == _rim_gaps(surf, info.planes)
    monkeypatch.setattr(image, "_closed_rims", lambda pts, faces, raw, planes, h, area:
                        (clean_codes(pts, faces, raw, area), 0, 0))
    plain, _ = segment_surface(_image(), size=2.0)
    assert info.rules["rim gap left"] < _rim_gaps(plain, info.planes)
    source = shared_heart(2.0)
    closed = surface_recovery(source, surf.points, surf.faces, surf.tag_names()).valve_error["tv"]
    assert closed < surface_recovery(source, plain.points, plain.faces, plain.tag_names()).valve_error["tv"]


def test_a_patch_pinched_at_a_vertex_is_joined_or_cut_there():
    # the top of a 10 mm box in four quadrants around its centre vertex: A, B, A, C. Code A touches itself
    # at that vertex only (gmsh's patch reparametrisation fails on such vertices); the clean-up gives the
    # faces around it one code and changes nothing else
    from otrbm.meshing.image_surface import clean_codes, face_neighbours, pinched_vertices
    from otrbm.meshing.shapes import box

    m = box(10, 10.0)
    c = m.points[m.faces].mean(axis=1)
    code = np.full(len(m.faces), 3)
    top = c[:, 2] > 9.99
    right, back = c[:, 0] > 5.0, c[:, 1] > 5.0
    code[top & (right == back)] = 0
    code[top & right & ~back] = 1
    code[top & ~right & back] = 2
    nb = face_neighbours(m.faces, len(m.points))
    centre = int(np.argmin(np.linalg.norm(m.points - [5.0, 5.0, 10.0], axis=1)))
    assert pinched_vertices(m.faces, nb, code).tolist() == [centre]
    out = clean_codes(m.points, m.faces, code, min_area=0.1, passes=0)
    assert len(pinched_vertices(m.faces, nb, out)) == 0
    around = (m.faces == centre).any(axis=1)
    assert (out[~around] == code[~around]).all() and len(np.unique(out[around])) == 1


def test_the_clean_up_keeps_smaller_rim_patches_than_other_patches():
    # two equal patches of 4 mm² on the top of a 10 mm box covered by epicardium: one tricuspid rim, one RV
    # endocardium. With the per-code minimum of segment_surface at size 1.5 mm (rims 2.25 mm², the rest
    # 5.06 mm²) the rim patch stays and the endocardial one joins the epicardium; one minimum for all removes both
    from otrbm.meshing.image import PATCH, min_patch_areas
    from otrbm.meshing.image_labels import CODES
    from otrbm.meshing.image_surface import clean_codes
    from otrbm.meshing.shapes import box

    m = box(10, 10.0)
    c = m.points[m.faces].mean(axis=1)
    epi, tv, rv = CODES.index("epi"), CODES.index("tv"), CODES.index("rv_endo")
    code = np.full(len(m.faces), epi)
    top = c[:, 2] > 9.99
    code[top & (c[:, 0] < 2.0) & (c[:, 1] < 2.0)] = tv
    code[top & (c[:, 0] > 8.0) & (c[:, 1] > 8.0)] = rv
    area = m.face_areas(m.faces)
    assert area[code == tv].sum() == pytest.approx(4.0) and area[code == rv].sum() == pytest.approx(4.0)
    out = clean_codes(m.points, m.faces, code, min_patch_areas(1.5), passes=0)
    assert (out[code == tv] == tv).all() and (out[code == rv] == epi).all() and (out[code == epi] == epi).all()
    assert (clean_codes(m.points, m.faces, code, PATCH * 1.5**2, passes=0) == epi).all()


def test_close_rims_relabels_the_gap_next_to_its_orifice_only():
    # the top of a 10 mm box: right-ventricular endocardium (x < 5) meets epicardium (x > 5) along x = 5; an
    # orifice disc (radius 2 mm) sits on that line. The faces along the line within the rim reach (1.5 mm) of
    # the disc become the tricuspid rim; the rest of the line, and any valve of the other cavity, stay apart
    from otrbm.meshing.image_labels import CODES, ValvePlane, close_rims
    from otrbm.meshing.image_surface import face_neighbours
    from otrbm.meshing.shapes import box

    m = box(10, 10.0)
    c = m.points[m.faces].mean(axis=1)
    codes = np.full(len(m.faces), CODES.index("epi"))
    top = c[:, 2] > 9.99
    codes[top & (c[:, 0] < 5.0)] = CODES.index("rv_endo")
    t = np.linspace(0, 2 * np.pi, 60)
    disc = np.column_stack([5 + 2 * np.cos(t), 5 + 2 * np.sin(t), np.full(len(t), 10.0)])
    plane = ValvePlane("tv", np.array([5.0, 5.0, 10.0]), np.array([0.0, 0.0, 1.0]), 2.0, "test", orifice=disc,
                       rim_reach=1.5)
    nb = face_neighbours(m.faces, len(m.points))
    out, closed = close_rims(nb, c, codes, {"tv": plane}, spacing=0.3)
    tv = out == CODES.index("tv")
    assert tv.sum() == 2 * closed and closed >= 2  # the two faces of each gap edge
    assert (np.abs(c[tv, 0] - 5.0) < 1.0).all() and top[tv].all()  # the faces on either side of the line
    assert (np.abs(c[tv, 1] - 5.0) < 2.0 + 1.5 + 1.0).all()  # next to the disc, not along the whole line
    assert (out[~tv] == codes[~tv]).all()
    mitral = ValvePlane("mv", plane.centre, plane.normal, 2.0, "test", orifice=disc, rim_reach=1.5)
    same, none = close_rims(nb, c, codes, {"mv": mitral}, spacing=0.3)
    assert none == 0 and (same == codes).all()  # an RV gap is not the mitral rim's


def _fitted_planes(img: LabelImage):
    from otrbm.meshing.image import _crop, _planes, _resolve

    groups, _, _ = _resolve(img, None)
    offset, masks = _crop(img, groups, False, [])
    return _planes(img, masks, offset, None)


def test_affine_is_honoured():
    # the same voxels with the origin moved 10 mm along world x: every valve plane moves 10 mm
    img = _image()
    a = img.affine.copy()
    a[0, 3] += 10.0
    p0, p1 = _fitted_planes(img), _fitted_planes(LabelImage(img.data, a, "shifted"))
    for v in ("mv", "av", "tv", "pv"):
        np.testing.assert_allclose(p1[v].centre - p0[v].centre, [10.0, 0, 0], atol=1e-9)
        np.testing.assert_allclose(p1[v].normal, p0[v].normal, atol=1e-12)
    # and the fitted planes are those of the source heart (in world mm, through the rotated, sheared affine)
    from otrbm.meshing.image_phantom import valve_frame

    heart = shared_heart(2.0)
    for v, cav in (("av", "lv_endo"), ("pv", "rv_endo")):
        _, n, _, _ = valve_frame(heart, v, cav)
        assert np.dot(n, p0[v].normal) > 0.99


def test_single_myocardium_label_and_file_round_trip(tmp_path):
    img = _image(split_myo=False)
    path = tmp_path / "seg.nii.gz"
    write_label_image(img, path)
    back = read_label_image(path)
    np.testing.assert_array_equal(back.data, img.data)
    np.testing.assert_allclose(back.affine, img.affine, atol=1e-5)
    surf, info = segment_surface(path, labels="myo=1,lv_blood=3,rv_blood=4,aorta=5,pa=6,la=7,ra=8", size=2.0)
    rec = surface_recovery(shared_heart(2.0), surf.points, surf.faces, surf.tag_names())
    assert info.labelling.startswith("image") and info.labels["myo"] == [1]
    assert abs(rec.volume_error) < 0.03 and rec.tag_agreement >= 0.95


def test_npy_needs_an_affine(tmp_path):
    from otrbm.io.images import read_affine

    np.save(tmp_path / "seg.npy", _image().data)
    with pytest.raises(MeshFormatError, match="no voxel geometry.*--affine"):
        read_label_image(tmp_path / "seg.npy")
    (tmp_path / "bad.txt").write_text("1 0 0\n0 1 0\n")
    with pytest.raises(MeshFormatError, match="affine has shape"):
        read_affine(tmp_path / "bad.txt")
    img = read_label_image(tmp_path / "seg.npy", _image().affine)
    np.testing.assert_array_equal(img.data, _image().data)


def test_itk_round_trip_keeps_world_coordinates(tmp_path):
    pytest.importorskip("SimpleITK")
    img = _image()
    for name in ("seg.nrrd", "seg.mha"):
        write_label_image(img, tmp_path / name)
        back = read_label_image(tmp_path / name)
        np.testing.assert_array_equal(back.data, img.data)
        np.testing.assert_allclose(back.affine, img.affine, atol=1e-4)
        assert any("LPS" in n for n in back.notes)


def test_missing_simpleitk_names_the_extra(tmp_path, monkeypatch):
    import builtins

    path = tmp_path / "seg.nrrd"
    path.write_bytes(b"NRRD0004\n")
    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "SimpleITK":
            raise ImportError("no SimpleITK")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(MeshFormatError, match=r"otrbm\[images\]"):
        read_label_image(path)


def test_ray_casting_fallback_without_blood_labels():
    # no blood pools: the surface goes to the ray-casting labeller (otrbm.meshing.labelling). On the built-in
    # heart the smoothed septal crest, shared by the mitral and tricuspid orifices, joins the two cavities,
    # and the labeller says so; the message names the fix (label the blood pools). docs/methods/images.md.
    img = _image()
    data = np.where(np.isin(img.data, [1, 2]), 1, 0).astype(np.int16)
    with pytest.raises(LabelError, match="could not be labelled.*expected 2.*label the blood pools"):
        segment_surface(LabelImage(data, img.affine, "myocardium only"), size=3.0, step=2)


@pytest.mark.skipif(not (DATA / "biv-me" / "model").is_dir(), reason="needs ../shared/data/biv-me")
def test_ray_casting_fallback_on_a_bivme_heart_with_holes_in_its_rv_wall():
    # biv-me patient 1 frame 0, myocardium label only: the surface is labelled by ray casting. The RVOT wall
    # (1-1.4 mm) voxelised at 1.2 mm has tunnels through it; the labeller takes their short loops as holes
    # (labelled rv_endo, listed in the notes), not as extra valves. docs/methods/images.md
    from otrbm.meshing.bivme import import_bivme

    heart = import_bivme(DATA / "biv-me" / "fits" / "patient1_model_frame_000.txt",
                         model_dir=DATA / "biv-me" / "model", size=2.5, min_across=0)
    img = voxelise(heart, AFFINE, split_myo=False, labels={"myo": 1})
    surf, info = segment_surface(img, size=2.5, labels="myo=1")
    assert info.labelling.startswith("ray casting")
    holes = [n for n in info.notes if n.startswith("holes in the RV wall")]
    assert len(holes) == 1
    rec = surface_recovery(heart, surf.points, surf.faces, surf.tag_names())
    assert abs(rec.volume_error) < 0.03 and rec.tag_agreement >= 0.95
    assert set(rec.valve_error) == {"mv", "av", "tv", "pv"}
    assert max(rec.valve_error[v] for v in ("av", "tv", "pv")) <= 5 * SPACING


def test_given_valve_plane_replaces_a_missing_aorta_label():
    # no aorta label: the aortic plane is given (from the source heart); the aortic rim is then found by the
    # "facing across the plane" rule and the LVOT is cut at the given plane
    from otrbm.cli.cmd_segment_to_mesh import valve_planes
    from otrbm.meshing.image_phantom import valve_frame

    img, heart = _image(), shared_heart(2.0)
    c, n, _, _ = valve_frame(heart, "av", "lv_endo")
    spec = valve_planes([f"av={c[0]},{c[1]},{c[2]}/{n[0]},{n[1]},{n[2]}/11"])
    data = np.where(img.data == 5, 0, img.data)
    surf, info = segment_surface(LabelImage(data, img.affine, "no aorta"), size=2.0, valve_planes=spec)
    assert info.planes["av"].source == "given" and info.rules["facing a valve plane"] > 0
    assert info.cut_voxels["av"] > 0
    rec = surface_recovery(heart, surf.points, surf.faces, surf.tag_names())
    assert rec.valve_error["av"] <= 2 * SPACING and rec.tag_agreement >= 0.95


def test_blood_pools_derived_when_not_labelled():
    # no blood-pool labels, but the vessel and atrium labels close the cavities off: the enclosed background is
    # taken as the two pools (the LV the one touching the aorta/LA) and the image rules label the surface
    img = _image()
    data = np.where(np.isin(img.data, [3, 4]), 0, img.data)
    surf, info = segment_surface(LabelImage(data, img.affine, "no blood"), size=2.0)
    assert any("blood pools not labelled" in n for n in info.notes) and info.labelling.startswith("image")
    lv, rv = (np.isin(img.data, [v]).sum() for v in (3, 4))
    assert abs(info.voxels["lv_blood"] / lv - 1) < 0.05 and abs(info.voxels["rv_blood"] / rv - 1) < 0.05
    rec = surface_recovery(shared_heart(2.0), surf.points, surf.faces, surf.tag_names())
    assert abs(rec.volume_error) < 0.03 and rec.tag_agreement >= 0.95


# ------------------------------------------------------------------ errors (no meshing)
def test_empty_label_is_named():
    with pytest.raises(LabelError, match=r"label lv_blood=9 is empty.*holds labels \[1, 2, 3"):
        segment_to_mesh(_image(), labels={"lv_myo": 1, "rv_myo": 2, "lv_blood": 9})


def test_fragmented_myocardium():
    img = _image()
    data = img.data.copy()
    data[1:9, 1:9, 1:9] = 1  # a second piece, far from the heart and > 1 % of it
    with pytest.raises(LabelError, match="not one connected piece.*keep_largest"):
        segment_to_mesh(LabelImage(data, img.affine, "fragmented"))


def test_ventricle_without_outflow_label():
    img = _image()
    data = np.where(img.data == 5, 0, img.data)
    with pytest.raises(LabelError, match="no aorta label.*no_outflow"):
        segment_to_mesh(LabelImage(data, img.affine, "no aorta"))


def test_singular_and_wrong_affines():
    data = _image().data
    bad = np.eye(4)
    bad[:3, 2] = [1.0, 0.0, 0.0]  # k axis parallel to i
    with pytest.raises(MeshFormatError, match="singular"):
        label_image(data, bad)
    with pytest.raises(MeshFormatError, match="last row"):
        label_image(data, np.ones((4, 4)))
    metres = np.diag([0.0012, 0.0012, 0.0012, 1.0])  # spacing in metres
    with pytest.raises(MeshFormatError, match="not a heart in mm"):
        segment_to_mesh(label_image(data, metres))


def test_non_integer_image_and_bad_labels():
    with pytest.raises(MeshFormatError, match="non-integer"):
        label_image(np.full((4, 4, 4), 0.5))
    with pytest.raises(LabelError, match="unknown label name"):
        parse_labels("heart=1")
    with pytest.raises(LabelError, match="no myocardium label"):
        parse_labels({"lv_blood": 3})
    with pytest.raises(ParameterError, match="size"):
        segment_to_mesh(_image(), size=0.0)


# ------------------------------------------------------------------ command line
def test_cli_segment_to_mesh(cli_mesh):
    from otrbm.cli import cmd_segment_to_mesh

    rc, mesh, printed, d = cli_mesh
    assert rc == 0 and mesh.has_tag("pv") and mesh.has_tag("lv_apex") and f"wrote {d / 'heart.vtu'}" in printed
    with pytest.raises(MeshFormatError):  # an unknown output format is refused before any work
        _cli(cmd_segment_to_mesh, ["segment-to-mesh", str(d / "seg.npy"), "--affine", str(d / "affine.txt"),
                                   "-o", str(d / "heart.xyz")])
    with pytest.raises(MeshFormatError, match="no voxel geometry"):  # a bare .npy without --affine
        _cli(cmd_segment_to_mesh, ["segment-to-mesh", str(d / "seg.npy"), "-o", str(d / "other.vtu")])
    assert not (d / "heart.xyz").exists() and not (d / "other.vtu").exists()


def _tilted_cup(thick: float) -> np.ndarray:
    """A spherical cup (radius 13 voxels) ``thick`` voxels thick on a tilted, stretched 40³ grid: one surface,
    inside and out."""
    g = np.stack(np.meshgrid(*[np.arange(40.0)] * 3, indexing="ij"), axis=-1) - 19.5
    rot = np.linalg.qr(np.array([[1.0, 0.3, -0.5], [0.2, 1.0, 0.4], [-0.3, 0.1, 1.0]]))[0]
    x = g @ rot.T * np.array([1.0, 1.1, 0.9])
    r = np.linalg.norm(x, axis=-1)
    return (r >= 13.0) & (r < 13.0 + thick) & (x[..., 2] < 6.0)


@pytest.mark.parametrize("thick, step", [(1.0, 1), (2.0, 2)])
def test_thin_tilted_wall_keeps_its_thickness(thick, step):
    # a spherical shell `thick` voxels thick on a tilted grid, marching-cubed on every `step`-th voxel (the
    # RVOT of the biv-me hearts: a 1.0-1.4 mm wall, 1 voxel at 1.2 mm, 2 at 0.5 mm with step 2-3). Its voxels
    # join only across voxel edges/corners in places; marching cubes made those necks ~0.05 voxel thick, and
    # gmsh's remesh at 1.5 mm then crossed the wall (HXT failed). Made well-composed first: > 0.3 voxel thick.
    import scipy.ndimage as ndi

    from otrbm.meshing.image_surface import face_neighbours, iso_surface
    from otrbm.meshing.sizing import face_thickness
    from otrbm.meshing.surface import orient_components, self_intersections

    mask = _tilted_cup(thick)
    verts, faces, dropped = iso_surface(np.pad(ndi.gaussian_filter(mask.astype(np.float32), 0.6), 1), 0.5, step)
    assert dropped == 0  # the wall did not fall apart
    face_neighbours(faces, len(verts))  # closed manifold
    tri, _, _ = orient_components(verts, faces, False)
    wall = face_thickness(verts, tri)
    assert len(faces) > 1000 and np.isfinite(wall).mean() > 0.95
    assert wall[np.isfinite(wall)].min() > 0.3
    assert len(self_intersections(verts, tri)) == 0


@pytest.mark.parametrize("wall", [3.0, 6.0])
def test_rim_reach_is_the_wall_thickness_at_the_orifice(wall):
    # a tube of myocardium (inner radius 10 mm, `wall` mm thick) around a blood pool below z = 0 and its
    # vessel above: the endocardial faces just below the plane measure the wall, and the rim reach is
    # that thickness + 1.5 voxels (the rounded corners), to within a voxel
    from otrbm.meshing.image_labels import RIM_MARGIN_VOXELS, ValvePlane, rim_reach

    h = 0.5
    g = (np.stack(np.meshgrid(*[np.arange(80)] * 3, indexing="ij"), axis=-1) - 39.5) * h
    r = np.hypot(g[..., 0], g[..., 1])
    data = np.zeros(g.shape[:3], dtype=np.int16)
    data[(r >= 10.0) & (r < 10.0 + wall) & (g[..., 2] < 0)] = 1  # myocardium
    data[(r < 10.0) & (g[..., 2] < 0)] = 3  # blood pool
    data[(r < 10.0 + wall) & (g[..., 2] >= 0)] = 7  # the vessel over the orifice and the rim
    affine = np.diag([h, h, h, 1.0])
    affine[:3, 3] = -39.5 * h
    image = LabelImage(data, affine, "tube")
    theta = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    z = np.repeat([-0.6, -1.1, -1.6], len(theta))
    c = np.column_stack([10.0 * np.cos(np.tile(theta, 3)), 10.0 * np.sin(np.tile(theta, 3)), z])
    normals = np.column_stack([-np.cos(np.tile(theta, 3)), -np.sin(np.tile(theta, 3)), np.zeros(len(z))])
    disc = np.array([(x, y, 0.0) for x in np.arange(-9.5, 10, 1.0) for y in np.arange(-9.5, 10, 1.0)
                     if x * x + y * y < 95.0])
    plane = ValvePlane("mv", np.zeros(3), np.array([0.0, 0.0, 1.0]), 10.0, "test", orifice=disc)
    is_myo = np.zeros(8, dtype=bool)
    is_myo[1] = True
    reach = rim_reach(plane, c, normals, np.ones(len(c), dtype=bool), image, is_myo)
    assert reach == pytest.approx(wall + RIM_MARGIN_VOXELS * h, abs=h)
    assert rim_reach(plane, c[:2], normals[:2], np.ones(2, dtype=bool), image, is_myo) is None  # too few faces


def test_the_surface_meshed_as_one_patch_keeps_its_tags():
    # the first retry of mesh_labelled_surface: no tag boundary kept by gmsh, every boundary face takes the code of
    # the nearest labelled triangle; the tags stay where they were (nearest-face agreement with the surface)
    from otrbm.mesh.checks import check_mesh
    from otrbm.meshing.image_labels import CODES
    from otrbm.meshing.image_phantom import surface_recovery
    from otrbm.meshing.labelled_surface import mesh_labelled_surface

    surf, _ = _surface()
    mesh = mesh_labelled_surface(surf.points, surf.faces, surf.codes, dict(enumerate(CODES)), 2.0, one_patch=True)
    check_mesh(mesh)
    assert set(CODES) <= set(mesh.tags) and {"lv_apex", "rv_apex"} <= set(mesh.point_sets)
    names = np.asarray([{v: k for k, v in mesh.tags.items()}[t] for t in mesh.face_tags], dtype=object)
    source = shared_heart(2.0)
    one = surface_recovery(source, mesh.points, mesh.faces, names)
    patches = surface_recovery(source, surf.points, surf.faces, surf.tag_names())
    assert one.tag_agreement >= patches.tag_agreement - 0.01
    assert max(one.valve_error.values()) <= 2 * SPACING


def test_a_gmsh_run_past_its_budget_is_retried_once_as_one_patch(monkeypatch):
    import otrbm.meshing.labelled_surface as labelled
    from otrbm.errors import MeshError

    calls = []

    def late_with_patches(*args):
        size, min_across, one_patch = args[4], args[8], args[10]
        calls.append((size, min_across, one_patch))
        if one_patch and len(calls) < 3:
            return "one patch"
        raise MeshError("gmsh did not finish within its time budget of 600 s and was stopped")

    monkeypatch.setattr(labelled, "_mesh_once", late_with_patches)
    notes = []
    assert labelled.mesh_labelled_surface(None, None, None, {}, 1.5, notes=notes) == "one patch"
    assert calls == [(1.5, 0.0, False), (1.5, 0.0, True)] and "as one patch" in notes[-1]
    with pytest.raises(MeshError, match="time budget"):  # late again at the one-patch try: the error, no more tries
        labelled.mesh_labelled_surface(None, None, None, {}, 1.5)
    assert calls[2:] == [(1.5, 0.0, False), (1.5, 0.0, True)]
    with pytest.raises(MeshError, match="time budget"):  # retries=False: one try
        labelled.mesh_labelled_surface(None, None, None, {}, 1.5, retries=False)
    assert len(calls) == 5

    def fails(*args):
        calls.append((args[4], args[8], args[10]))
        raise MeshError("gmsh could not mesh the surface: HXT 3D mesh failed")

    monkeypatch.setattr(labelled, "_mesh_once", fails)
    with pytest.raises(MeshError, match="could not mesh"):  # already graded (biv-me): each run once
        labelled.mesh_labelled_surface(None, None, None, {}, 1.5, min_across=3.0)
    assert calls[5:] == [(1.5, 3.0, False), (1.5, 3.0, True), (1.455, 3.0, False)]


@pytest.mark.parametrize("thick, step", [(1.0, 2), (1.5, 3)])
def test_a_thin_wall_kept_has_no_holes_on_a_coarser_grid(thick, step):
    # the cup of test_thin_tilted_wall_keeps_its_thickness, marched on every `step`-th voxel: sampled alone,
    # the grid steps over the tilted wall in places (holes through it, each a handle of the surface); with the
    # wall's voxels kept inside, none
    import scipy.ndimage as ndi

    from otrbm.mesh.wall_holes import genus
    from otrbm.meshing.image_surface import iso_surface

    mask = np.pad(_tilted_cup(thick), 1)
    field = ndi.gaussian_filter(mask.astype(np.float32), 0.6)
    before = field.copy()
    assert genus(iso_surface(field, 0.5, step)[1]) > 0
    verts, faces, dropped = iso_surface(field, 0.5, step, keep=mask)
    assert genus(faces) == 0 and dropped == 0
    assert np.array_equal(field, before)  # the caller's field is not changed


def test_a_gap_through_the_rv_wall_is_closed():
    # a channel through the RV free wall (the myocardium there set to background): the RV blood touches the
    # outside. The gap is taken as myocardium (noted) and the wall kept closed: no loop where the endocardium
    # meets the epicardium
    import scipy.ndimage as ndi

    from otrbm.mesh.wall_holes import contact_loops

    img = _image()
    data = img.data.copy()
    rv_blood = data == 4
    outer = (data == 2) & ndi.binary_dilation(data == 0)
    planes = _fitted_planes(img)
    idx = np.argwhere(outer)
    x = img.world(idx.astype(float))
    away = np.min([np.linalg.norm(x - p.centre, axis=1) for p in planes.values()], axis=0)
    start = idx[np.argmax(away)]
    blood = np.argwhere(rv_blood)
    end = blood[np.argmin(np.linalg.norm(blood - start, axis=1))]
    grid = np.argwhere(data == 2)
    t = np.clip((grid - start) @ (end - start) / float((end - start) @ (end - start)), 0.0, 1.0)
    channel = grid[np.linalg.norm(grid - (start + t[:, None] * (end - start)), axis=1) <= 1.0]
    data[tuple(channel.T)] = 0
    assert (ndi.binary_dilation(data == 4) & (data == 0)).any()  # the blood now touches the background
    surf, info = segment_surface(LabelImage(data, img.affine, "gap"), size=2.0)
    assert any("touching a blood pool away from the valves" in n for n in info.notes)
    codes = np.asarray(surf.codes)
    assert contact_loops(surf.points, surf.faces, np.isin(codes, [0, 1]), codes == 2) == []
