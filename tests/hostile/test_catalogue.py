"""Run every row of the hostile catalogue (:mod:`hostile.catalogue`) and check what it must and must not do."""

from __future__ import annotations

import dataclasses
import errno
import fnmatch
import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hostile.catalogue import BADNAME, LONG, LONGNAME, MODES, README, ROWS, Row, readme_text

ROOT = Path(__file__).resolve().parents[2]
TRACEBACK = "Traceback (most recent call last)"
WARNING = re.compile(r"\b\w*Warning: ")
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
#: as root, "user" rows run without the capabilities that bypass file permissions
UNPRIVILEGED = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--"]


# ----------------------------------------------------------------------------------------- setups
def _src(cwd: Path, shared: Path, name: str) -> Path:
    return cwd / name if (cwd / name).exists() else shared / name


def _heart():
    from conftest import shared_heart

    return shared_heart(3.0)


def setup_step(step: tuple, cwd: Path, shared: Path) -> None:
    """Make what one setup step of a row describes, in ``cwd``."""
    kind, *args = step
    from otrbm.io import write_mesh

    if kind == "text":
        (cwd / args[0]).write_text(args[1].replace("{LONG}", LONG), encoding="utf-8")
    elif kind == "junk":
        (cwd / args[0]).write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    elif kind == "mkdir":
        (cwd / args[0]).mkdir()
    elif kind == "copy":
        shutil.copy(_src(cwd, shared, args[0]), cwd / args[1])
    elif kind == "symlink":
        os.symlink(args[0], cwd / args[1])
    elif kind == "chmod":
        os.chmod(cwd / args[0], args[1])
    elif kind == "fifo":
        os.mkfifo(cwd / args[0])
    elif kind == "remove":
        os.unlink(cwd / args[0])
    elif kind == "carp":
        write_mesh(_heart(), cwd / f"{args[0]}.pts")
    elif kind == "convert":
        write_mesh(_heart(), cwd / args[0])
    elif kind == "truncate":
        data = _src(cwd, shared, args[0]).read_bytes()
        (cwd / args[1]).write_bytes(data[: len(data) // 2])
    elif kind == "damage":  # a block of ``args[3]`` bytes inside array ``args[2]``'s base64 (a disk or transfer error)
        data = _src(cwd, shared, args[0]).read_bytes()
        at = data.index(b"\n", data.index(f'Name="{args[2]}"'.encode())) + 20
        (cwd / args[1]).write_bytes(data[:at] + args[3] * 40 + data[at + 40:])
    elif kind == "nan_pts":
        lines = (cwd / args[0]).read_text().split("\n")
        lines[1] = "nan nan nan"
        (cwd / args[0]).write_text("\n".join(lines))
    elif kind == "surface_vtu":
        import pyvista as pv

        m = _heart()
        faces = np.column_stack([np.full(m.n_faces, 3), m.faces]).ravel()
        pv.UnstructuredGrid(faces, np.full(m.n_faces, 5, np.uint8), m.points).save(cwd / args[0])
    elif kind == "empty_tag":
        m = _heart()
        name = args[1]
        other = next(t for t in m.tags if t != name)
        m.face_tags[m.face_tags == m.tags[name]] = m.tags[other]
        write_mesh(m, cwd / args[0])
    elif kind == "swap_tags":
        m = _heart()
        a, b = args[1], args[2]
        m.tags[a], m.tags[b] = m.tags[b], m.tags[a]
        write_mesh(m, cwd / args[0])
    elif kind == "epi_patch":  # a 15 mm patch of the LV free-wall epicardium given tag args[1]
        from otrbm.mesh.anatomy import centroid

        m = _heart()
        epi = np.flatnonzero(m.face_mask("epi"))
        c = m.points[m.faces[epi]].mean(axis=1)
        far = c[np.argmin(c @ (centroid(m, "rv_endo") - centroid(m, "lv_endo")))]
        m.face_tags[epi[np.linalg.norm(c - far, axis=1) < 7.5]] = m.tags[args[1]]
        write_mesh(m, cwd / args[0])
    elif kind == "scale":
        from otrbm.io import read_mesh

        m = read_mesh(_src(cwd, shared, args[0]))
        m.points = m.points * float(args[2])
        write_mesh(m, cwd / args[1])
    elif kind == "mirror":
        m = _heart()
        m.points = m.points * np.array([-1.0, 1.0, 1.0])
        m.tets = m.tets[:, [0, 2, 1, 3]]  # keep the tets positively oriented
        write_mesh(m, cwd / args[0])
    elif kind == "newline_tag":
        from otrbm.meshing.shapes import box

        base = args[0]
        write_mesh(box(2, 1.0), cwd / f"{base}.pts")
        os.rename(cwd / f"{base}.x0.surf", cwd / f"{base}.bad\nname.surf")
    else:  # pragma: no cover - a typo in the table
        raise ValueError(f"unknown setup step {step}")


# ----------------------------------------------------------------------------------------- faults
def apply_fault(name: str, monkeypatch) -> None:
    """Inject a failure of the environment (or a bug) for an in-process row."""
    import otrbm.cli.outputs as outputs
    import otrbm.io as io

    def raising(exc):
        def f(*args, **kwargs):
            raise exc
        return f

    real_write = io.write_mesh
    if name == "enospc-json":
        monkeypatch.setattr(outputs, "write_json",
                            raising(OSError(errno.ENOSPC, "No space left on device", "s.json")))
    elif name == "enospc-carp":
        def write(mesh, path, *a, **k):
            if str(path).endswith(".pts"):
                raise OSError(errno.ENOSPC, "No space left on device", str(path))
            return real_write(mesh, path, *a, **k)
        monkeypatch.setattr(io, "write_mesh", write)
    elif name == "eexist-write":
        monkeypatch.setattr(io, "write_mesh", raising(FileExistsError(errno.EEXIST, "File exists", "o.vtu")))
    elif name.endswith("-read"):
        code = {"eio": errno.EIO, "eacces": errno.EACCES, "eisdir": errno.EISDIR, "enoent": errno.ENOENT,
                "enametoolong": errno.ENAMETOOLONG}[name[: -len("-read")]]
        monkeypatch.setattr(io, "read_mesh", raising(OSError(code, os.strerror(code), "heart.vtu")))
    elif name == "memory-fibers":
        from otrbm.rules import methods

        m = methods.METHODS["otrbm"]
        monkeypatch.setitem(methods.METHODS, "otrbm", dataclasses.replace(m, compute=raising(MemoryError())))
    elif name == "memory-generate":
        import otrbm.meshing.heart as heart

        monkeypatch.setattr(heart, "generate_heart", raising(MemoryError()))
    elif name == "bug-info":
        import otrbm.cli.cmd_info as cmd_info

        monkeypatch.setattr(cmd_info, "mesh_info", raising(TypeError("unsupported operand")))
    else:  # pragma: no cover
        raise ValueError(f"unknown fault {name}")


# ------------------------------------------------------------------------------------------ running
def expand(argv: tuple[str, ...]) -> list[str]:
    return [a.replace("{LONGNAME}", LONGNAME).replace("{LONG}", LONG).replace("{BADNAME}", BADNAME) for a in argv]


def command(argv: list[str]) -> list[str]:
    return [sys.executable, "-m", "otrbm.cli.main", *argv]


def environment(cwd: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("OTRBM_")}
    env.update(MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=str(ROOT / "src"))
    return env


def run_inproc(row: Row, argv: list[str], cwd: Path, monkeypatch, capsys) -> tuple[int, str, str]:
    from otrbm.cli.main import main

    monkeypatch.chdir(cwd)
    if row.fault:
        apply_fault(row.fault, monkeypatch)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: --help, usage errors
        code = exc.code if isinstance(exc.code, int) else 2
    out, err = capsys.readouterr()
    return code, out, err


def run_subprocess(row: Row, argv: list[str], cwd: Path, as_user: bool = False) -> tuple[int, str, str]:
    env = environment(cwd)
    cmd = (UNPRIVILEGED if as_user else []) + command(argv)
    if row.mode in ("pipe", "pipe-line"):
        p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        if row.mode == "pipe-line":
            p.stdout.readline()
        p.stdout.close()
        err = p.stderr.read().decode("utf-8", "replace")
        return p.wait(timeout=120), "", err
    if row.mode in ("sigterm", "sigint"):
        p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = []
        deadline = time.monotonic() + 120
        for line in p.stderr:  # wait until the time loop runs
            lines.append(line)
            if line.startswith("dt = ") or time.monotonic() > deadline:
                break
        time.sleep(1.0)
        p.send_signal(signal.SIGTERM if row.mode == "sigterm" else signal.SIGINT)
        out, err = p.communicate(timeout=120)
        return p.returncode, out, "".join(lines) + err
    if row.mode == "concurrent":
        procs = [subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for _ in range(2)]
        results = [p.communicate(timeout=120) for p in procs]
        codes = {p.returncode for p in procs}
        code = codes.pop() if len(codes) == 1 else max(p.returncode for p in procs)
        return code, "".join(r[0] for r in results), "".join(r[1] for r in results)
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    return p.returncode, p.stdout, p.stderr


def snapshot(folder: Path) -> dict[str, tuple]:
    """``{relative path: (kind, size, mtime)}`` of everything under ``folder`` (links not followed)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = os.lstat(p)
            rel = str(p.relative_to(folder))
            out[rel] = ("dir", 0, 0) if p.is_dir() and not p.is_symlink() else ("file", st.st_size, st.st_mtime_ns)
    return out


def top(rel: str) -> str:
    return rel.split(os.sep, 1)[0]


def extra_check(check: str, cwd: Path, out: str, err: str) -> None:
    from otrbm.io import read_mesh

    kind, _, arg = check.partition(":")
    if kind == "mesh":
        assert read_mesh(cwd / arg).n_tets > 0
    elif kind == "json":
        json.loads((cwd / arg).read_text())
    elif kind == "file":
        assert (cwd / arg).is_file(), arg
    elif kind == "absent":
        assert not (cwd / arg).exists(), arg
    elif kind == "short-err":
        assert len(err) < 5000, f"the message echoes {len(err)} characters"
    elif kind == "stdout-json":
        json.loads(out)
    elif kind == "dev-clean":
        assert not [n for n in os.listdir("/dev") if n.startswith(("full.", "null."))]
    else:  # pragma: no cover
        raise ValueError(check)


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_hostile_input(row: Row, tmp_path, shared_files, monkeypatch, capsys):
    devices = [a for a in row.argv if a.startswith("/dev/")]
    if any(not os.path.exists(d) for d in devices):
        pytest.skip(f"no {devices} here")
    as_user = row.mode == "user" and IS_ROOT
    if as_user and not shutil.which(UNPRIVILEGED[0]):
        pytest.skip("running as root without setpriv: file permissions cannot be tested")
    cwd = tmp_path / "work"
    cwd.mkdir()
    try:
        for name in row.files:
            shutil.copy(shared_files / name, cwd / name)
        for step in row.setup:
            setup_step(step, cwd, shared_files)
        before = snapshot(cwd)
        argv = expand(row.argv)
        t0 = time.monotonic()
        if row.mode == "inproc" or (row.mode == "user" and not IS_ROOT):
            code, out, err = run_inproc(row, argv, cwd, monkeypatch, capsys)
        else:
            code, out, err = run_subprocess(row, argv, cwd, as_user=as_user)
        seconds = time.monotonic() - t0
        after = snapshot(cwd)
        shown = f"exit {code}\n--- stdout\n{out[-3000:]}\n--- stderr\n{err[-3000:]}"
        assert code in row.codes, shown
        assert row.message in out + err, shown
        assert TRACEBACK not in err and TRACEBACK not in out, shown
        assert not WARNING.search(err), shown
        if row.max_seconds is not None:
            assert seconds < row.max_seconds, f"took {seconds:.1f} s: the problem is found too late"
        # nothing but the intended outputs; no temporary or lock file; no input changed
        stray = [p for p in after if ".otrbm-tmp-" in p or p.endswith(".otrbm-lock")]
        assert not stray, stray
        changed = {p for p in set(before) | set(after) if before.get(p) != after.get(p)}
        tops = {top(p) for p in changed}
        allowed = {t for t in tops if any(fnmatch.fnmatchcase(t, pat) for pat in row.outputs)}
        assert tops == allowed, f"unexpected changes {sorted(tops - allowed)}\n{shown}"
        for pat in row.outputs:
            assert any(fnmatch.fnmatchcase(t, pat) for t in tops), f"output {pat} missing\n{shown}"
        for check in row.checks:
            extra_check(check, cwd, out, err)
    finally:
        for dirpath, dirnames, filenames in os.walk(cwd):  # chmod'ed files must not block tmp_path clean-up
            for name in dirnames + filenames:
                p = Path(dirpath) / name
                if not p.is_symlink() and not stat.S_ISFIFO(os.lstat(p).st_mode):
                    os.chmod(p, 0o755)


# ----------------------------------------------------------------------------------------- the table
def test_rows_are_unique_and_valid():
    ids = [r.id for r in ROWS]
    assert len(ids) == len(set(ids)), [i for i in ids if ids.count(i) > 1]
    for r in ROWS:
        assert r.mode in MODES, r.id
        assert set(r.codes) <= {0, 1, 2, 3, 4, 130, 141, 143}, r.id
        assert r.message or r.mode.startswith("pipe") or r.mode == "concurrent", r.id
        assert not r.outputs or set(r.codes) <= {0, 3}, f"{r.id}: a failure has no outputs"


def test_readme_is_up_to_date():
    assert README.read_text(encoding="utf-8") == readme_text(), \
        "tests/hostile/README.md is stale: run `python tests/hostile/catalogue.py`"
