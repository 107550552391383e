"""The Mesh type, label mappings, topology and mesh checks (including the CLI check/info)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from otrbm.cli.main import main
from otrbm.errors import LabelError, MeshError
from otrbm.mesh import Mesh, parse_label_map
from otrbm.mesh.checks import check_mesh, clean_mesh, validate
from otrbm.mesh.topology import boundary_faces, face_components, interior_face_pairs, tet_components
from otrbm.meshing.shapes import box, ellipsoidal_shell


def test_box_is_valid_and_closed():
    m = box(4, 2.0)
    assert m.n_points == 125 and m.n_tets == 6 * 64
    assert np.isclose(m.volume(), 8.0)
    assert (m.tet_volumes() > 0).all()
    faces, owner = boundary_faces(m.tets, m.n_points)
    assert len(faces) == 6 * 2 * 16
    # outward orientation: the face normal points away from the owning tet's centroid
    p = m.points
    n = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    out = p[faces].mean(axis=1) - p[m.tets[owner]].mean(axis=1)
    assert (np.einsum("ij,ij->i", n, out) > 0).all()
    # every interior face shared by exactly two tets: 4M = boundary + 2 * interior
    f_int, pairs = interior_face_pairs(m.tets, m.n_points)
    assert 4 * m.n_tets == len(faces) + 2 * len(f_int)
    assert face_components(faces, m.n_points)[0] == 1


def test_shell_tags_and_areas():
    m = ellipsoidal_shell(2, 8, 16)
    assert m.tag_names()[:2] == ["lv_endo", "epi"]
    assert m.face_areas(m.faces_of("epi")).sum() > m.face_areas(m.faces_of("lv_endo")).sum()
    assert check_mesh(m)[1].ok


def test_parse_label_map_strings_and_toml(tmp_path):
    assert parse_label_map("lv_endo=1,rv_endo=3+4,epi=EPI") == {"lv_endo": [1], "rv_endo": [3, 4], "epi": ["EPI"]}
    f = tmp_path / "labels.toml"
    f.write_text('[labels]\nlv_endo = 1\nrv_endo = [3, "RV"]\n')
    assert parse_label_map(f) == {"lv_endo": [1], "rv_endo": [3, "RV"]}
    with pytest.raises(LabelError, match="unknown target tag"):
        parse_label_map("lv_endoo=1")
    with pytest.raises(LabelError, match="no '='"):
        parse_label_map("lv_endo")
    bad = tmp_path / "bad.toml"
    bad.write_text("labels = [")
    with pytest.raises(LabelError, match="not valid TOML"):
        parse_label_map(bad)


def test_relabel_by_number_and_name_merges_tags():
    m = box(3)  # tags x0..z1 with numbers 10..15
    n_x0 = m.face_mask("x0").sum()
    r = m.relabel({"lv_endo": ["x0"], "epi": [m.tags["y0"], "y1"]})
    assert r.tags["lv_endo"] == 1 and r.tags["epi"] == 3
    assert r.face_mask("lv_endo").sum() == n_x0
    assert r.face_mask("epi").sum() == 2 * n_x0
    assert "x0" not in r.tags and "z1" in r.tags
    assert len(set(r.tags.values())) == len(r.tags)
    with pytest.raises(LabelError, match="tag 'nope' is not in the mesh"):
        m.relabel({"lv_endo": ["nope"]})
    with pytest.raises(LabelError, match="tag 99 is not in the mesh"):
        m.relabel({"lv_endo": [99]})


def test_missing_tag_message_names_it_and_the_fix():
    m = box(2)
    with pytest.raises(LabelError, match="rv_endo.*--labels rv_endo="):
        m.require("x0", "rv_endo")
    with pytest.raises(LabelError, match="tag 'mv' is missing"):
        m.nodes("mv")


def test_missing_tag_message_lists_empty_tags_apart():
    m = box(2)
    m.tags["hollow"] = 40  # a named group without faces
    m.point_sets["nothing"] = np.zeros(0, np.int64)
    m.point_sets["corner"] = np.array([0])
    for call in (lambda: m.require("lv_endo"), lambda: m.nodes("lv_endo"), lambda: check_mesh(m, ["lv_endo"])[1]
                 .raise_if_unusable()):
        with pytest.raises((LabelError, MeshError)) as err:
            call()
        text = str(err.value)
        present = text[text.index("the mesh has"):text.index("(empty:")]
        assert "x0 #10" in present and "corner (point set #" in present, text
        assert "hollow" not in present and "nothing" not in present, text
        assert "(empty: hollow, nothing)" in text


def test_relabel_numbers_select_point_sets_as_the_files_number_them():
    from otrbm.mesh.interop import point_set_numbers

    m = box(2)  # faces x0..z1 = 10..15
    m.point_sets.update(tag_41=np.array([0]), tag_42=np.array([1]), tag_8=np.array([2]), APEX=np.array([3]))
    numbers = point_set_numbers(m)
    assert numbers["tag_41"] == 41 and numbers["tag_42"] == 42 and numbers["tag_8"] == 8  # the file's numbers
    assert numbers["APEX"] not in {8, 41, 42, *m.tags.values()}
    r = m.relabel(parse_label_map("lv_apex=41,rv_apex=8,lv_endo=10"))
    assert r.point_sets["lv_apex"].tolist() == [0] and r.point_sets["rv_apex"].tolist() == [2]
    assert "tag_41" not in r.point_sets and r.point_sets["tag_42"].tolist() == [1]
    assert r.tags["lv_endo"] == 1 and r.tags["x1"] == 11  # unmapped tags keep their numbers
    r = m.relabel(parse_label_map(f"lv_apex={numbers['APEX']}"))  # a named set by its number
    assert r.point_sets["lv_apex"].tolist() == [3]
    # a face tag and a point set of one name are one tag: its number selects both
    m.point_sets["x0"] = np.array([7])
    r = m.relabel({"lv_endo": [10]})
    assert r.point_sets["lv_endo"].tolist() == [7] and r.face_mask("lv_endo").sum() == m.face_mask("x0").sum()


def test_relabel_refuses_a_source_sent_to_two_targets_and_empty_sources():
    m = box(2)
    m.point_sets["tag_41"] = np.array([0])
    m.tags["hollow"] = 40
    with pytest.raises(LabelError, match=r"sends tag 10 \('x0'\) to both lv_endo and epi\. Fix: map each"):
        m.relabel({"lv_endo": ["x0"], "epi": [10]})
    with pytest.raises(LabelError, match=r"sends tag 'tag_41' \(point set #41\) to both lv_apex and rv_apex"):
        m.relabel({"lv_apex": [41], "rv_apex": ["tag_41"]})
    with pytest.raises(LabelError, match=r"lv_endo=hollow: tag 'hollow' is empty \(no faces or nodes\)"):
        m.relabel({"lv_endo": ["hollow"]})
    with pytest.raises(LabelError, match=r"tag 99 is not in the mesh.*tag_41 \(point set #41\).*\(empty: hollow\)"):
        m.relabel({"lv_endo": [99]})
    r = m.relabel({"lv_endo": ["x0", 10]})  # the same tag twice for one target is fine
    assert r.face_mask("lv_endo").sum() == m.face_mask("x0").sum()


def test_relabel_swaps_point_sets():
    m = box(2)
    m.point_sets.update(lv_apex=np.array([0]), rv_apex=np.array([1]))
    r = m.relabel({"lv_apex": ["rv_apex"], "rv_apex": ["lv_apex"]})
    assert r.point_sets["lv_apex"].tolist() == [1] and r.point_sets["rv_apex"].tolist() == [0]


def test_parse_label_map_refuses_a_target_twice_and_bad_numbers(tmp_path):
    with pytest.raises(LabelError, match=r"gives 'lv_endo' twice \(lv_endo=1 and lv_endo=2\).*lv_endo=1\+2"):
        parse_label_map("lv_endo=1,lv_endo=2")
    f = tmp_path / "l.toml"
    f.write_text("[labels]\nlv_apex = 41\nrv_apex = [42, \"tag_8\"]\n")
    assert parse_label_map(f) == {"lv_apex": [41], "rv_apex": [42, "tag_8"]}
    for bad in ("41.5", "true"):
        f.write_text(f"[labels]\nlv_apex = {bad}\n")
        with pytest.raises(LabelError, match="a source tag is a number or a name"):
            parse_label_map(f)


def test_inverted_tets_are_fixed_and_reported():
    m = box(3)
    m.tets[:5, [2, 3]] = m.tets[:5, [3, 2]]
    fixed, rep = check_mesh(m)
    assert rep.ok
    (issue,) = [i for i in rep.issues if i.code == "inverted"]
    assert issue.severity == "fixed" and issue.count == 5 and "re-oriented" in issue.message
    assert (fixed.tet_volumes() > 0).all()
    assert (m.tet_volumes() < 0).sum() == 5  # input untouched


def _codes(mesh, **kw):
    return {i.code: i for i in check_mesh(mesh, **kw)[1].issues}


def test_degenerate_tet_is_an_error_with_location():
    m = box(2)
    m.tets[0] = [0, 1, 2, 2]
    issue = _codes(m)["degenerate"]
    assert issue.severity == "error" and issue.count == 1 and "e.g. tet 0 at (" in issue.message
    flat = box(2)
    flat.points[flat.tets[3]] = flat.points[flat.tets[3]] * [1, 1, 0] + [0, 0, 0.5]  # squash one tet's nodes
    assert "degenerate" in _codes(flat)


def test_nan_coordinates():
    m = box(2)
    m.points[4, 1] = np.nan
    issue = _codes(m)["nan_coordinates"]
    assert "node 4" in issue.message and issue.count == 1
    with pytest.raises(MeshError, match="NaN"):
        validate(m)


def test_duplicate_and_unreferenced_nodes_and_clean():
    m = box(2)
    k = m.n_points
    # duplicate node k of node 0, used by one tet instead of 0; plus a loose node
    m.points = np.vstack([m.points, m.points[0], [[9.0, 9.0, 9.0]]])
    t0 = np.flatnonzero((m.tets == 0).any(axis=1))[0]
    m.tets[t0][m.tets[t0] == 0] = k
    codes = _codes(m)
    assert codes["duplicate_nodes"].count == 1 and f"nodes 0 and {k}" in codes["duplicate_nodes"].message
    assert codes["unreferenced"].count == 1 and "node 28" in codes["unreferenced"].message
    clean, counts = clean_mesh(m)
    assert counts == {"merged": 1, "removed": 1}
    assert check_mesh(clean)[1].ok and clean.n_points == 27


def test_components_orphan_faces_and_required_tags():
    a, b = box(2), box(2, origin=(3.0, 0, 0))
    two = Mesh(np.vstack([a.points, b.points]), np.vstack([a.tets, b.tets + a.n_points]))
    assert tet_components(two.tets, two.n_points)[0] == 2
    assert _codes(two)["components"].count == 2
    m = box(2)
    m.add_tag("lv_endo", np.array([[0, 13, 26]]))  # not a face of any tet
    codes = _codes(m, required_tags=["lv_endo", "rv_endo"])
    assert codes["orphan_faces"].count == 1
    assert codes["missing_tag"].count == 1 and "rv_endo" in codes["missing_tag"].message


def test_cli_info_json_and_check_exit_codes(capsys, tmp_path):
    assert main(["info", "builtin:shell", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["nodes"] == 2720 and info["tags"]["lv_endo"]["faces"] == 1024
    assert 0 < info["edge_length_mm"]["min"] < info["edge_length_mm"]["max"]
    assert main(["check", "builtin:shell"]) == 0
    assert main(["check", "builtin:shell", "--require", "fibers"]) == 1
    out = capsys.readouterr().out
    assert "rv_endo" in out
    assert main(["info", "builtin:nothing"]) == 2
    assert "unknown built-in" in capsys.readouterr().err
    assert main(["check", "builtin:shell", "--quiet"]) == 0
    assert capsys.readouterr().out == ""


def test_uniform_refinement_is_conforming_and_keeps_tags():
    from otrbm.mesh.refine import refine_uniform

    m = ellipsoidal_shell(2, 6, 12)
    r = refine_uniform(m)
    assert r.n_tets == 8 * m.n_tets
    assert np.isclose(r.volume(), m.volume())  # midpoints of straight edges: same polyhedron
    assert (r.tet_volumes() > 0).all()
    fixed, rep = check_mesh(r, required_tags=["lv_endo", "epi"])
    assert rep.ok, str(rep)
    faces, _ = boundary_faces(r.tets, r.n_points)
    assert len(faces) == 4 * len(boundary_faces(m.tets, m.n_points)[0]) == r.n_faces
    for name in m.tags:
        assert r.face_mask(name).sum() == 4 * m.face_mask(name).sum()
        assert np.isclose(r.face_areas(r.faces_of(name)).sum(), m.face_areas(m.faces_of(name)).sum())
    s = r.point_data["transmural_coordinate"]
    assert s.min() == 0 and s.max() == 1 and r.n_points > m.n_points


def test_tet_faces_index_matches_find_faces_and_boundary_faces():
    from conftest import shared_heart
    from otrbm.mesh.topology import TetFaces, boundary_faces, find_faces, interior_face_pairs, row_keys

    m = shared_heart(3.0)
    index = TetFaces(m.tets, m.n_points)
    inner, pairs = interior_face_pairs(m.tets, m.n_points)  # shared by two tets: the lower one is returned
    query = np.vstack([m.faces, m.faces[:, ::-1], inner[:500], [[0, 1, 2]]])  # reversed faces match; a non-face not
    assert np.array_equal(index.find(inner[:500]), pairs[:500].min(axis=1))
    assert np.array_equal(np.sort(index.keys), np.sort(row_keys(index.faces, m.n_points)))
    assert np.array_equal(index.find(query), find_faces(m.tets, query, m.n_points))
    assert index.find(query)[-1] == -1 or set(query[-1]) <= set(m.tets[index.find(query)[-1]])
    faces, owner = index.boundary()
    ref_faces, ref_owner = boundary_faces(m.tets, m.n_points)
    assert np.array_equal(faces, ref_faces) and np.array_equal(owner, ref_owner)
    # untagged boundary faces, against a set of sorted triples (tags given reversed, twice, or not at all)
    tagged = np.vstack([m.faces[::3, ::-1], m.faces[::6], inner[:50]])
    seen = {tuple(sorted(f)) for f in tagged.tolist()}
    assert index.untagged(tagged) == sum(tuple(sorted(f)) not in seen for f in ref_faces.tolist()) > 0
    assert index.untagged(m.faces[:0]) == len(ref_faces)


def test_face_lookups_past_the_positional_key_range():
    """Past n³ ≥ 2⁶² (meshes of more than 1.66 M nodes) face keys are ranks: lookups must key query and
    reference together (they used to be numbered apart, and found the wrong tets)."""
    from conftest import shared_heart
    from otrbm.mesh.topology import TetFaces, boundary_faces, find_faces, match_rows

    m = shared_heart(3.0)
    big = 2_000_000  # an upper bound of the node numbers, as a mesh of 2 M nodes would give
    query = np.vstack([m.faces[::-1, ::-1], [[0, 1, 2]]])
    for n in (m.n_points, big):
        index = TetFaces(m.tets, n)
        owner = index.find(query)
        assert np.array_equal(owner, find_faces(m.tets, query, n))
        assert np.array_equal(owner, TetFaces(m.tets, m.n_points).find(query))
        assert all(set(f) <= set(m.tets[o]) for f, o in zip(query[:-1], owner[:-1]))
        assert np.array_equal(index.boundary()[0], boundary_faces(m.tets, n)[0])
        assert index.untagged(m.faces[5:]) == 5
        assert np.array_equal(match_rows(m.faces[::-1], m.faces, n), np.arange(m.n_faces)[::-1])
