"""Holes through the wall and the genus of a boundary (otrbm.mesh.wall_holes), and the check that reports them."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from conftest import shared_heart
from otrbm.mesh.checks import check_mesh
from otrbm.mesh.wall_holes import contact_loops, genus, wall_holes


def _torus(nu: int = 24, nv: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A triangulated torus: ``(points, faces, u and v index of each face)``; node ``(i, j)`` is ``i · nv + j``."""
    u, v = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = 2 * np.pi * u / nu, 2 * np.pi * v / nv
    pts = np.stack([(3 + np.cos(b)) * np.cos(a), (3 + np.cos(b)) * np.sin(a), np.sin(b)], axis=-1).reshape(-1, 3)

    def node(i, j):
        return (i % nu) * nv + (j % nv)

    i, j = u.ravel(), v.ravel()
    faces = np.concatenate([np.stack([node(i, j), node(i + 1, j), node(i + 1, j + 1)], axis=1),
                            np.stack([node(i, j), node(i + 1, j + 1), node(i, j + 1)], axis=1)])
    return pts, faces, np.concatenate([i, i]), np.concatenate([j, j])


def test_genus_of_a_tetrahedron_and_a_torus():
    assert genus(np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [0, 2, 3]])) == 0
    assert genus(_torus()[1]) == 1


def test_contact_loops_are_the_closed_ones_only():
    pts, faces, u, v = _torus()
    a, b = u < 12, u >= 12
    assert len(contact_loops(pts, faces, a, b)) == 2  # the two meridians where the halves meet (u = 0 and 12)
    a = (u < 12) & ~((u >= 10) & (u < 12))  # a band of a third tag between them at u = 10-12: one loop left
    loops = contact_loops(pts, faces, a, b)
    assert len(loops) == 1 and sorted(loops[0]) == list(range(12))  # the meridian u = 0 (nodes 0-11)
    # a patch of the third tag across that meridian too: the contact left is an open piece, not a hole
    patch = np.isin(u, [23, 0]) & (v < 3)
    assert contact_loops(pts, faces, a & ~patch, b & ~patch) == []


def _holed_heart():
    """The built-in heart (3 mm) with a disc of its epicardium, farthest from any other tag, retagged lv_endo."""
    m = shared_heart(3.0)
    centres = m.points[m.faces].mean(axis=1)
    epi = m.face_mask("epi")
    far = np.argmax(cKDTree(centres[~epi]).query(centres[epi])[0])
    disc = np.flatnonzero(epi & (np.linalg.norm(centres - centres[epi][far], axis=1) < 6.0))
    m.face_tags = m.face_tags.copy()
    m.face_tags[disc] = m.tags["lv_endo"]
    return m


def test_a_patch_of_endocardium_inside_the_epicardium_is_a_hole_through_the_wall():
    heart = shared_heart(3.0)
    assert wall_holes(heart) == [] and genus(heart.faces) == 3  # the built-in heart's boundary
    _, rep = check_mesh(heart)
    assert not any(f.code == "wall_holes" for f in rep.issues)
    m = _holed_heart()
    assert len(wall_holes(m)) == 1
    _, rep = check_mesh(m)
    found = [f for f in rep.issues if f.code == "wall_holes"]
    assert len(found) == 1 and found[0].severity == "warning" and "1 hole(s) through the wall" in found[0].message


def test_an_importer_warns_about_holes_through_the_wall(tmp_path):
    # the end of every importer (otrbm.cli.common.write_imported) says so before it writes the mesh
    import io

    from otrbm.cli.common import write_imported
    from otrbm.cli.progress import Reporter

    for holed, expected in ((False, 0), (True, 1)):
        m = _holed_heart() if holed else shared_heart(3.0)
        err = io.StringIO()
        assert write_imported(m, str(tmp_path / "heart.vtu"), Reporter(stream=err), [], quiet=True) == 0
        assert err.getvalue().count("hole(s) through the wall") == expected
        assert (tmp_path / "heart.vtu").is_file()
