"""``otrbm fibers`` checks the mesh beside the method: the same messages and errors as checking first."""

from __future__ import annotations

import io
import threading

import numpy as np
import pytest

from otrbm.cli.checked import checked_compute
from otrbm.cli.progress import Reporter
from otrbm.errors import LabelError, MeshError
from otrbm.mesh.checks import check_elements, check_mesh, check_rest
from otrbm.mesh.core import Mesh
from otrbm.meshing.shapes import box


def two_parts() -> Mesh:
    a, b = box(2), box(2, origin=(3.0, 0, 0))
    return Mesh(np.vstack([a.points, b.points]), np.vstack([a.tets, b.tets + a.n_points]))


def run(mesh, compute, tags=()):
    out = io.StringIO()
    return checked_compute(Reporter(stream=out, progress="never"), mesh, tags, compute), out.getvalue()


def test_the_split_checks_are_check_mesh():
    m = two_parts()
    m.tets[0, [2, 3]] = m.tets[0, [3, 2]]  # one inverted tet
    m.add_tag("lv_endo", np.array([[0, 13, 26]]))  # not a face of any tet
    full, rep = check_mesh(m, ["lv_endo", "rv_endo"])
    fixed, first, volume = check_elements(m)
    rest = check_rest(fixed, ["lv_endo", "rv_endo"], volume)
    assert [i.code for i in rep.issues] == [i.code for i in first.issues + rest.issues]
    assert {"inverted", "components", "orphan_faces", "missing_tag"} <= {i.code for i in rep.issues}
    assert np.array_equal(full.tets, fixed.tets)


def test_a_check_error_wins_over_the_methods_failure():
    def fails(mesh):
        raise RuntimeError("the solve did not converge")

    with pytest.raises(MeshError, match="2 disconnected parts"):
        run(two_parts(), fails)
    with pytest.raises(RuntimeError, match="did not converge"):  # a mesh without findings: the method's error
        run(box(2), fails)


def test_the_method_gets_the_oriented_mesh_and_the_checks_run_beside_it():
    m = box(2)
    m.tets[0, [2, 3]] = m.tets[0, [3, 2]]
    seen = {}

    def compute(mesh):
        seen["threads"] = {t.name.split("_")[0] for t in threading.enumerate()}
        seen["tet"] = mesh.tets[0].copy()
        return "result"

    (checked, result), text = run(m, compute, tags=["x0"])
    assert result == "result" and np.array_equal(seen["tet"], box(2).tets[0])  # re-oriented before the method
    assert np.array_equal(checked.tets[0], seen["tet"])
    assert "otrbm-check" in seen["threads"]
    assert "warning: 1 inverted tetrahedra" in text


def test_element_errors_stop_before_the_method_and_tag_errors_after_it():
    m = box(2)
    m.tets[0, 1] = m.tets[0, 0]  # a node given twice: degenerate
    called = []
    with pytest.raises(MeshError, match="degenerate"):
        run(m, called.append)
    assert called == []
    with pytest.raises(LabelError, match="rv_endo"):
        run(box(2), called.append, tags=["rv_endo"])
    assert len(called) == 1
