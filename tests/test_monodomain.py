"""Monodomain (Mitchell–Schaeffer) verification on coarse structured slabs.

Numbers are printed (run with ``-s``): calibrated D and CVs, the CV
convergence table under refinement, isochrone axis ratios.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from otrbm.cli.main import main
from otrbm.errors import ParameterError, SolverError
from otrbm.io import read_mesh, write_mesh
from otrbm.meshing.shapes import box
from otrbm.simulate import (
    EPParams,
    MitchellSchaeffer,
    Monodomain,
    Stimulus,
    calibrate_conductivity,
    dump_ep_toml,
    load_ep_params,
    params_from_dict,
    plane_wave_cv,
    slab,
    tet_fibers,
    to_mV,
)

SQRT_RATIO = math.sqrt(2.5)


@pytest.fixture(scope="module")
def calibration():
    return calibrate_conductivity(0.5, target_cv=0.6)


def test_plane_wave_cv_matches_the_calibrated_target_and_ratio(calibration):
    cal = calibration
    p = cal.params(EPParams())
    # independent measurement: a longer slab than the calibration's, other window
    long = slab(0.5, 20.0)
    cv_l = plane_wave_cv(long, p, "along", window=(0.25, 0.85))
    cv_t = plane_wave_cv(long, p, "across", window=(0.25, 0.85))
    print(f"\ncalibrated D_l = {cal.D_l:.4f}, D_t = {cal.D_t:.4f} mm²/ms ({cal.runs} runs); "
          f"CV along {cv_l:.4f}, across {cv_t:.4f} m/s, ratio {cv_l / cv_t:.4f} (sqrt 2.5 = {SQRT_RATIO:.4f})")
    assert cal.D_t == pytest.approx(cal.D_l / 2.5)
    assert cv_l == pytest.approx(0.6, rel=0.05)
    assert cv_t == pytest.approx(0.6 / SQRT_RATIO, rel=0.05)
    assert cv_l / cv_t == pytest.approx(SQRT_RATIO, rel=0.05)
    # the continuum formula 0.842 sqrt(D / (2 tau_in)) is close at this h
    assert cv_l == pytest.approx(0.842 * math.sqrt(cal.D_l / 0.6), rel=0.05)


def test_cv_converges_monotonically_under_refinement():
    p = EPParams(D_l=0.3, dt=0.01)
    hs = [2.0, 1.0, 0.5, 0.25]
    cvs = [plane_wave_cv(slab(h, 12.0 if h < 2 else 24.0), p, "along") for h in hs]
    diffs = np.diff(cvs)
    orders = [math.log2(diffs[i] / diffs[i + 1]) for i in range(len(diffs) - 1)]
    print("\nh (mm)   CV (m/s)   change")
    for i, (h, cv) in enumerate(zip(hs, cvs)):
        print(f"{h:6.2f}   {cv:.4f}    {'' if i == 0 else f'{diffs[i - 1]:+.4f}'}")
    print("observed orders:", ", ".join(f"{o:.2f}" for o in orders))
    assert all(d > 0 for d in diffs), "CV must increase monotonically as h shrinks"
    assert all(abs(diffs[i + 1]) < 0.6 * abs(diffs[i]) for i in range(len(diffs) - 1))
    assert cvs[-1] == pytest.approx(0.842 * math.sqrt(0.3 / 0.6), rel=0.02)


def _axis_growth(points, act, axis, t1, t2):
    """Growth (mm) of the isochrone along ``axis`` through the origin between times t1 and t2."""
    others = [k for k in range(3) if k != axis]
    on = np.all(np.abs(points[:, others]) < 1e-9, axis=1)
    x, t = points[on, axis], act[on]
    o = np.argsort(x)
    return float(np.interp(t2, t[o], x[o]) - np.interp(t1, t[o], x[o]))


def test_point_stimulus_gives_elliptical_isochrones(calibration):
    p = calibration.params(EPParams())
    m = box((40, 28, 2), (20.0, 14.0, 1.0))  # quarter domain: the walls x=0, y=0 are symmetry planes
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    res = Monodomain(m, f, p).run(Stimulus(point=(0, 0, 0), radius=1.5), t_end=60.0)
    assert res.activated.all()
    gx = _axis_growth(m.points, res.activation, 0, 6.0, 24.0)
    gy = _axis_growth(m.points, res.activation, 1, 6.0, 24.0)
    print(f"\nmonodomain isochrone axis growth 6→24 ms: along {gx:.2f} mm, across {gy:.2f} mm, ratio {gx / gy:.3f}")
    assert gx / gy == pytest.approx(SQRT_RATIO, rel=0.05)
    # the isochrone at 24 ms is an ellipse: fitted semi-axes ratio from all its nodes
    near = np.abs(res.activation - 24.0) < 0.6
    xy = m.points[near, :2]
    inv, *_ = np.linalg.lstsq(xy**2, np.ones(len(xy)), rcond=None)
    a, b = 1 / math.sqrt(inv[0]), 1 / math.sqrt(inv[1])
    resid = np.abs(np.sqrt((xy[:, 0] / a) ** 2 + (xy[:, 1] / b) ** 2) - 1)
    print(f"ellipse fit at 24 ms: a = {a:.2f}, b = {b:.2f} mm, ratio {a / b:.3f}, "
          f"max radial residual {resid.max():.3f}")
    assert resid.max() < 0.06


def test_unstable_dt_is_caught_with_a_clear_error():
    m = slab(0.25, 6.0)
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    stim = Stimulus(nodes=np.flatnonzero(m.points[:, 0] <= 1.0))
    # D_l = 0.3 given: EPParams() alone now calibrates D_l to cv = 0.6 m/s at the mesh's edge length
    model = Monodomain(m, f, EPParams(D_l=0.3, dt=0.1, scheme="explicit"))
    limit = model.dt_limit
    assert 0.01 < limit < 0.1
    with pytest.raises(SolverError, match=r"dt = 0\.1 ms, explicit stability limit 0\.05\d* ms"):
        model.run(stim, t_end=10.0)
    # with the up-front check off, the blow-up detector stops the run
    with pytest.raises(SolverError, match=r"blew up by t = .* dt = 0\.1 ms, explicit stability limit"):
        model.run(stim, t_end=20.0, check_stability=False)
    # the limit is the real one: just below it the explicit run is fine
    ok = Monodomain(m, f, EPParams(D_l=0.3, dt=0.95 * limit, scheme="explicit")).run(stim, t_end=10.0)
    assert ok.activated.all()


def test_auto_and_implicit_schemes_agree_with_explicit():
    m = slab(0.25, 6.0)
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    stim = Stimulus(nodes=np.flatnonzero(m.points[:, 0] <= 1.0))
    ref = Monodomain(m, f, EPParams(dt=0.01, scheme="explicit")).run(stim, t_end=12.0)
    sub = Monodomain(m, f, EPParams(dt=0.1, scheme="auto")).run(stim, t_end=12.0)
    assert sub.info["scheme"] == "explicit" and sub.info["substeps"] > 1
    imp = Monodomain(m, f, EPParams(dt=0.1, scheme="auto", max_substeps=1, solver="amg")).run(stim, t_end=12.0)
    assert imp.info["scheme"] == "implicit" and imp.info["linear_solver"] == "amg"
    assert imp.info["linear_iterations"] > 0
    for r in (sub, imp):
        assert r.activated.all()
        assert np.abs(r.activation - ref.activation).max() < 0.4  # ms, larger dt


@pytest.mark.parametrize("params", [dict(dt=0.01, scheme="explicit"), dict(dt=0.1, scheme="auto"),
                                    dict(dt=0.1, scheme="implicit", solver="amg")])
def test_numba_engine_gives_the_numpy_numbers_to_the_last_bit(params):
    pytest.importorskip("numba")
    m = slab(0.25, 6.0)
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    stim = Stimulus(nodes=np.flatnonzero(m.points[:, 0] <= 1.0))
    last = {}

    def keep(engine):
        return lambda t, u: last.__setitem__(engine, u.copy())

    runs = {e: Monodomain(m, f, EPParams(**params), engine=e).run(stim, t_end=12.0, observe=keep(e), observe_every=6.0)
            for e in ("numba", "numpy")}
    assert runs["numba"].info["engine"] == "numba" and runs["numpy"].info["engine"] == "numpy"
    assert runs["numba"].info["substeps"] == runs["numpy"].info["substeps"]
    assert runs["numba"].activated.sum() > m.n_points // 2  # the wave crossed most of the slab
    assert np.array_equal(runs["numba"].activation, runs["numpy"].activation)  # inf where not activated
    assert np.array_equal(last["numba"], last["numpy"])  # u at the end


def test_parallel_passes_are_serialised_under_numbas_workqueue_layer(monkeypatch):
    # numba's "workqueue" layer aborts the process when two threads enter parallel code at once
    numba = pytest.importorskip("numba")
    import scipy.sparse as sp

    from otrbm.simulate import monodomain_kernel as mk

    entered = []

    class Recorder:
        def __enter__(self):
            entered.append(True)

        def __exit__(self, *exc):
            return False

    A = sp.csr_matrix(np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 2.0]]))
    x, y = np.array([1.0, 2.0, 3.0]), np.empty(3)
    mk.warm_up()  # numba's threading layer is chosen by the first parallel call
    monkeypatch.setattr(mk, "_WORKQUEUE", Recorder())
    for layer, locked in (("omp", 0), ("workqueue", 3)):
        entered.clear()
        monkeypatch.setattr(numba, "threading_layer", lambda layer=layer: layer)
        mk.product(A.indptr.view(np.uint32), A.indices.view(np.uint32), A.data, x, y)
        assert np.array_equal(y, A @ x)
        u, h, prev = np.array([0.2, 0.5, 0.85]), np.ones(3), np.empty(3)
        mk.reaction(u, h, prev, 0.1, 0.99, 0.13, 0.9, 0.95)
        waiting, activation = np.ones(3, dtype=bool), np.full(3, np.inf)
        assert mk.explicit_update(u, np.full(3, -0.1), np.ones(3), True, prev, waiting, activation, 0.9, 1.0,
                                  0.02) == 1  # node 2 crossed 0.9 inside the step
        assert 1.0 < activation[2] < 1.02 and len(entered) == locked  # every parallel pass took the lock


def test_unknown_monodomain_engine_is_named():
    m = slab(0.5, 2.0)
    with pytest.raises(ParameterError, match="monodomain engine = 'fortran'"):
        Monodomain(m, np.tile([1.0, 0.0, 0.0], (m.n_points, 1)), EPParams(D_l=0.3), engine="fortran")


def test_mitchell_schaeffer_single_cell_action_potential():
    p = EPParams()
    dt = 0.01
    ms = MitchellSchaeffer(p, dt)
    u, h = ms.rest_state(1)
    work = np.empty(1)
    trace = []
    for k in range(int(400 / dt)):
        ms.step(u, h, work)
        if k * dt < 1.0:
            u += dt * 0.5  # 1 ms stimulus
        trace.append(u[0])
    trace = np.array(trace)
    t = np.arange(len(trace)) * dt
    assert 0.9 < trace.max() < 1.05  # plateau near 1
    above = t[trace > 0.13]
    apd = above.max() - above.min()
    # Mitchell & Schaeffer 2003: the plateau lasts until h has decayed to 4 τ_in/τ_out, i.e.
    # τ_close ln(τ_out / (4 τ_in)) = 150 ln 5 ≈ 241 ms; repolarisation (time scale τ_out) comes on top
    plateau = 150 * math.log(6 / (4 * 0.3))
    print(f"\nsingle-cell APD (u > v_gate) {apd:.1f} ms; plateau estimate {plateau:.1f} ms")
    assert plateau < apd < plateau + 8 * 6.0
    assert to_mV(np.array([0.0, 1.0])).tolist() == [-80.0, 20.0]


def test_unactivated_nodes_are_marked_not_nan(tmp_path):
    m = slab(0.5, 12.0)
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    res = Monodomain(m, f, EPParams()).run(Stimulus(nodes=np.flatnonzero(m.points[:, 0] <= 1.0)), t_end=8.0)
    assert 0 < res.n_unactivated < m.n_points
    assert not np.isnan(res.activation).any()
    assert np.isinf(res.activation[~res.activated]).all()
    assert "not activated" in res.summary()
    write_mesh(res.to_mesh(m), tmp_path / "a.vtu")
    back = read_mesh(tmp_path / "a.vtu")
    act, flag = back.point_data["activation"], back.point_data["activated"]
    # on file unactivated nodes are NaN (they were -1, which ParaView showed as the earliest region)
    assert np.isnan(act[flag == 0]).all() and np.all(act[flag == 1] >= 0)


def test_snapshots_are_a_vtu_series_with_a_pvd_index(tmp_path):
    m = slab(0.5, 6.0)
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    out = tmp_path / "snaps"
    res = Monodomain(m, f, EPParams()).run(Stimulus(tag="x0"), t_end=4.0, snapshots=str(out), every=1.0)
    files = sorted(out.glob("u_*.vtu"))
    assert len(files) == 5  # t = 0, 1, 2, 3, 4 ms
    times = [float(d.get("timestep")) for d in ET.parse(out / "u.pvd").getroot().iter("DataSet")]
    assert times == pytest.approx([0, 1, 2, 3, 4])
    last = read_mesh(files[-1])
    assert last.point_data["u"].max() > 0.5
    assert np.allclose(last.point_data["V"], -80 + 100 * last.point_data["u"], atol=1e-3)
    assert res.info["snapshots"].endswith("u.pvd")
    assert not list(out.glob(".*"))  # no temporary files left


def test_nodal_fibres_go_to_tets_by_sign_aligned_averaging():
    m = box(2, 1.0)
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    f[::2] *= -1  # signs are meaningless
    ft = tet_fibers(f, m.tets)
    assert np.allclose(np.abs(ft[:, 0]), 1.0)


# ------------------------------------------------------------------ parameters
def test_parameter_defaults_and_toml_round_trip(tmp_path):
    p = EPParams()
    assert (p.tau_in, p.tau_out, p.tau_open, p.tau_close, p.v_gate) == (0.3, 6.0, 120.0, 150.0, 0.13)
    assert p.D_t == pytest.approx(p.D_l / 2.5) and p.v_t == pytest.approx(p.v_l / SQRT_RATIO)
    f = tmp_path / "ep.toml"
    f.write_text("D_l = 0.5\ndt = 0.01\nscheme = \"implicit\"\n")
    q = load_ep_params(f)
    assert q.D_l == 0.5 and q.D_t == pytest.approx(0.2) and q.dt == 0.01 and q.scheme == "implicit"
    f.write_text(dump_ep_toml(q))
    assert load_ep_params(f) == q


@pytest.mark.parametrize(
    "data, match",
    [
        ({"tau_inn": 0.3}, "unknown EP parameter 'tau_inn'"),
        ({"dt": "small"}, "dt = 'small' has the wrong type"),
        ({"D_l": -1.0}, "D_l = -1.0 must be a positive number"),
        ({"v_gate": 1.5}, "v_gate = 1.5 is out of range"),
        ({"scheme": "rk4"}, "scheme = 'rk4' is not allowed"),
        ({"dt": 10.0, "t_end": 1.0}, "longer than t_end"),
        ({"max_substeps": 0}, "max_substeps"),
    ],
)
def test_bad_parameters_are_named(data, match):
    with pytest.raises(ParameterError, match=match):
        params_from_dict(data)


def test_bad_parameter_files(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        load_ep_params(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("dt = = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_ep_params(bad)
    with pytest.raises(ParameterError, match="exactly one of nodes, point, tag"):
        Stimulus(point=(0, 0, 0), tag="x0")


# ------------------------------------------------------------------------- CLI
def test_cli_simulate_writes_activation(tmp_path, capsys):
    m = box((24, 2, 2), (12.0, 1.0, 1.0))
    m.point_data["fiber"] = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    src = tmp_path / "fibers.vtu"
    write_mesh(m, src)
    params = tmp_path / "ep.toml"
    params.write_text("t_end = 30.0\n")
    out = tmp_path / "act.vtu"
    summary = tmp_path / "s.json"
    rc = main(["simulate", str(src), "--stimulus", "0,0,0:1.2", "--params", str(params), "-o", str(out),
               "--summary", str(summary)])
    assert rc == 0
    act = read_mesh(out).point_data["activation"]
    assert act.min() >= 0 and act.max() > 10
    info = json.loads(summary.read_text())
    assert info["model"] == "monodomain" and info["unactivated"] == 0
    rc = main(["simulate", str(src), "--model", "eikonal", "--stimulus-tag", "x0", "-o", str(out), "-q"])
    assert rc == 0
    eik = read_mesh(out).point_data["activation"]
    assert eik.max() == pytest.approx(12.0 / 0.6, rel=0.02)
    # no fibres: a clear error, exit code 2
    bare = tmp_path / "bare.vtu"
    write_mesh(box(2, 1.0), bare)
    capsys.readouterr()
    assert main(["simulate", str(bare), "--stimulus", "0,0,0", "-o", str(out)]) == 2
    assert "run otrbm fibers first" in capsys.readouterr().err
    assert main(["simulate", str(src), "-o", str(out)]) == 2
    assert "no stimulus" in capsys.readouterr().err


def test_cli_says_when_numba_is_missing_and_what_it_gains(tmp_path, capsys, monkeypatch):
    import otrbm.simulate.eikonal as eikonal

    m = box((24, 2, 2), (12.0, 1.0, 1.0))
    m.point_data["fiber"] = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    src, out = tmp_path / "fibers.vtu", tmp_path / "act.vtu"
    write_mesh(m, src)
    summary = tmp_path / "s.json"
    run = ["simulate", str(src), "--model", "eikonal", "--stimulus-tag", "x0", "-o", str(out),
           "--summary", str(summary)]
    monkeypatch.setattr(eikonal, "numba_available", lambda: False)  # the default install: numba not there
    capsys.readouterr()
    assert main(run) == 0
    err = capsys.readouterr().err
    assert "numba is not installed" in err and "pip install 'otrbm[fast]'" in err and "the eikonal about 4x" in err
    assert json.loads(summary.read_text())["engine"] == "numpy"
    assert main([*run, "-q"]) == 0
    assert "numba" not in capsys.readouterr().err
    monkeypatch.setattr(eikonal, "numba_available", lambda: True)
    assert main(run) == 0
    assert "numba" not in capsys.readouterr().err


def test_the_engines_internal_numbering_is_invisible(tmp_path):
    # the engine renumbers nodes for locality (reverse Cuthill-McKee): the same mesh with its nodes shuffled gives
    # the same activation map, observed u and snapshots, node for node, to rounding (a missed mapping of the
    # stimulus, the observer, the snapshots or the result would move values between nodes)
    from otrbm.mesh.core import Mesh
    from otrbm.mesh.ordering import inverse
    from otrbm.simulate.engine import MonodomainEngine

    m = slab(0.5, 5.0)
    perm = np.random.default_rng(7).permutation(m.n_points)
    rank = inverse(perm)
    shuffled = Mesh(m.points[perm], rank[m.tets])
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    p = EPParams(D_l=0.3, dt=0.02)
    seen = {}

    def run(mesh, nodes, key, folder):
        seen[key] = []
        model = MonodomainEngine(mesh, f, p)
        assert not np.array_equal(model.order, np.arange(mesh.n_points))  # it did renumber
        return model.run(Stimulus(nodes=nodes), t_end=8.0, observe=lambda t, u: seen[key].append(u.copy()),
                         observe_every=4.0, snapshots=str(folder), every=4.0)

    stim = np.flatnonzero(m.points[:, 0] <= 1.0)
    a = run(m, stim, "mesh", tmp_path / "a")
    b = run(shuffled, rank[stim], "shuffled", tmp_path / "b")
    assert a.activated.sum() > m.n_points // 3
    assert np.array_equal(a.activated, b.activated[rank])
    np.testing.assert_allclose(a.activation[a.activated], b.activation[rank][a.activated], rtol=0, atol=1e-9)
    for u_a, u_b in zip(seen["mesh"], seen["shuffled"]):
        np.testing.assert_allclose(u_a, u_b[rank], rtol=0, atol=1e-12)
    snap_a, snap_b = (read_mesh(sorted((tmp_path / k).glob("u_*.vtu"))[-1]).point_data["u"] for k in "ab")
    np.testing.assert_allclose(snap_a, seen["mesh"][-1], rtol=0, atol=1e-6)  # snapshots are float32
    np.testing.assert_allclose(snap_a, snap_b[rank], rtol=0, atol=1e-6)
