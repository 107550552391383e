"""OT-RBM on the built-in biventricle: the paper's rules, measured physically, and the septal modes."""

from __future__ import annotations

import time

import numpy as np
import pytest

from otrbm.errors import LabelError
from otrbm.rules import FiberParams, compute_fibers
from otrbm.rules.ot_rbm import septal_edge_jump
from otrbm.rules.params import LongitudinalParams, SeptumParams, TrabeculaeParams
from otrbm.rules.rotation import axis_angle_deg, helix_angle, measured_angles


@pytest.fixture(scope="module")
def heart():
    return shared_heart()


@pytest.fixture(scope="module")
def result(heart):
    return shared_fibers()


def test_outputs_are_finite_unit_and_orthonormal(heart, result):
    r = result
    for name in r.POINT_FIELDS:
        a = getattr(r, name)
        assert a.shape[0] == heart.n_points and np.all(np.isfinite(a)), name
    for v in (r.fiber, r.sheet, r.normal, r.e_l, r.e_t, r.e_c):
        assert np.abs(np.linalg.norm(v, axis=1) - 1).max() < 1e-10
    assert np.abs(np.einsum("ij,ij->i", r.fiber, r.sheet)).max() < 1e-10
    assert np.abs(np.einsum("ij,ij->i", r.fiber, r.normal)).max() < 1e-10
    assert np.abs(np.einsum("ij,ij->i", r.sheet, r.normal)).max() < 1e-10
    assert np.abs(np.einsum("ij,ij->i", r.e_l, r.e_t)).max() < 1e-10
    for name in ("depth", "w", "sigma", "psi_basal", "psi_ot"):
        a = getattr(r, name)
        assert a.min() >= 0 and a.max() <= 1, name
    assert set(np.unique(r.ventricle)) == {0, 1}
    assert set(np.unique(r.region)) == {0, 1, 2, 3, 4}


def test_results_are_identical_run_to_run(heart, result):
    again = compute_fibers(heart)
    assert np.array_equal(again.fiber, result.fiber) and np.array_equal(again.sheet, result.sheet)


def test_one_thread_gives_the_same_fields_bit_for_bit(heart, result):
    from otrbm.errors import ParameterError
    from otrbm.rules.params import SolverParams

    serial = compute_fibers(heart, FiberParams(solver=SolverParams(threads=1)))
    for name, a in result.point_data().items():  # the two threads change nothing, not even the last bit
        assert np.array_equal(getattr(serial, name), a), name
    assert [s["field"] for s in serial.solves] == [s["field"] for s in result.solves]
    t0 = time.perf_counter()
    threaded = compute_fibers(heart)
    wall = time.perf_counter() - t0
    overlapping = threaded.timings["fields_lv"] + threaded.timings["fields_rv"] + threaded.timings["sigma"]
    assert threaded.timings["total"] <= wall  # the overlapping phases are not summed into the total
    assert threaded.timings["fields"] >= threaded.timings["longitudinal_and_sigma"] and overlapping > 0
    for bad in (0, 3, 1.5, True):
        with pytest.raises(ParameterError, match="solver.threads"):
            SolverParams(threads=bad)


def test_transmural_field_splits_ventricles_two_thirds_septum(heart, result):
    r = result
    assert np.all(r.phi[heart.nodes("lv_endo")] == -2) and np.all(r.phi[heart.nodes("rv_endo")] == 1)
    assert np.all(r.ventricle[heart.nodes("lv_endo")] == 0) and np.all(r.ventricle[heart.nodes("rv_endo")] == 1)
    # along the septum the zero level sits ~2/3 of the way from the LV endocardium
    sept = r.sigma > 0.5
    lv_share = np.mean(r.ventricle[sept] == 0)
    assert 0.5 < lv_share < 0.85


def _lv_free_wall(heart, r):
    p = heart.points
    zmin = p[:, 2].min()
    return ((r.ventricle == 0) & (p[:, 0] < -8.0) & (p[:, 2] < 0.25 * zmin) & (p[:, 2] > 0.7 * zmin)
            & (r.w > 0.99) & (r.sigma < 0.2))


def test_lv_free_wall_helix_angle_measured_geometrically(heart, result):
    """H measured with the heart's own axes (z = LV long axis, radial from it): +60 endo, -60 epi, linear."""
    r, p = result, heart.points
    sel = _lv_free_wall(heart, r)
    assert sel.sum() > 200
    radial = np.c_[p[:, 0], p[:, 1], np.zeros(len(p))]
    h = helix_angle(r.fiber, np.tile([0.0, 0.0, 1.0], (len(p), 1)), radial)[sel]
    d = r.depth[sel]
    slope, intercept = np.polyfit(d, h, 1)
    assert abs(intercept - 60.0) < 3.0, intercept
    assert abs(intercept + slope - (-60.0)) < 3.0, (intercept, slope)
    assert np.std(h - (intercept + slope * d)) < 4.0  # linear in depth


def test_rv_fibres(heart, result):
    r = result
    rv = (r.ventricle == 1) & (r.w > 0.99) & (r.sigma < 0.2)
    endo, epi = rv & (r.depth < 0.02), rv & (r.depth > 0.98)
    assert endo.sum() > 50 and epi.sum() > 50
    assert np.percentile(axis_angle_deg(r.fiber[endo], r.e_l[endo]), 95) < 3.0
    assert np.abs(np.median(r.helix[epi]) + 25.0) < 3.0


def test_outflow_tracts_longitudinal_endo_circumferential_epi(heart, result):
    r = result
    for v in (0, 1):
        ot = (r.ventricle == v) & (r.w < 0.05)
        endo, epi = ot & (r.depth < 0.02), ot & (r.depth > 0.98)
        assert endo.sum() > 10 and epi.sum() > 10
        assert np.percentile(axis_angle_deg(r.fiber[endo], r.e_l[endo]), 95) < 5.0
        assert np.percentile(axis_angle_deg(r.fiber[epi], r.e_c[epi]), 95) < 5.0


def test_angles_recovered_at_nodes(result):
    r = result
    a, b = measured_angles(r.fiber, r.e_l, r.e_t, r.e_c)
    # prescribed (alpha, beta) as the same axis with alpha in (-90, 90]
    k = np.floor((r.alpha + 90.0) / 180.0)
    k = np.where(r.alpha - 180.0 * k <= -90.0, k - 1, k)
    a0 = r.alpha - 180.0 * k
    b0 = np.where(k % 2 == 1, -r.beta, r.beta)
    tilt = np.abs(r.beta) < 89
    assert np.abs(b - b0)[tilt].max() < 1.0
    da = np.abs((a - a0 + 90.0) % 180.0 - 90.0)
    assert da.max() < 1e-6




def test_septal_continuity_discontinuity_and_none(heart, result):
    on_epi = np.zeros(heart.n_points, bool)
    on_epi[heart.nodes("epi")] = True
    cont = result
    assert np.percentile(cont.septal_jump, 95) < 10.0 and cont.septal_jump.max() < 1e-4  # arccos round-off
    none = compute_fibers(heart, FiberParams(septum=SeptumParams(mode="none")))
    assert np.median(none.septal_jump) > 10.0
    disc = compute_fibers(heart, FiberParams(septum=SeptumParams(mode="discontinuity", discontinuity=30.0)))
    assert abs(np.median(disc.septal_jump) - 30.0) < 5.0
    # in the output field itself: fibre change across septal LV-RV edges is smaller with continuity
    e_cont = septal_edge_jump(cont.fiber, cont.ventricle, heart.tets, on_epi)
    e_none = septal_edge_jump(none.fiber, none.ventricle, heart.tets, on_epi)
    assert np.median(e_cont) < 0.7 * np.median(e_none)
    # away from the septum nothing changes
    far = (cont.sigma < 1e-3)
    assert np.allclose(cont.fiber[far] * np.sign(np.einsum("ij,ij->i", cont.fiber[far], none.fiber[far]))[:, None],
                       none.fiber[far], atol=1e-2)


def test_single_longitudinal_field_option(heart, result):
    single = compute_fibers(heart, FiberParams(longitudinal=LongitudinalParams(mode="single")))
    assert np.array_equal(single.psi_basal, single.psi_ot)
    diff = axis_angle_deg(single.fiber, result.fiber)
    assert np.all(np.isfinite(diff)) and diff.max() > 1.0  # a genuinely different longitudinal field


def test_trabeculae_option_pulls_endocardial_alpha_to_90(heart, result):
    tr = compute_fibers(heart, FiberParams(trabeculae=TrabeculaeParams(enabled=True, depth=0.5, gradient_ratio=1.0)))
    changed = np.abs(tr.alpha - result.alpha) > 1e-9
    assert changed.any()
    assert np.all(np.abs(tr.alpha[changed] - 90.0) <= np.abs(result.alpha[changed] - 90.0) + 1e-9)
    assert np.all(result.depth[changed] < 0.5)


def test_missing_tag_and_apex_in_valve_are_clear_errors(heart):
    m = heart.copy()
    m.tags.pop("pv")
    with pytest.raises(LabelError, match="pv"):
        compute_fibers(m)
    m = heart.copy()
    m.point_sets["lv_apex"] = heart.nodes("mv")[:1]
    with pytest.raises(LabelError, match="lv_apex lies inside the mv"):
        compute_fibers(m)


def test_ventricle_without_outflow_valve_is_an_error(heart):
    m = heart.copy()
    # move the aortic valve tag onto RV faces: the LV then has no outflow valve
    m.face_tags[m.face_mask("av")] = m.tags["epi"]
    m.face_tags[np.flatnonzero(m.face_mask("pv"))[:5]] = m.tags["av"]
    with pytest.raises(LabelError, match="LV.*no outflow valve|outflow"):
        compute_fibers(m)


# ----------------------------------------------------------------------------- real biv-me hearts
from conftest import data_path, shared_fibers, shared_heart  # noqa: E402

BIVME_CASES = ["fits/patient1_model_frame_000.txt", "fits/patient1_model_frame_010.txt", "model/model.txt"]


@pytest.fixture(scope="module", params=BIVME_CASES)
def bivme(request):
    from otrbm.meshing.bivme import import_bivme

    mesh = import_bivme(data_path("biv-me", request.param), size=2.5, min_across=0)
    return request.param, mesh, compute_fibers(mesh)


def test_bivme_fibres_follow_the_rules_in_the_hearts_own_frame(bivme):
    """On real hearts: finite, orthonormal; the LV helix angle measured about the apex→mitral axis
    follows the paper's rule H = -alpha(w, d) (w < 1 there: the mitral and aortic valves are adjacent)."""
    name, m, r = bivme
    assert np.all(np.isfinite(r.fiber)) and np.abs(np.linalg.norm(r.fiber, axis=1) - 1).max() < 1e-10
    assert np.abs(np.einsum("ij,ij->i", r.fiber, r.sheet)).max() < 1e-10
    p = m.points
    apex, mv = p[m.nodes("lv_apex")].mean(axis=0), p[m.nodes("mv")].mean(axis=0)
    axis = (mv - apex) / np.linalg.norm(mv - apex)
    along = (p - apex) @ axis
    length = np.linalg.norm(mv - apex)
    radial = (p - apex) - along[:, None] * axis
    h = helix_angle(r.fiber, np.tile(axis, (len(p), 1)), radial)
    free = (r.ventricle == 0) & (r.sigma < 0.2) & (along > 0.3 * length) & (along < 0.7 * length)
    assert free.sum() > 300
    resid = (h - (-r.alpha) + 90.0) % 180.0 - 90.0
    slope, intercept = np.polyfit(r.depth[free], resid[free], 1)
    assert abs(intercept) < 3.0 and abs(intercept + slope) < 3.0, (name, intercept, slope)
    # and the rule itself: endo ~ +60 scaled towards the OT value by w, epi ~ -60 scaled by w
    w = np.median(r.w[free])
    assert 0.5 < w <= 1.0


def test_bivme_rv_septum_and_outflow(bivme):
    name, m, r = bivme
    rv = (r.ventricle == 1) & (r.sigma < 0.2)
    endo = rv & (r.depth < 0.02) & (r.w > 0.5)
    assert endo.sum() > 30
    assert np.percentile(axis_angle_deg(r.fiber[endo], r.e_l[endo]), 95) < 3.0  # longitudinal
    epi = rv & (r.depth > 0.98) & (r.w > 0.95)
    if epi.sum() > 20:
        assert abs(np.median(r.helix[epi]) - (-25.0)) < 3.0
    assert 0.5 < np.mean(r.ventricle[r.sigma > 0.5] == 0) < 0.9
    assert r.septal_jump.max() < 1e-4
    for v in (0, 1):
        ot = (r.ventricle == v) & (r.w < 0.05)
        e = ot & (r.depth < 0.02)
        if e.sum() > 5:
            assert np.percentile(axis_angle_deg(r.fiber[e], r.e_l[e]), 95) < 5.0
