"""gmsh in a child process with a time and memory budget (otrbm.meshing.budget): crashes and hangs become errors."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from otrbm.errors import LabelError, MeshError, ParameterError
from otrbm.meshing.budget import ENV_SECONDS, budget_from_env, run_in_child


def _segfault():
    os.kill(os.getpid(), signal.SIGSEGV)


def _sleep(seconds):
    time.sleep(seconds)
    return "woke"


def _label_error():
    raise LabelError("no lv_endo here")


def _allocate(gb):
    return len(bytearray(int(gb * 2**30)))


def _double(a):
    return 2 * a


def test_a_result_comes_back_unchanged():
    a = np.arange(10.0)
    assert np.array_equal(run_in_child(_double, (a,), seconds=60), 2 * a)


def test_a_crash_becomes_a_mesh_error_and_the_caller_goes_on():
    with pytest.raises(MeshError, match=r"gmsh crashed \(SIGSEGV\).*otrbm itself is fine"):
        run_in_child(_segfault, (), seconds=60)


def test_a_hang_is_stopped_at_the_time_budget():
    t = time.monotonic()
    with pytest.raises(MeshError, match="time budget of 2 s"):
        run_in_child(_sleep, (600,), seconds=2)
    assert time.monotonic() - t < 30


def test_otrbm_errors_keep_their_type_and_memory_errors_are_named():
    with pytest.raises(LabelError, match="no lv_endo here"):
        run_in_child(_label_error, (), seconds=60)
    with pytest.raises(MeshError, match=r"ran out of memory \(budget 2 GB\)"):
        run_in_child(_allocate, (8,), seconds=60, memory_gb=2)


def test_budget_from_the_environment(monkeypatch):
    monkeypatch.delenv(ENV_SECONDS, raising=False)
    assert budget_from_env(123.0) == (123.0, None)
    monkeypatch.setenv(ENV_SECONDS, "0")
    assert budget_from_env(123.0)[0] == 0.0
    monkeypatch.setenv(ENV_SECONDS, "soon")
    with pytest.raises(ParameterError, match="not a number"):
        budget_from_env(1.0)


def test_tetrahedralize_runs_gmsh_within_the_budget(monkeypatch):
    """The budget is wired into the one tetrahedralisation path (a budget too short to start gmsh in)."""
    from otrbm.meshing.shapes import box
    from otrbm.meshing.tetmesh import tetrahedralize

    surface = box(2, 10.0)
    monkeypatch.setenv(ENV_SECONDS, "0.001")
    with pytest.raises(MeshError, match="time budget"):
        tetrahedralize(surface.points, surface.faces, size=3.0)
    monkeypatch.setenv(ENV_SECONDS, "0")  # in this process, as before the budget existed
    inproc = tetrahedralize(surface.points, surface.faces, size=3.0)
    monkeypatch.delenv(ENV_SECONDS)
    child = tetrahedralize(surface.points, surface.faces, size=3.0)
    assert np.array_equal(inproc.points, child.points) and np.array_equal(inproc.tets, child.tets)


def _in_daemon(queue):
    queue.put(run_in_child(os.getpid, (), seconds=60))


def test_a_daemonic_process_gets_the_budget_too():
    """Daemonic processes (Dask workers) may not start multiprocessing children; the budget's child is a plain
    process, so it runs there as well."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    p = ctx.Process(target=_in_daemon, args=(queue,), daemon=True)
    p.start()
    pid = queue.get(timeout=60)
    p.join(30)
    assert pid not in (p.pid, os.getpid())


def test_a_script_without_a_main_guard_runs_once(tmp_path):
    """A user's script calling the mesher at top level (no ``if __name__ == "__main__":``) is not run again in the
    child, as multiprocessing's spawn would (it re-imports ``__main__``)."""
    import subprocess
    import sys

    log = tmp_path / "runs.txt"
    script = tmp_path / "user_script.py"
    script.write_text(
        "import os\n"
        "from otrbm.meshing.budget import run_in_child\n"
        f"open({str(log)!r}, 'a').write('ran\\n')\n"
        "print('child pid', run_in_child(os.getpid, (), seconds=60) != os.getpid())\n"
    )
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "child pid True"
    assert log.read_text() == "ran\n"
