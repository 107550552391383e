"""Hardened writes and reads (issue 13, items 1, 4, 5 and the write half of 6).

* full disk: refused before writing when the size is known, caught while writing
  otherwise (also when a native writer "succeeds" with a short file); a clear
  WriteError (ENOSPC), nothing left in the target folder;
* truncated legacy ``.vtk`` and damaged metadata: a MeshFormatError, not a mesh;
* temporary files named after the target and the pid, removed by the next write
  once their process is dead (SIGKILL / SIGTERM);
* several files all or nothing (openCARP sets, ``atomic_paths``), concurrent
  writers never mix; output paths checked before any work (``check_output_path``).

The real full-disk tests mount a 64 KB tmpfs and need root; the simulated ones run everywhere.
"""

from __future__ import annotations

import errno
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import io_sample_mesh, legacy_otrbm_grid
from otrbm.errors import MeshFormatError
from otrbm.io import WriteError, atomic, carp, check_output_path, gmsh, read_mesh, vtk, write_mesh
from otrbm.io.atomic import TMP_MARK, atomic_path, atomic_paths, clean_stale
from otrbm.io.interop import to_pyvista
from otrbm.meshing.shapes import box

WRITE_FORMATS = [".vtu", ".vtk", ".msh", ".pts"]


def names(folder: Path) -> list[str]:
    return sorted(p.name for p in Path(folder).iterdir())


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir())}


def assert_clear_write_error(err: pytest.ExceptionInfo, target: Path, code: int) -> None:
    exc = err.value
    assert isinstance(exc, WriteError) and isinstance(exc, MeshFormatError) and isinstance(exc, OSError)
    assert exc.errno == code, (exc.errno, str(exc))
    assert str(target) in str(exc) and "Fix:" in str(exc)
    assert "Errno" not in str(exc) and "Traceback" not in str(exc)


def mount_tmpfs(folder: Path, options: str) -> None:
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    folder.mkdir(exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr.strip()}")


@pytest.fixture
def tiny_disk(tmp_path):
    """A real 64 KB file system (tmpfs); skipped where it cannot be mounted."""
    folder = tmp_path / "tiny"
    mount_tmpfs(folder, "size=64k")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


@pytest.fixture
def sample():
    return io_sample_mesh()


def big_mesh():
    m = box(12, 1.0)  # 2197 nodes, 10368 tets: every format needs well over 64 KB
    m.point_data["fiber"] = np.random.default_rng(0).normal(size=(m.n_points, 3))
    return m


# ----------------------------------------------------------------- disk full
@pytest.mark.parametrize("ext", WRITE_FORMATS)
def test_full_disk_is_refused_before_writing(tiny_disk, ext):
    target = tiny_disk / f"m{ext}"
    with pytest.raises(WriteError, match="no space left on device") as err:
        write_mesh(big_mesh(), target)
    assert_clear_write_error(err, target, errno.ENOSPC)
    assert names(tiny_disk) == []


@pytest.mark.parametrize("ext", WRITE_FORMATS)
def test_disk_filling_up_during_the_write(tiny_disk, ext, monkeypatch):
    """The estimate said it fits (another process filled the disk meanwhile): caught while writing."""
    for module in (vtk, gmsh, carp):
        monkeypatch.setattr(module, "check_space", lambda *a, **k: None)
    target = tiny_disk / f"m{ext}"
    with pytest.raises(WriteError, match="no space left on device") as err:
        write_mesh(big_mesh(), target)  # .vtu used to abort the interpreter, .msh to report success
    assert err.value.errno == errno.ENOSPC and "Fix:" in str(err.value)
    assert names(tiny_disk) == []


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS])
@pytest.mark.parametrize("ext", [".vtu", ".vtk", ".pts"])
def test_os_errors_become_clear_write_errors(tmp_path, sample, ext, code, monkeypatch):
    """Simulated at the Python level (runs without root): a raw OSError never reaches the user."""
    calls = []
    real_write, real_savetxt = atomic.write_data, np.savetxt

    def write_half_then_fail(path, data):
        real_write(path, data[: len(data) // 2])
        raise OSError(code, os.strerror(code))

    def savetxt_third_fails(fname, *args, **kwargs):
        calls.append(fname)
        if len(calls) == 3:
            Path(fname).write_text("12\n0 0")
            raise OSError(code, os.strerror(code), str(fname))
        return real_savetxt(fname, *args, **kwargs)

    monkeypatch.setattr(vtk, "write_data", write_half_then_fail)
    monkeypatch.setattr(np, "savetxt", savetxt_third_fails)
    target = tmp_path / "out" / f"m{ext}"
    with pytest.raises(WriteError) as err:
        write_mesh(sample, target)
    reason = os.strerror(code).lower()
    assert reason in str(err.value).lower() and err.value.errno == code
    if ext == ".pts":  # the file that failed is named
        assert re.search(r"out/m\.\w+\.(surf|vtx)", str(err.value)) and "Fix:" in str(err.value)
    else:
        assert_clear_write_error(err, target, code)
    assert names(tmp_path) == []  # not even the folder the write created


def _truncate_after(real):
    def call(func, *args, target, **kwargs):
        real(func, *args, target=target, **kwargs)
        path = Path(args[-1])  # gmsh.write(file) / gmsh.view.write(view, file)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) * 2 // 3])

    return call


@pytest.mark.parametrize("ext", WRITE_FORMATS)
def test_native_writer_reporting_success_with_a_short_file(tmp_path, sample, ext, monkeypatch):
    """Gmsh (or any writer) returns normally but the file is short: the read-back refuses it."""
    target = tmp_path / f"m{ext}"
    write_mesh(sample, target)  # an earlier, good version
    before = snapshot(tmp_path)
    real_write, real_savetxt = atomic.write_data, np.savetxt
    monkeypatch.setattr(vtk, "write_data", lambda path, data: real_write(path, data[: len(data) // 2]))
    monkeypatch.setattr(gmsh, "_gmsh_call", _truncate_after(gmsh._gmsh_call))
    monkeypatch.setattr(np, "savetxt", lambda f, v, **kw: real_savetxt(f, v[: len(v) // 2], **kw))
    other = box(3, 1.0)
    with pytest.raises(WriteError, match="incomplete") as err:
        write_mesh(other, target)
    assert str(tmp_path / "m.") in str(err.value)  # names the file (openCARP: the one that reads back short)
    assert snapshot(tmp_path) == before  # the good version is untouched, no temporary file


def test_full_disk_reported_as_such_when_the_read_back_fails(tmp_path, sample, monkeypatch):
    monkeypatch.setattr(gmsh, "_gmsh_call", _truncate_after(gmsh._gmsh_call))
    monkeypatch.setattr(atomic, "free_bytes", lambda folder: 0)
    with pytest.raises(WriteError, match="no space left on device") as err:
        write_mesh(sample, tmp_path / "m.msh")
    assert_clear_write_error(err, tmp_path / "m.msh", errno.ENOSPC)
    assert names(tmp_path) == []


def test_check_space_uses_the_free_space_of_the_target_disk(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "free_bytes", lambda folder: 1000)
    atomic.check_space(tmp_path / "new" / "m.vtu", 999)
    with pytest.raises(WriteError, match=r"needs about 2\.0 KB but only 1000 bytes are free") as err:
        atomic.check_space(tmp_path / "new" / "m.vtu", 2000)
    assert err.value.errno == errno.ENOSPC


# ------------------------------------------------------ output path checks
def test_check_output_path(tmp_path):
    assert check_output_path(tmp_path / "m.vtu") == "vtu"
    assert check_output_path(tmp_path / "heart") == "carp"
    assert check_output_path(tmp_path / "new" / "deeper" / "m.msh") == "msh"  # can be created
    assert not (tmp_path / "new").exists()  # nothing created
    assert check_output_path(tmp_path / "t.csv", [".csv"]) == ".csv"
    assert check_output_path(tmp_path / "m.vtk", ["vtu", "vtk", ".csv"]) == "vtk"
    with pytest.raises(WriteError, match="is a folder") as err:
        check_output_path(tmp_path)
    assert err.value.errno == errno.EISDIR
    with pytest.raises(MeshFormatError, match=r"unknown mesh format '\.obj'"):
        check_output_path(tmp_path / "m.obj")
    with pytest.raises(MeshFormatError, match=r"cannot write '\.msh' here.*\.vtu, \.vtk"):
        check_output_path(tmp_path / "m.msh", ["vtu", "vtk"])
    with pytest.raises(MeshFormatError, match=r"unsupported output extension '\.txt'.*\.csv"):
        check_output_path(tmp_path / "t.txt", [".csv"])
    with pytest.raises(WriteError, match="does not exist") as err:
        check_output_path(tmp_path / "missing" / "m.vtu", create_dirs=False)
    assert err.value.errno == errno.ENOENT
    (tmp_path / "file").write_text("x")
    with pytest.raises(WriteError, match="is a file, not a folder"):
        check_output_path(tmp_path / "file" / "m.vtu")
    assert names(tmp_path) == ["file"]


def test_write_to_a_folder_is_refused_before_any_work(tmp_path, sample):
    (tmp_path / "out.vtu").mkdir()
    for path in (tmp_path / "out.vtu", tmp_path):
        with pytest.raises(WriteError, match="is a folder"):
            write_mesh(sample, path)
    assert names(tmp_path) == ["out.vtu"] and names(tmp_path / "out.vtu") == []


def test_unwritable_folder_is_refused_up_front(tmp_path, sample, monkeypatch):
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == tmp_path else real_access(p, mode))
    for path in (tmp_path / "m.vtu", tmp_path / "sub" / "m.msh", tmp_path / "h.pts"):
        with pytest.raises(WriteError, match="not writable") as err:
            check_output_path(path)
        assert err.value.errno == errno.EACCES
        with pytest.raises(WriteError, match="not writable"):
            write_mesh(sample, path)
    assert names(tmp_path) == []


def test_read_only_file_system(tmp_path, sample):
    folder = tmp_path / "ro"
    mount_tmpfs(folder, "ro,size=64k")
    try:
        with pytest.raises(WriteError, match="not writable"):
            check_output_path(folder / "m.vtu")
        for ext in WRITE_FORMATS:
            with pytest.raises(WriteError):
                write_mesh(sample, folder / f"m{ext}")
    finally:
        subprocess.run(["umount", str(folder)], check=False)


# ------------------------------------------------- truncated legacy .vtk
def _cuts(data: bytes, boundaries: bool = True) -> list[int]:
    """Byte positions to cut a file at: spread over the file, plus (``boundaries``) every line start of a
    section keyword (between two arrays: only files with ``otrbm_layout`` counts can tell those)."""
    starts = {m.start() + 1 for m in re.finditer(rb"\n(?=[A-Za-z_][A-Za-z_:]* )", data)}
    spread = {int(c) for c in np.linspace(0.01, 0.999, 40) * len(data)}
    cuts = spread | starts if boundaries else spread - starts - {c + 1 for c in starts} - {c - 1 for c in starts}
    return sorted(c for c in cuts if 0 < c < len(data) - 1)


@pytest.mark.parametrize("binary", [True, False])
def test_truncated_legacy_vtk_is_refused(tmp_path, sample, binary):
    path = tmp_path / "full.vtk"
    vtk.write_vtk(sample, path, binary=binary)
    data = path.read_bytes()
    cuts = _cuts(data)
    assert len(cuts) > 50
    for cut in cuts:
        (tmp_path / "cut.vtk").write_bytes(data[:cut])
        with pytest.raises(MeshFormatError, match=r"cut\.vtk.*(truncated|not a readable)"):
            read_mesh(tmp_path / "cut.vtk")
    assert read_mesh(path).n_tets == sample.n_tets


def test_legacy_vtk_that_vtk_misreads_gives_a_clean_error(tmp_path, sample):
    # meshio's legacy writer names uint8 arrays "vtktypeuint8", which VTK's reader does not know; VTK's message
    # may then quote the file's bytes (not UTF-8: the wrapper returned bytes and the check raised TypeError)
    import meshio

    points, tets = sample.points, sample.tets
    meshio.write(tmp_path / "u8.vtk", meshio.Mesh(points, [("tetra", tets)],
                                                  point_data={"flag": np.ones(len(points), np.uint8)}), binary=True)
    with pytest.raises(MeshFormatError, match=r"u8\.vtk: not a readable .*vtktypeuint8.*write \.vtu instead"):
        read_mesh(tmp_path / "u8.vtk")
    # also after VTK's global warning display was switched off (pyvista's headless plotting, otrbm.viz do
    # that): VTK then reported nothing and the file read "fine" without the array
    from vtkmodules.vtkCommonCore import vtkObject

    shown = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()
    try:
        with pytest.raises(MeshFormatError, match="vtktypeuint8"):
            read_mesh(tmp_path / "u8.vtk")
        assert vtkObject.GetGlobalWarningDisplay() == 0  # the caller's setting is restored
    finally:
        vtkObject.SetGlobalWarningDisplay(shown)
    data = {k: (v.astype(np.uint8) if v.dtype == bool else v) for k, v in sample.point_data.items()}
    meshio.write(tmp_path / "junk.vtk", meshio.Mesh(points, [("tetra", tets)], point_data=data), binary=True)
    with pytest.raises(MeshFormatError, match=r"junk\.vtk: not a readable") as err:
        read_mesh(tmp_path / "junk.vtk")
    assert str(err.value).isprintable() and "\ufffd" not in str(err.value)


def test_edited_and_resaved_vtk_is_not_mistaken_for_a_truncated_one(tmp_path, sample):
    """Another tool re-saves an otrbm file without some arrays (field data kept): it reads, minus those arrays."""
    import pyvista as pv

    vtk.write_vtk(sample, tmp_path / "m.vtk")
    size = (tmp_path / "m.vtk").stat().st_size
    assert (tmp_path / "m.vtk").read_bytes().split(b"\n")[1] == f"otrbm 2 bytes {size:020d}".encode()  # the title
    grid = pv.read(tmp_path / "m.vtk")
    for name in ("sheet", "face:area"):
        grid.cell_data.remove(name)
    grid.point_data.remove("flag")
    grid.save(tmp_path / "edited.vtk")  # VTK's own title: no size to check against
    back = read_mesh(tmp_path / "edited.vtk")
    assert set(back.cell_data) == set(sample.cell_data) - {"sheet"} and "flag" not in back.point_data
    assert back.tags == sample.tags and np.array_equal(back.cell_data["level"], sample.cell_data["level"])


def test_truncated_vtk_of_an_earlier_version_is_refused(tmp_path, sample):
    legacy_otrbm_grid(sample).save(tmp_path / "old.vtk")  # version 5.1, length-prefixed string arrays
    data = (tmp_path / "old.vtk").read_bytes()
    for cut in _cuts(data, boundaries=False):
        (tmp_path / "cut.vtk").write_bytes(data[:cut])
        with pytest.raises(MeshFormatError, match=r"cut\.vtk"):
            read_mesh(tmp_path / "cut.vtk")


def test_vtk_counts_that_disagree_are_refused(tmp_path, sample):
    vtk.write_vtk(sample, tmp_path / "m.vtk")
    data = (tmp_path / "m.vtk").read_bytes()
    n = sample.n_tets + sample.n_faces + 3
    bad = data.replace(f"CELL_TYPES {n}\n".encode(), f"CELL_TYPES {n - 1}\n".encode())
    (tmp_path / "bad.vtk").write_bytes(bad)
    with pytest.raises(MeshFormatError, match=f"CELL_TYPES declares {n - 1} cells but CELLS has {n}"):
        read_mesh(tmp_path / "bad.vtk")


@pytest.mark.parametrize("binary", [True, False])
def test_truncated_msh_is_refused(tmp_path, sample, binary):
    """Gmsh reads a file cut inside a data view without complaint (the view just goes missing)."""
    gmsh.write_msh(sample, tmp_path / "full.msh", binary=binary)
    data = (tmp_path / "full.msh").read_bytes()
    assert gmsh._truncation(tmp_path / "full.msh") is None
    boundaries = {m.start() for m in re.finditer(rb"\n\$[A-Z]", data)}  # cut between sections: undetectable
    cuts = [int(c) for c in np.linspace(0.02, 0.995, 40) * len(data)]
    cuts = [c for c in cuts if not any(0 <= c - b <= 1 for b in boundaries)]
    for cut in cuts:
        (tmp_path / "cut.msh").write_bytes(data[:cut])
        with pytest.raises(MeshFormatError, match=r"cut\.msh.*(truncated|Gmsh)"):
            read_mesh(tmp_path / "cut.msh")
    back = read_mesh(tmp_path / "full.msh")  # ASCII: Gmsh prints 16 digits
    np.testing.assert_allclose(back.cell_data["sheet"], sample.cell_data["sheet"], rtol=0 if binary else 1e-15)


def _grid_with_field(sample, key, value, drop=None):
    grid = to_pyvista(sample)
    if drop:
        for k in [k for k in grid.field_data.keys() if k.startswith(drop)]:
            grid.field_data.remove(k)
    grid.field_data[key] = value
    return grid


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("otrbm_array_shapes", np.array(["point:tensor=4,4"]), r"shape \(4, 4\) per row, but the file has 9"),
        ("otrbm_array_shapes", np.array(["point:tensor=3,x"]), "is not KIND:NAME=D1,D2"),
        ("otrbm_array_shapes", np.array(["tensor"]), "is not KIND:NAME=D1,D2"),
        ("otrbm_tag_names", np.array(["x0=ten"]), "is not NAME=NUMBER"),
        ("shape:point:tensor", np.array([4, 4], np.int32), r"shape \(4, 4\) per row"),
        ("shape:point:tensor", np.array([0], np.int32), "not a valid array shape"),
        ("shape:nowhere:tensor", np.array([3, 3], np.int32), "is not shape:point|cell|face:NAME"),
        ("tag:x0", np.array([1.5, 2.0]), "is not valid otrbm metadata"),
        ("tag:x0", np.array([1, 2, 3], np.int32), "is not valid otrbm metadata"),
    ],
)
@pytest.mark.parametrize("ext", [".vtu", ".vtk"])
def test_damaged_metadata_is_a_clear_error(tmp_path, sample, key, value, message, ext):
    grid = _grid_with_field(sample, key, value, drop="shape:point:tensor" if "shape" in key else None)
    grid.save(tmp_path / f"bad{ext}")
    with pytest.raises(MeshFormatError, match=message) as err:
        read_mesh(tmp_path / f"bad{ext}")
    assert f"bad{ext}" in str(err.value) and "Fix:" in str(err.value) or "valid array shape" in str(err.value)


# ------------------------------------------------------------ temp files
def test_temporary_names_follow_the_target(tmp_path):
    with atomic_path(tmp_path / "fibers.vtu") as tmp:
        assert tmp.parent == tmp_path
        assert re.fullmatch(rf"\.fibers\.vtu{re.escape(TMP_MARK)}{os.getpid()}-[0-9a-f]{{8}}-\d+\.vtu", tmp.name)
        assert tmp.exists()
        tmp.write_text("x")
    assert names(tmp_path) == ["fibers.vtu"]


KILLED_WRITER = textwrap.dedent(
    """
    import os, signal, sys
    from otrbm.io.atomic import atomic_path
    with atomic_path(sys.argv[1]) as tmp:
        tmp.write_bytes(b"partial")
        os.kill(os.getpid(), getattr(signal, sys.argv[2]))
    """
)


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_next_write_removes_temporary_files_of_killed_writers(tmp_path, sample, sig):
    target = tmp_path / "m.vtu"
    left = []
    for _ in range(2):  # the second writer already removes the first one's temporary file
        r = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(target), sig], capture_output=True)
        assert r.returncode == -getattr(signal, sig)
        left.append(names(tmp_path))
    assert all(len(n) == 1 and TMP_MARK in n[0] for n in left) and left[0] != left[1]
    write_mesh(sample, target)
    assert names(tmp_path) == ["m.vtu"]


def test_temporary_files_of_live_processes_and_other_hosts_are_kept(tmp_path):
    target = tmp_path / "m.vtu"
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        mine = tmp_path / f".m.vtu{TMP_MARK}{live.pid}-{atomic._HOST}-0.vtu"
        nested = tmp_path / f"..n.vtu{TMP_MARK}{live.pid}-{atomic._HOST}-3.vtu{TMP_MARK}{live.pid}-{atomic._HOST}-4.vtu"
        other_host = tmp_path / f".m.vtu{TMP_MARK}{live.pid}-{'0' * 8 if atomic._HOST != '0' * 8 else '1' * 8}-0.vtu"
        not_ours = tmp_path / f".m.vtu.tmp-{live.pid}-{atomic._HOST}-0.vtu"
        for p in (mine, nested, other_host, not_ours):
            p.write_text("x")
        assert clean_stale(target) == []
        live.kill()
        live.wait()
        assert sorted(clean_stale(target)) == sorted([mine, nested])  # any target of the folder
        assert names(tmp_path) == sorted([other_host.name, not_ours.name])
    finally:
        if live.poll() is None:
            live.kill()
            live.wait()


def test_failed_write_removes_its_temporary_file_and_new_folders(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "new" / "deep" / "x.vtu") as tmp:
            tmp.write_text("partial")
            raise RuntimeError("interrupted")
    with pytest.raises(KeyboardInterrupt):
        with atomic_paths([tmp_path / "a" / "1.txt", tmp_path / "b" / "2.txt"]) as tmps:
            tmps[0].write_text("partial")
            raise KeyboardInterrupt
    assert names(tmp_path) == []


# ------------------------------------------------------------- file sets
def carp_mesh(n: int, fibres: bool, tag_names: tuple[str, ...]) -> object:
    m = box(n, 1.0)
    m = m.relabel({name: [old] for name, old in zip(tag_names, ["x0", "x1", "y0", "y1", "z0", "z1"])})
    if fibres:
        m.cell_data["fiber"] = np.tile([1.0, 0.0, 0.0], (m.n_tets, 1))
        m.point_sets["lv_apex"] = np.array([0])
    return m


@pytest.mark.parametrize("fail_at", [1, 4, 5, 8, 12])
def test_publish_failure_restores_the_previous_set(tmp_path, monkeypatch, fail_at):
    """Publishing = 4 files of the old set moved aside, then 8 renames: a failure at any of them undoes all."""
    write_mesh(carp_mesh(2, True, ("lv_endo", "epi")), tmp_path / "h.pts")
    before = snapshot(tmp_path)
    real_replace, calls = os.replace, []

    def replace_fails_once(src, dst):
        calls.append(dst)
        if len(calls) == fail_at:
            raise OSError(errno.EIO, os.strerror(errno.EIO), str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace_fails_once)
    with pytest.raises(WriteError, match="input/output error"):
        write_mesh(carp_mesh(3, False, ("rv_endo", "base", "epi")), tmp_path / "h.pts")
    assert snapshot(tmp_path) == before  # every file as it was: no mix, no temporary, backup or lock file
    calls.clear()
    monkeypatch.setattr(os, "replace", lambda src, dst: calls.append(dst) or real_replace(src, dst))
    write_mesh(carp_mesh(3, False, ("rv_endo", "base", "epi")), tmp_path / "h.pts")  # now it works
    assert len(calls) == 12 and set(names(tmp_path)) - set(before) == {"h.rv_endo.surf", "h.base.surf"}


def test_failure_while_staging_keeps_the_previous_set(tmp_path, monkeypatch):
    write_mesh(carp_mesh(2, True, ("lv_endo", "epi")), tmp_path / "h.pts")
    before = snapshot(tmp_path)
    real, calls = np.savetxt, []

    def savetxt_then_fail(fname, *args, **kwargs):
        calls.append(fname)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(fname))
        return real(fname, *args, **kwargs)

    monkeypatch.setattr(np, "savetxt", savetxt_then_fail)
    with pytest.raises(WriteError, match="no space left on device"):
        write_mesh(carp_mesh(3, False, ("rv_endo",)), tmp_path / "h.pts")
    assert snapshot(tmp_path) == before


def test_a_write_replaces_the_whole_opencarp_set(tmp_path):
    write_mesh(carp_mesh(2, True, ("lv_endo", "epi", "stale")), tmp_path / "h.pts")
    assert "h.lon" in names(tmp_path) and "h.stale.surf" in names(tmp_path)
    (tmp_path / "h.notes.txt").write_text("not part of the mesh")  # left alone
    new = carp_mesh(2, False, ("rv_endo",))
    write_mesh(new, tmp_path / "h")
    expected = {"h.pts", "h.elem", "h.notes.txt"} | {f"h.{t}.surf" for t in new.tags}
    assert set(names(tmp_path)) == expected
    back = read_mesh(tmp_path / "h")
    assert set(back.tags) == set(new.tags) and back.point_sets == {} and "fiber" not in back.cell_data


def _set_of(mesh) -> set[str]:
    files = {"h.pts", "h.elem"} | {f"h.{t}.surf" for t in mesh.tags} | {f"h.{p}.vtx" for p in mesh.point_sets}
    return files | ({"h.lon"} if "fiber" in mesh.cell_data else set())


def test_concurrent_writers_never_leave_a_mix(tmp_path, monkeypatch):
    a = carp_mesh(2, True, ("lv_endo", "epi"))
    b = carp_mesh(3, False, ("rv_endo", "base", "septum", "apex_cap"))
    real_replace = os.replace

    def slow_replace(src, dst):  # widen the publish window: without the lock the sets interleave
        time.sleep(0.003)
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", slow_replace)
    errors = []

    def writer(mesh, barrier):
        try:
            barrier.wait()
            write_mesh(mesh, tmp_path / "h.pts")
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    for _ in range(6):
        barrier = threading.Barrier(2)
        threads = [threading.Thread(target=writer, args=(m, barrier)) for m in (a, b)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert errors == []
        found = set(names(tmp_path))
        assert found in (_set_of(a), _set_of(b)), found
        back = read_mesh(tmp_path / "h")
        winner = a if found == _set_of(a) else b
        assert back.n_points == winner.n_points and set(back.tags) == set(winner.tags)


LOCK_HOLDER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from otrbm.io.fileset import _locked
    with _locked([Path(sys.argv[1])]):
        print("locked", flush=True)
        time.sleep(1.0)
    """
)


def test_the_publish_lock_works_across_processes(tmp_path):
    m = carp_mesh(2, False, ("lv_endo",))
    holder = subprocess.Popen(
        [sys.executable, "-c", LOCK_HOLDER, str(tmp_path / "h.pts")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        start = time.monotonic()
        write_mesh(m, tmp_path / "h.pts")  # waits for the other process to publish
        assert time.monotonic() - start > 0.5
    finally:
        holder.wait()
    assert set(names(tmp_path)) == _set_of(m)  # lock files removed


def test_atomic_paths_publishes_together_and_rejects_duplicates(tmp_path):
    targets = [tmp_path / "a.txt", tmp_path / "sub" / "b.csv"]
    with atomic_paths(targets) as tmps:
        assert [t.suffix for t in tmps] == [".txt", ".csv"]
        for tmp in tmps:
            tmp.write_text(tmp.suffix)
            assert not any(t.exists() for t in targets)  # nothing appears before the end
    assert targets[0].read_text() == ".txt" and targets[1].read_text() == ".csv"
    with pytest.raises(MeshFormatError, match="given twice"):
        with atomic_paths([tmp_path / "a.txt", tmp_path / "." / "a.txt"]):
            pass
    assert names(tmp_path) == ["a.txt", "sub"] and names(tmp_path / "sub") == ["b.csv"]
