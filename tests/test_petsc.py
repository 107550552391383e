"""The PETSc/MPI backend (docs/petsc.md): the same fields as the serial backend, on 1 and 2 ranks.

Three groups:

* always: the serial install never imports petsc4py, backend selection, the error without petsc4py;
* with petsc4py (the ``.venv-petsc`` of docs/petsc.md), in this process (one MPI rank): Laplace
  solves on whole meshes and subdomains, the anchoring check, the implicit diffusion step;
* with petsc4py and Open MPI's ``mpirun``: this file run as a script on 2 ranks
  (``mpirun -n 2 python tests/test_petsc.py --mpi MESH``); rank 0 solves each problem serially
  and with PETSc in the same process and prints the differences as JSON; and the command line,
  ``mpirun -n 2 otrbm fibers MESH --backend petsc``, against the serial ``otrbm fibers``.

Without petsc4py or mpirun those tests are skipped, and the reason says how to run them.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import shared_heart
from otrbm.errors import SolverError
from otrbm.fields.laplace import LaplaceOperator
from otrbm.fields.solvers import current_backend, make_solver, resolve_backend, use_backend

ROOT = Path(__file__).resolve().parents[1]
HAVE_PETSC = all(importlib.util.find_spec(m) is not None for m in ("petsc4py", "mpi4py"))
NO_PETSC = ("petsc4py/mpi4py are not installed in this Python: run these tests with the PETSc venv "
            "(docs/petsc.md: apt-get install python3-petsc4py python3-mpi4py, .venv-petsc)")
needs_petsc = pytest.mark.skipif(not HAVE_PETSC, reason=NO_PETSC)
FIELDS = ("phi", "psi_basal", "psi_ot", "psi", "w", "sigma")


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))


@pytest.fixture
def heart():
    return shared_heart(3.0)


def _two_pieces(mesh) -> tuple[np.ndarray, np.ndarray]:
    """A tet mask of two disconnected slices of the mesh, and epi nodes of the first slice only."""
    cx = mesh.points[mesh.tets].mean(axis=1)[:, 0]
    lo, hi = np.quantile(cx, [0.3, 0.7])
    first = cx < lo
    nodes = np.intersect1d(np.unique(mesh.tets[first]), mesh.nodes("epi"))
    return first | (cx > hi), nodes


def _open_mpi() -> str | None:
    exe = shutil.which("mpirun")
    if exe is None:
        return None
    out = subprocess.run([exe, "--version"], capture_output=True, text=True)
    return exe if "Open MPI" in out.stdout + out.stderr else None


# ----------------------------------------------------------------------------- always
def test_serial_install_never_imports_petsc4py():
    code = ("import sys, otrbm.fields, otrbm.fields.petsc_backend, otrbm.simulate.diffusion; "
            "assert 'petsc4py' not in sys.modules and 'mpi4py' not in sys.modules, 'imported'")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_backend_selection():
    assert current_backend() == "scipy"
    assert resolve_backend("auto") == "scipy" and resolve_backend("petsc") == "petsc"
    with use_backend("petsc"):
        assert resolve_backend("auto") == "petsc"
        assert resolve_backend("direct") == "scipy"  # an explicit serial method stays serial
        assert resolve_backend("direct", "petsc") == "petsc"
    assert current_backend() == "scipy"
    with pytest.raises(SolverError, match="unknown backend"):
        resolve_backend("auto", "mpi")
    with pytest.raises(SolverError, match="unknown backend"), use_backend("cluster"):
        pass


@pytest.mark.skipif(HAVE_PETSC, reason="petsc4py is installed here")
def test_without_petsc4py_the_error_says_how_to_install(heart):
    with pytest.raises(SolverError, match=r"otrbm\[petsc\]"):
        LaplaceOperator(heart.points, heart.tets, solver="petsc")


@pytest.mark.skipif(HAVE_PETSC, reason="petsc4py is installed here")
def test_without_petsc4py_the_cli_flag_fails_cleanly(tmp_path, capsys):
    from otrbm.cli.main import main

    out = tmp_path / "fibers.vtu"
    assert main(["fibers", "builtin:heart", "-o", str(out), "--backend", "petsc"]) == 2
    err = capsys.readouterr().err
    assert "petsc4py" in err and "apt-get install python3-petsc4py" in err and not out.exists()


def test_cli_under_mpirun_without_the_petsc_backend_is_refused(tmp_path, capsys, monkeypatch):
    from otrbm.cli.main import main

    monkeypatch.setenv("OMPI_COMM_WORLD_SIZE", "2")  # what Open MPI's mpirun sets on each rank
    out = tmp_path / "fibers.vtu"
    assert main(["fibers", "builtin:heart", "-o", str(out)]) == 2
    assert "--backend petsc" in capsys.readouterr().err and not out.exists()


def test_cli_simulate_under_mpirun_without_the_petsc_backend_is_refused(tmp_path, capsys, monkeypatch):
    from otrbm.cli.main import main

    monkeypatch.setenv("PMI_SIZE", "2")  # what MPICH's mpiexec sets on each rank
    out = tmp_path / "activation.vtu"
    assert main(["simulate", "builtin:heart", "-o", str(out), "--stimulus-tag", "lv_apex"]) == 2
    err = capsys.readouterr().err
    assert "otrbm simulate runs on 2 MPI ranks" in err and "--backend petsc" in err and not out.exists()


@pytest.mark.skipif(HAVE_PETSC, reason="petsc4py is installed here")
def test_without_petsc4py_simulate_with_the_petsc_backend_fails_cleanly(tmp_path, capsys):
    from otrbm.cli.main import main

    out = tmp_path / "activation.vtu"
    assert main(["simulate", "builtin:heart", "-o", str(out), "--stimulus-tag", "lv_apex", "--backend", "petsc"]) == 2
    assert "petsc4py" in capsys.readouterr().err and not out.exists()


# ----------------------------------------------------------------------------- one rank, in process
def _phi(mesh):
    return [(mesh.nodes("lv_endo"), -2.0), (mesh.nodes("rv_endo"), 1.0), (mesh.nodes("epi"), 0.0)]


@needs_petsc
def test_one_rank_laplace_matches_serial(heart):
    ref = LaplaceOperator(heart.points, heart.tets, solver="amg", tol=1e-10).solve(_phi(heart))
    op = LaplaceOperator(heart.points, heart.tets, backend="petsc", tol=1e-10)
    got = op.solve(_phi(heart))
    assert got.method.startswith("petsc-cg+") and got.iterations > 0 and got.residual <= 1e-10
    assert _rel(ref.values, got.values) < 1e-7
    other = [(heart.nodes("lv_endo"), 0.0), (heart.nodes("epi"), 1.0)]  # a second fixed set, same matrix
    serial = LaplaceOperator(heart.points, heart.tets, solver="direct").solve(other).values
    assert _rel(serial, op.solve(other).values) < 1e-7
    np.testing.assert_allclose(op.K.toarray().sum(axis=1), 0.0, atol=1e-9)  # the serial copy, on demand


@needs_petsc
def test_one_rank_subdomain_and_anchoring(heart):
    left = heart.points[heart.tets].mean(axis=1)[:, 0] < np.median(heart.points[:, 0])
    d = [(heart.nodes("epi"), 0.0), (heart.nodes("lv_endo"), 1.0)]
    ref = LaplaceOperator(heart.points, heart.tets, tet_mask=left, solver="direct")
    op = LaplaceOperator(heart.points, heart.tets, tet_mask=left, solver="petsc", tol=1e-12)
    assert np.array_equal(op.domain_nodes, ref.domain_nodes)
    a, b = ref.solve(d, fill=np.nan), op.solve(d, fill=np.nan)
    assert np.array_equal(np.isnan(a.values), np.isnan(b.values))
    dom = ref.domain_nodes
    assert _rel(a.values[dom], b.values[dom]) < 1e-8
    op.release()
    mask, first = _two_pieces(heart)
    with pytest.raises(SolverError, match="touch no Dirichlet"):
        LaplaceOperator(heart.points, heart.tets, tet_mask=mask, backend="petsc").solve([(first, 0.0)])


@needs_petsc
def test_one_rank_implicit_diffusion_matches_serial(heart):
    from otrbm.fields.laplace import stiffness
    from otrbm.simulate.diffusion import ImplicitDiffusion, lumped_mass

    K, mass = stiffness(heart.points, heart.tets, np.full(len(heart.tets), 0.1)), lumped_mass(heart.points,
                                                                                           heart.tets)
    u0 = np.exp(-np.sum((heart.points - heart.points.mean(axis=0)) ** 2, axis=1) / 50.0)
    a, b = u0.copy(), u0.copy()
    serial = ImplicitDiffusion(K, mass, 0.1, "amg", 1e-10)
    dist = ImplicitDiffusion(K, mass, 0.1, "auto", 1e-10, backend="petsc")
    assert dist.method == "petsc"
    for _ in range(3):
        serial(a)
        dist(b)
    assert _rel(a, b) < 1e-7 and dist.iterations > 0
    solve, method = make_solver(K + sp.diags(mass), "petsc", tol=1e-10)
    assert method == "petsc" and solve(np.ones(len(mass))).residual <= 1e-10


# ----------------------------------------------------------------------------- two ranks
@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory) -> Path:
    """The 3 mm built-in heart (about 5 k nodes) as a file, for the 2-rank processes."""
    from otrbm.io import write_mesh

    if not HAVE_PETSC:
        pytest.skip(NO_PETSC)

    path = tmp_path_factory.mktemp("petsc") / "heart.vtu"
    write_mesh(shared_heart(3.0), path)
    return path


def _mpirun(*args: str) -> subprocess.CompletedProcess:
    if not HAVE_PETSC:
        pytest.skip(NO_PETSC)
    exe = _open_mpi()
    if exe is None:
        pytest.skip("no Open MPI mpirun on PATH (apt-get install openmpi-bin, pulled in by python3-mpi4py)")
    cmd = [exe, "-n", "2", "--allow-run-as-root", "--oversubscribe", *args]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def two_ranks(mesh_file):
    proc = _mpirun(sys.executable, __file__, "--mpi", str(mesh_file))
    lines = [json.loads(x) for x in proc.stdout.splitlines() if x.startswith("{")]
    print("\n".join(json.dumps(x) for x in lines))  # the numbers, with -s
    return {x["case"]: x for x in lines}


def test_two_ranks_ot_fields_match_serial(two_ranks):
    r = two_ranks["heart"]
    assert r["ranks"] == 2 and r["method"].startswith("petsc-cg+")
    assert max(r["rel_diff"].values()) <= 1e-6, r
    assert r["ventricle_mismatches"] == 0 and r["fibre_angle_max_deg"] < 0.05
    owned = r["owned_nodes"]  # PETSc's partition of the first operator's nodes: two halves
    assert len(owned) == 2 and min(owned) > 0.4 * sum(owned), owned


def test_two_ranks_errors_reach_rank_0_and_the_session_goes_on(two_ranks):
    r = two_ranks["errors"]
    assert "touch no Dirichlet" in r["anchoring"] and r["solved_after"]


def test_two_ranks_monodomain_implicit_matches_serial(two_ranks):
    r = two_ranks["monodomain"]
    assert r["linear_solver"] == "petsc" and r["activation_max_diff_ms"] < 1e-3, r


def test_two_ranks_memory_is_measured_per_rank(two_ranks):
    rss = two_ranks["memory"]["peak_rss_mb"]
    assert len(rss) == 2 and all(x > 0 for x in rss)


def test_cli_under_mpirun_matches_serial(mesh_file, tmp_path):
    """``mpirun -n 2 otrbm fibers --backend petsc`` writes the serial command's fields (solver tolerance 1e-12)."""
    from otrbm.cli.main import main
    from otrbm.io import read_mesh

    params = tmp_path / "tight.toml"
    params.write_text("[solver]\ntol = 1e-12\n")
    serial, dist = tmp_path / "serial.vtu", tmp_path / "mpi.vtu"
    assert main(["fibers", str(mesh_file), "-o", str(serial), "--params", str(params), "-q"]) == 0
    otrbm_exe = Path(sys.executable).with_name("otrbm")
    _mpirun(str(otrbm_exe), "fibers", str(mesh_file), "-o", str(dist), "--params", str(params), "--backend", "petsc",
            "-q")
    a, b = read_mesh(serial).point_data, read_mesh(dist).point_data
    assert set(a) == set(b)
    for k in ("phi", "psi_basal", "psi_ot", "w", "sigma", "depth", "fiber", "sheet", "normal"):
        assert _rel(a[k], b[k]) <= 1e-6, k
    for k in ("ventricle", "region"):
        assert np.array_equal(a[k], b[k]), k
    for k in ("helix", "alpha", "beta"):  # degrees; +-90 is one line, so compare modulo 180
        assert np.abs((a[k] - b[k] + 90.0) % 180.0 - 90.0).max() <= 1e-6, k


def test_cli_simulate_under_mpirun_matches_serial(mesh_file, tmp_path):
    """``mpirun -n 2 otrbm simulate --backend petsc`` with implicit diffusion gives the serial activation map."""
    from otrbm.cli.main import main
    from otrbm.io import read_mesh

    fibres = tmp_path / "fibres.vtu"
    assert main(["fibers", str(mesh_file), "-o", str(fibres), "-q"]) == 0
    params = tmp_path / "implicit.toml"
    params.write_text('[time]\nscheme = "implicit"\ndt = 0.1\ntol = 1e-10\n')
    serial, dist = tmp_path / "serial.vtu", tmp_path / "mpi.vtu"
    common = ["--params", str(params), "--stimulus-tag", "lv_apex", "-q"]  # until every node has activated
    assert main(["simulate", str(fibres), "-o", str(serial), *common]) == 0
    otrbm_exe = Path(sys.executable).with_name("otrbm")
    summary = tmp_path / "mpi.json"
    _mpirun(str(otrbm_exe), "simulate", str(fibres), "-o", str(dist), *common, "--backend", "petsc",
            "--summary", str(summary))
    info = json.loads(summary.read_text())
    assert info["scheme"] == "implicit" and info["linear_solver"] == "petsc" and info["linear_iterations"] > 0
    a, b = read_mesh(serial).point_data["activation"], read_mesh(dist).point_data["activation"]
    assert np.isfinite(a).all() and np.isfinite(b).all() and a.max() > 50.0
    assert np.abs(a - b).max() < 1e-3  # ms


# ----------------------------------------------------------------------------- the 2-rank script
def _fields_case(name: str, mesh) -> dict:
    from otrbm.fields.petsc_channel import OPERATOR_LOG
    from otrbm.rules.ot_fields import solve_ot_fields
    from otrbm.rules.ot_rbm import fibers_from_fields

    with use_backend("scipy"):
        a = solve_ot_fields(mesh)
    b = solve_ot_fields(mesh)  # inside the session: PETSc
    fa, fb = fibers_from_fields(a), fibers_from_fields(b)
    ang = np.degrees(np.arccos(np.abs(np.einsum("ij,ij->i", fa.fiber, fb.fiber)).clip(0.0, 1.0)))
    return {"case": name, "nodes": mesh.n_points, "ranks": 2, "method": b.solves[0]["method"],
            "rel_diff": {k: _rel(getattr(a, k), getattr(b, k)) for k in FIELDS},
            "ventricle_mismatches": int((a.ventricle != b.ventricle).sum()),
            "fibre_angle_max_deg": float(ang.max()), "owned_nodes": OPERATOR_LOG[0]["owned_nodes"]}


def _errors_case(mesh) -> dict:
    mask, first = _two_pieces(mesh)
    try:
        LaplaceOperator(mesh.points, mesh.tets, tet_mask=mask).solve([(first, 0.0)])
        msg = ""
    except SolverError as e:
        msg = str(e)
    ok = LaplaceOperator(mesh.points, mesh.tets).solve(_phi(mesh))
    return {"case": "errors", "anchoring": msg, "solved_after": bool(np.isfinite(ok.values).all())}


def _monodomain_case() -> dict:
    from otrbm.simulate import EPParams, Monodomain, Stimulus, slab

    m = slab(0.25, 6.0)
    f = np.tile([1.0, 0.0, 0.0], (m.n_points, 1))
    stim = Stimulus(nodes=np.flatnonzero(m.points[:, 0] <= 1.0))
    p = EPParams(D_l=0.3, dt=0.1, scheme="implicit", tol=1e-10)
    with use_backend("scipy"):
        ref = Monodomain(m, f, p).run(stim, t_end=12.0)
    got = Monodomain(m, f, p).run(stim, t_end=12.0)
    return {"case": "monodomain", "linear_solver": got.info["linear_solver"],
            "activation_max_diff_ms": float(np.abs(ref.activation - got.activation).max())}


def _mpi_main(mesh_path: str) -> None:
    from otrbm.fields import petsc_backend
    from otrbm.io import read_mesh

    with petsc_backend.session() as root:
        if root:
            heart = read_mesh(mesh_path)
            for out in (_fields_case("heart", heart), _errors_case(heart), _monodomain_case()):
                print(json.dumps(out), flush=True)
            print(json.dumps({"case": "memory", "peak_rss_mb": petsc_backend.peak_rss_mb()}), flush=True)


if __name__ == "__main__" and "--mpi" in sys.argv:
    _mpi_main(sys.argv[sys.argv.index("--mpi") + 1])
