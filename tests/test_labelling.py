"""Semi-automatic labelling (otrbm.meshing.labelling, ``otrbm label``).

The labelled meshes of otrbm (built-in heart, biv-me imports) are stripped of their
tags and labelled again; the fraction of boundary faces that get their original
tag is printed (``pytest -s``) and must be >= 98 %; the apices must be those of
``add_apices`` on the original labels.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import DATA  # noqa: E402  (../shared/data)
from otrbm.cli.cmd_label import label_file
from otrbm.cli.main import main
from otrbm.errors import LabelError, MeshError, MeshFormatError, ParameterError
from otrbm.io import read_mesh, write_mesh
from otrbm.mesh.core import Mesh
from otrbm.mesh.tags import CANONICAL_TAGS
from otrbm.mesh.topology import match_rows
from otrbm.meshing.labelling import WALL_TAGS, LabelReport, Opening, label_faces, label_mesh, name_valves
from otrbm.meshing.landmarks import add_apices, lv_apex_candidates, read_landmarks
from otrbm.meshing.openings import close_openings
from otrbm.meshing.raycast import ray_hits
from otrbm.meshing.surface_graph import min_cut
from otrbm.meshing.tetmesh import orient_surface

BIVME = DATA / "biv-me"
MODEL = BIVME / "model"
HEART_SIZE = 2.5  # mm
BIVME_SIZE = 2.5  # mm
VALVES = ("mv", "av", "tv", "pv")

needs_data = pytest.mark.skipif(
    not (MODEL / "subdivision_matrix_sparse.mat").is_file(),
    reason=f"biv-me data not available at {BIVME} (expected ../shared/data beside the repository)",
)


@functools.cache
def heart() -> Mesh:
    from otrbm.meshing.heart import generate_heart

    return generate_heart(size=HEART_SIZE)


@functools.cache
def bivme(rel: str) -> Mesh:
    from otrbm.meshing.bivme import import_bivme

    return import_bivme(BIVME / rel, model_dir=MODEL, size=BIVME_SIZE, min_across=0)


def bare(mesh: Mesh) -> Mesh:
    """The same points and tets, no tags."""
    return Mesh(points=mesh.points.copy(), tets=mesh.tets.copy())


def tag_names(mesh: Mesh) -> np.ndarray:
    name_of = {v: k for k, v in mesh.tags.items()}
    return np.array([name_of[int(t)] for t in mesh.face_tags])


def agreement(original: Mesh, labelled: Mesh) -> tuple[float, dict]:
    """Fraction of the original boundary faces with the same tag in ``labelled`` (same nodes), and the confusions."""
    idx = match_rows(original.faces, labelled.faces, original.n_points)
    assert (idx >= 0).all() and len(idx) == labelled.n_faces
    a, b = tag_names(original), tag_names(labelled)[idx]
    wrong = a != b
    pairs, counts = np.unique(np.stack([a[wrong], b[wrong]], axis=1), axis=0, return_counts=True) if wrong.any() \
        else (np.zeros((0, 2)), np.zeros(0))
    return float(1.0 - wrong.mean()), {f"{p[0]}->{p[1]}": int(c) for p, c in zip(pairs, counts)}


def surface_of(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boundary surface (points, triangles, tag names) with only the used points."""
    used, inv = np.unique(mesh.faces, return_inverse=True)
    return mesh.points[used], inv.reshape(-1, 3), tag_names(mesh)


def save_surface(path: Path, points: np.ndarray, triangles: np.ndarray) -> None:
    import pyvista as pv

    cells = np.hstack([np.full((len(triangles), 1), 3), triangles]).ravel()
    pv.PolyData(points, cells).save(str(path))


# ----------------------------------------------------------------------------- building blocks
def test_ray_hits_match_brute_force():
    rng = np.random.default_rng(1)
    from otrbm.meshing.shapes import ellipsoidal_shell

    m = ellipsoidal_shell()
    faces = m.faces
    o = rng.uniform(m.points.min(axis=0), m.points.max(axis=0), (300, 3))
    d = rng.normal(size=(300, 3))
    hit, t = ray_hits(m.points, faces, o, d)
    # brute force: every ray against every triangle
    p = m.points[faces]
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    h = np.cross(dn[:, None, :], e2[None])
    det = np.einsum("tj,rtj->rt", e1, h)
    s = o[:, None, :] - p[None, :, 0]
    u = np.einsum("rtj,rtj->rt", s, h) / det
    q = np.cross(s, e1[None])
    v = np.einsum("rj,rtj->rt", dn, q) / det
    tt = np.einsum("tj,rtj->rt", e2, q) / det
    ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (tt > 0)
    best = np.where(ok, tt, np.inf)
    ref_t = best.min(axis=1)
    ref_hit = np.where(np.isfinite(ref_t), best.argmin(axis=1), -1)
    assert (hit >= 0).sum() > 100 and (hit < 0).sum() > 10
    assert np.array_equal(hit, ref_hit)
    assert np.allclose(t[hit >= 0], ref_t[hit >= 0])


def test_min_cut_small_graph():
    # a chain 0-1-2-3: 0 wants the source, 3 the sink, the weak link 1-2 is cut
    side = min_cut(np.array([5.0, 0, 0, 0]), np.array([0, 0, 0, 5.0]), np.array([0, 1, 2]), np.array([1, 2, 3]),
                   np.array([3.0, 1.0, 3.0]))
    assert side.tolist() == [True, True, False, False]
    # a node whose neighbours disagree with it strongly follows them
    side = min_cut(np.array([1.0, 0, 1.0]), np.array([0, 0.5, 0]), np.array([0, 1]), np.array([1, 2]),
                   np.array([2.0, 2.0]))
    assert side.all()


def test_read_landmarks(tmp_path):
    f = tmp_path / "landmarks.toml"
    f.write_text("[landmarks]\nmv = [1, 2, 3]\nlv_apex = [0.5, 0, -60]\n")
    marks = read_landmarks(f)
    assert set(marks) == {"mv", "lv_apex"} and np.allclose(marks["mv"], [1, 2, 3])
    f.write_text("[landmarks]\nmitral = [1, 2, 3]\n")
    with pytest.raises(ParameterError, match="unknown landmark name.*mitral"):
        read_landmarks(f)
    f.write_text("[landmarks]\nmv = [1, 2]\n")
    with pytest.raises(ParameterError, match="mv .* not three finite numbers"):
        read_landmarks(f)
    with pytest.raises(ParameterError, match="does not exist"):
        read_landmarks(tmp_path / "missing.toml")


# ----------------------------------------------------------------------------- relabelling
def check_relabel(name: str, original: Mesh) -> Mesh:
    report = LabelReport()
    t0 = time.perf_counter()
    out = label_mesh(bare(original), report=report)
    seconds = time.perf_counter() - t0
    frac, confusions = agreement(original, out)
    print(f"\n{name}: {original.n_faces} boundary faces, {100 * frac:.2f} % relabelled with their original tag "
          f"in {seconds:.2f} s; wrong: {confusions or 'none'}")
    for line in report.lines():
        print("   ", line)
    assert frac >= 0.98, (name, frac, confusions)
    ref = add_apices(original.copy())
    for apex in ("lv_apex", "rv_apex"):
        assert np.array_equal(out.point_sets[apex], ref.point_sets[apex]), apex
        assert np.array_equal(out.point_sets[apex], original.point_sets[apex]), apex
    assert set(out.tags) == set(WALL_TAGS) and all(out.tags[t] == CANONICAL_TAGS[t] for t in WALL_TAGS)
    assert np.array_equal(out.tets, original.tets) and np.array_equal(out.points, original.points)
    return out


def test_relabel_builtin_heart():
    check_relabel(f"built-in heart {HEART_SIZE} mm", heart())


@needs_data
@pytest.mark.parametrize("rel", ["model/model.txt", "fits/patient1_model_frame_000.txt"])
def test_relabel_bivme(rel):
    check_relabel(f"biv-me {rel} {BIVME_SIZE} mm", bivme(rel))


def test_inverted_tets_and_existing_tags_are_ignored():
    m = heart()
    scrambled = m.copy()
    flip = np.arange(m.n_tets) % 3 == 0
    scrambled.tets[flip] = scrambled.tets[flip][:, [1, 0, 2, 3]]
    scrambled.face_tags[:] = CANONICAL_TAGS["epi"]  # wrong tags: ignored
    out = label_mesh(scrambled)
    assert agreement(m, out)[0] >= 0.98
    assert (out.tet_volumes() > 0).all()


# ----------------------------------------------------------------------------- surfaces
def test_label_closed_surface_stl(tmp_path):
    m = heart()
    points, triangles, names = surface_of(m)
    stl = tmp_path / "heart.stl"
    save_surface(stl, points, triangles)
    out_path = tmp_path / "heart_labelled.vtu"
    out = label_file(stl, out_path, size=3.0)
    assert out_path.is_file()
    back = read_mesh(out_path)
    assert set(WALL_TAGS) <= set(back.tags) and {"lv_apex", "rv_apex"} <= set(back.point_sets)
    back.require(*WALL_TAGS, "lv_apex", "rv_apex")
    # the remeshed boundary: each face's tag vs the tag of the nearest original face
    c_new = out.points[out.faces].mean(axis=1)
    _, near = cKDTree(m.points[m.faces].mean(axis=1)).query(c_new)
    frac = float(np.mean(tag_names(out) == names[near]))
    # the labels on the surface itself (before meshing)
    code = label_faces(points, orient_surface(points, triangles))
    frac_surface = float(np.mean(np.array(WALL_TAGS)[code] == names))
    print(f"\nSTL surface of the heart: {100 * frac_surface:.2f} % of surface triangles and {100 * frac:.2f} % of the "
          f"tet-mesh boundary faces (nearest original face) got their original tag; {out}")
    assert frac_surface >= 0.98 and frac >= 0.97


@needs_data
def test_label_valve_open_surface_vtp(tmp_path):
    """biv-me wall without its four rim bands: the holes are closed by rim strips, then labelled."""
    m = bivme("model/model.txt")
    points, triangles, names = surface_of(m)
    keep = ~np.isin(names, VALVES)
    used, inv = np.unique(triangles[keep], return_inverse=True)
    p, t, kept_names = points[used], inv.reshape(-1, 3), names[keep]
    closed, rim = close_openings(p, t)
    assert rim.sum() > 0 and not rim[: len(t)].any() and rim[len(t):].all()
    code = label_faces(p, orient_surface(p, closed), rims=rim)
    got = np.array(WALL_TAGS)[code]
    frac = float(np.mean(got[: len(t)] == kept_names))
    counts = {v: int((got[len(t):] == v).sum()) for v in VALVES}
    print(f"\nvalve-open biv-me template: {100 * frac:.2f} % of wall faces relabelled; rim strips {counts}")
    assert frac >= 0.98 and all(counts.values()) and set(got[len(t):]) <= set(VALVES)
    # the whole path through the CLI
    vtp = tmp_path / "open.vtp"
    save_surface(vtp, p, t)
    out = tmp_path / "open_labelled.vtu"
    assert main(["label", str(vtp), "-o", str(out), "--size", "3", "-q"]) == 0
    read_mesh(out).require(*WALL_TAGS, "lv_apex", "rv_apex")


# ----------------------------------------------------------------------------- landmarks
def test_landmarks_override_cavities_valves_and_apex(tmp_path):
    m = heart()
    lv_point = m.points[m.nodes("rv_endo")[0]]  # deliberately swapped
    rv_point = m.points[m.nodes("lv_endo")[0]]
    out = label_mesh(bare(m), {"lv": lv_point, "rv": rv_point})
    a, b = tag_names(m), tag_names(out)[match_rows(m.faces, out.faces, m.n_points)]
    assert np.mean(b[a == "rv_endo"] == "lv_endo") > 0.98 and np.mean(b[a == "lv_endo"] == "rv_endo") > 0.98

    # valve landmarks at the other valve of the ventricle swap the names (also via a TOML file)
    av_c = m.points[m.nodes("av")].mean(axis=0)
    mv_c = m.points[m.nodes("mv")].mean(axis=0)
    f = tmp_path / "landmarks.toml"
    f.write_text(f"[landmarks]\nmv = {av_c.tolist()}\nav = {mv_c.tolist()}\n")
    out = label_mesh(bare(m), f)
    b = tag_names(out)[match_rows(m.faces, out.faces, m.n_points)]
    assert np.mean(b[a == "av"] == "mv") > 0.98 and np.mean(b[a == "mv"] == "av") > 0.9
    assert np.mean(b[a == "lv_endo"] == "lv_endo") > 0.98  # cavities from the valve landmarks agree

    # one landmark: the nearest opening takes it, the other opening the other name
    out = label_mesh(bare(m), {"tv": m.points[m.nodes("pv")].mean(axis=0)})
    b = tag_names(out)[match_rows(m.faces, out.faces, m.n_points)]
    assert np.mean(b[a == "pv"] == "tv") > 0.98

    # apex landmark: the nearest LV epicardial node
    node = int(lv_apex_candidates(m)[10])
    out = label_mesh(bare(m), {"lv_apex": m.points[node] + 0.01})
    assert out.point_sets["lv_apex"].tolist() == [node]

    with pytest.raises(LabelError, match="landmark tv .* nearest to an opening of the LV"):
        label_mesh(bare(m), {"lv": rv_point, "tv": mv_c})  # rv_point is on the LV endocardium
    with pytest.raises(LabelError, match="valve landmarks disagree on which cavity is the LV"):
        label_mesh(bare(m), {"mv": mv_c, "tv": mv_c + 1.0})
    with pytest.raises(LabelError, match="pick the same opening"):
        label_mesh(bare(m), {"mv": mv_c, "av": mv_c})
    with pytest.raises(LabelError, match="both nearest to the same cavity"):
        label_mesh(bare(m), {"lv": lv_point, "rv": lv_point})


def test_valve_count_and_perimeter_ambiguity_are_errors():
    def opening(cavity, centre, normal, length):
        c, nrm = np.asarray(centre, float), np.asarray(normal, float) / np.linalg.norm(normal)
        return Opening(cavity=cavity, length=length, centre=c, normal=nrm, radius=length / (2 * np.pi),
                       nodes=np.zeros(0, dtype=np.int64))

    pts, cen = np.zeros((1, 3)), np.zeros((0, 3))
    lv = [opening(0, [0, 0, 0], [0, 0, 1], 110.0), opening(0, [10, 10, 15], [0.3, 0, 1], 50.0)]
    rv = [opening(1, [30, 0, 0], [0, 0, 1], 120.0), opening(1, [20, 30, 25], [-0.4, 0, 1], 55.0)]
    names = name_valves(lv + rv, pts, cen, {}, LabelReport())
    assert [names[i] for i in range(4)] == ["mv", "av", "tv", "pv"]
    # two coplanar pieces of one valve plane are one valve
    split = [opening(1, [30, 0, 0], [0, 0, 1], 80.0), opening(1, [40, -5, 0.5], [0, 0.05, 1], 30.0)]
    names = name_valves(lv + split + rv[1:], pts, cen, {}, LabelReport())
    assert [names[i] for i in range(2, 5)] == ["tv", "tv", "pv"]
    extra = opening(1, [0, -30, -40], [1, 0, 0], 20.0)  # a fifth opening, not in a valve plane
    with pytest.raises(LabelError, match=r"RV cavity has 3 valve opening\(s\), expected 2 \(tv and pv\).*"
                       r"give landmarks tv = \[x, y, z\] and pv"):
        name_valves(lv + rv + [extra], pts, cen, {}, LabelReport())
    # a short loop beside the two valves is a hole in the wall (a quarter of the shorter valve's perimeter
    # or less): its faces are the RV endocardium, and the report says where it is
    hole = opening(1, [0, -30, -40], [1, 0, 0], 12.0)
    report = LabelReport()
    names = name_valves(lv + rv + [hole], pts, cen, {}, report)
    assert [names[i] for i in range(5)] == ["mv", "av", "tv", "pv", "rv_endo"]
    assert len(report.holes["rv"]) == 1 and report.holes["rv"][0][0] == 12.0
    assert any(line.startswith("holes in the RV wall") and "12 mm at (0, -30, -40)" in line
               for line in report.lines())
    same = [opening(0, [0, 0, 0], [0, 0, 1], 60.0), opening(0, [10, 10, 15], [0.3, 0, 1], 58.0)]
    with pytest.raises(LabelError, match="cannot tell mv from av: .* similar perimeters"):
        name_valves(same + rv, pts, cen, {}, LabelReport())


# ----------------------------------------------------------------------------- bad input
def assert_nothing_written(folder: Path, out: Path) -> None:
    assert not out.exists()
    assert not [p for p in folder.iterdir() if p.name.startswith(f".{out.name}")]  # no temporary file left


def test_unknown_file_type(tmp_path, capsys):
    src = tmp_path / "heart.ply"
    src.write_text("ply\n")
    out = tmp_path / "out.vtu"
    with pytest.raises(MeshFormatError, match=r"unknown file type '\.ply'.*Fix"):
        label_file(src, out)
    assert main(["label", str(src), "-o", str(out)]) == 2
    assert "unknown file type" in capsys.readouterr().err
    assert_nothing_written(tmp_path, out)
    # an unknown output type fails before any work
    with pytest.raises(MeshFormatError, match="unknown mesh format"):
        label_file(src, tmp_path / "out.xyz")


def test_surface_with_extra_hole(tmp_path, capsys):
    m = heart()
    points, triangles, names = surface_of(m)
    # remove the fan of triangles around one epicardial node: a small hole in the epicardium
    node = triangles[names == "epi"][0, 0]
    around = np.flatnonzero((triangles == node).any(axis=1))
    assert 3 <= len(around) <= 10
    holed = np.delete(triangles, around, axis=0)
    src = tmp_path / "holed.stl"
    save_surface(src, points, holed)
    out = tmp_path / "holed.vtu"
    with pytest.raises(MeshError, match=r"1 hole\(s\); 1 of them are not valve openings.*Fix: close the hole"):
        label_file(src, out)
    assert main(["label", str(src), "-o", str(out)]) == 1  # exit 1: the mesh (surface) is unusable
    assert "not valve openings" in capsys.readouterr().err
    assert_nothing_written(tmp_path, out)


def test_surface_with_non_manifold_edge(tmp_path):
    m = heart()
    points, triangles, _ = surface_of(m)
    a, b = triangles[0, 0], triangles[0, 1]
    fin_tip = points[[a, b]].mean(axis=0) + 5.0 * (points[triangles[0, 2]] - points[a])
    pts = np.vstack([points, fin_tip])
    tri = np.vstack([triangles, [a, b, len(points)]])
    src = tmp_path / "fin.vtp"
    save_surface(src, pts, tri)
    out = tmp_path / "fin.vtu"
    with pytest.raises(MeshError, match="not a manifold: edges shared by more than two triangles.*Fix"):
        label_file(src, out)
    assert_nothing_written(tmp_path, out)


def test_tet_mesh_with_non_manifold_boundary():
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [-1, -1, 0.0]])
    two_tets_sharing_an_edge = np.array([[0, 1, 2, 3], [0, 1, 4, 5]])
    with pytest.raises(MeshError, match=r"not a closed two-manifold.*a non-manifold \(4 faces\) edge"):
        label_mesh(Mesh(points=p, tets=two_tets_sharing_an_edge))


def test_one_cavity_is_an_error(tmp_path):
    from otrbm.meshing.shapes import ellipsoidal_shell

    shell = ellipsoidal_shell()  # LV-only shell
    with pytest.raises(LabelError, match=r"found 1 endocardial component\(s\).*expected 2"):
        label_mesh(bare(shell))
    src = tmp_path / "shell.vtu"
    write_mesh(bare(shell), src)
    out = tmp_path / "shell_labelled.vtu"
    assert main(["label", str(src), "-o", str(out), "-q"]) == 2
    assert_nothing_written(tmp_path, out)


def test_cli_labels_a_mesh(tmp_path, capsys):
    m = heart()
    src = tmp_path / "bare.vtu"
    write_mesh(bare(m), src)
    out = tmp_path / "labelled.msh"
    assert main(["label", str(src), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ray casting" in text and "thicker wall is the LV" in text and f"wrote {out}" in text
    back = read_mesh(out)
    back.require(*WALL_TAGS, "lv_apex", "rv_apex")
    assert agreement(m, back)[0] >= 0.98
    # --size is for surfaces only
    assert main(["label", str(src), "-o", str(tmp_path / "x.vtu"), "--size", "2"]) == 2
    assert not (tmp_path / "x.vtu").exists()
