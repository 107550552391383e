"""Outputs of the CLI commands: checked before any work, written all together and atomically.

1. :func:`check_outputs` before any computation: every output path can be written
   (:func:`otrbm.io.check_output_path`: not a folder, known extension, writable folder),
   is not a device, pipe or socket, no two outputs are the same file and no output is
   one of the inputs;
2. :class:`OutputSet` collects what the command writes (meshes in any format, including
   openCARP sets, text, JSON, staged folders) and publishes all of it together with
   :func:`otrbm.io.atomic.atomic_paths`: all files appear or none, and an error or a
   signal (Ctrl-C, SIGTERM) leaves no partial or temporary file.

Only the standard library is imported at module level (``otrbm --help`` starts fast).
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import MeshFormatError

#: openCARP files written for a mesh at a base name (tag files ``<base>.<tag>.surf/.vtx`` come on top)
CARP_FILES = (".pts", ".elem", ".lon")


def check_tag_names(mesh, *targets: str | os.PathLike | None) -> None:
    """Refuse tag names that the output formats of ``targets`` cannot hold (before any long computation).

    No format keeps a line break or another control character in a name (VTK turns it into a
    space, Gmsh writes a file it cannot read back, openCARP puts it in a file name); openCARP
    names (``<base>.<tag>.surf``) have no dots or slashes either, Gmsh names no double quote.
    """
    from ..io import detect_format

    for target in targets:
        if target is None:
            continue
        fmt = detect_format(target, reading=False)
        for name in [*mesh.tags, *mesh.point_sets]:
            control = any(ord(c) < 32 or ord(c) == 127 for c in name)
            if not name or control or (fmt == "carp" and ("." in name or "/" in name or "\\" in name)) or (
                    fmt == "msh" and '"' in name):
                rule = {"carp": "part of an openCARP file name (<base>.<tag>.surf: no dots, slashes, line breaks "
                                "or other control characters)",
                        "msh": "a Gmsh physical name (no line breaks, control characters or double quotes)"}.get(
                    fmt, "a tag name in a mesh file (no line breaks or other control characters)")
                from ..config import echo

                raise MeshFormatError(
                    f"{shown(target)}: the tag name {echo(name)} cannot be {rule}. Fix: rename the tag in the source "
                    "file (or map it onto an otrbm name with --labels, e.g. --labels epi=<its number>)")


def shown(path: str | os.PathLike | None, limit: int = 100) -> str:
    """``path`` for a message (a very long one is cut in the middle)."""
    text = os.fspath(path) if path is not None else ""
    text = text.decode("utf-8", "replace") if isinstance(text, bytes) else text
    return text if len(text) <= limit else f"{text[:limit - 30]}...[{len(text) - limit + 10} characters]..." \
        f"{text[-20:]}"


# ------------------------------------------------------------------- outputs
@dataclass
class Output:
    """An output a command will write: ``path``, the ``kinds`` it may be (see
    :func:`otrbm.io.check_output_path`; ``"folder"`` for a folder of files), the option
    naming it (for messages) and, for folders, the file names it will hold."""

    path: Path
    kinds: tuple[str, ...] | None = None
    option: str = "-o"
    files: tuple[str, ...] = ()


def output(path: str | os.PathLike | None, kinds: Sequence[str] | str | None = None, option: str = "-o",
           files: Sequence[str] = ()) -> Output | None:
    """An :class:`Output` (``None`` when ``path`` is ``None``)."""
    if path is None:
        return None
    kinds = (kinds,) if isinstance(kinds, str) else (tuple(kinds) if kinds is not None else None)
    return Output(Path(path), kinds, option, tuple(files))


def _key(path: Path) -> str:
    return os.path.normcase(os.path.realpath(os.path.abspath(path)))


def _same(a: Path, b: Path) -> bool:
    if _key(a) == _key(b):
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _check_name_length(path: Path, option: str) -> None:
    for part in path.parts:
        if len(os.fsencode(part)) > 200:  # NAME_MAX is 255 on most file systems; temporaries add ~40
            raise MeshFormatError(
                f"{option} {shown(path)}: a file or folder name of {len(part)} characters is too long "
                "(at most 200 here: the file system allows 255 and temporary names add to it). "
                "Fix: use a shorter name")


def _check_not_special(path: Path, option: str) -> None:
    try:
        st = os.stat(path)
    except OSError:
        return
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        kind = ("a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a pipe" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else
                "not a regular file")
        raise MeshFormatError(f"{option} {shown(path)} is {kind}, not a file. "
                              "Fix: give a file name in a folder you own (e.g. out/heart.vtu)")


def _folder_check(out: Output) -> None:
    from ..io.atomic import check_output_dir

    path = out.path
    if path.exists() and not path.is_dir():
        raise MeshFormatError(f"{out.option} {shown(path)}: exists and is a file, not a folder. "
                              "Fix: give a folder name (it is created), or remove the file")
    for name in out.files[:1] or ("x",):
        check_output_dir(path / name)  # writable (or creatable) folder


def expand(out: Output, kind: str | None) -> list[Path]:
    """The files an output stands for: openCARP base -> ``.pts``, ``.elem``, ``.lon``; a folder -> its files."""
    if kind == "folder":
        return [out.path / f for f in out.files]
    if kind == "carp":
        from ..io.carp import carp_base

        base = carp_base(out.path)
        return [base.with_name(base.name + s) for s in CARP_FILES]
    return [out.path]


def input_files(spec: str | os.PathLike | None) -> list[Path]:
    """The files an input stands for (an openCARP base name: its ``.pts``, ``.elem``, ``.lon``)."""
    if spec is None or (isinstance(spec, str) and spec.startswith("builtin:")):
        return []
    path = Path(spec)
    files = [path]
    if path.name and path.suffix.lower() in (".pts", ".elem", ".lon", ".carp", ""):  # "." or "/" is no base name
        base = path.with_suffix("") if path.suffix else path
        files += [base.with_name(base.name + s) for s in CARP_FILES]
    return files


def check_outputs(outputs: Iterable[Output | None], inputs: Iterable[str | os.PathLike | None] = ()) -> list[str]:
    """Check every output before any work (see the module docstring); returns their kinds.

    Raises :class:`~otrbm.errors.MeshFormatError` (or :class:`~otrbm.io.WriteError`, one)
    naming the option, the path, the problem and the fix.
    """
    from ..io import check_output_path

    outs = [o for o in outputs if o is not None]
    for i, out in enumerate(outs):  # the same path twice, before anything else is said about it
        for other in outs[:i]:
            if _same(out.path, other.path):
                which = f"{other.option} and {out.option}" if other.option != out.option else out.option
                raise MeshFormatError(f"{which} both write {shown(out.path)}. Fix: give each output "
                                      "its own file name")
    kinds = []
    for out in outs:
        _check_name_length(out.path, out.option)
        _check_not_special(out.path, out.option)
        if out.kinds == ("folder",):
            _folder_check(out)
            kinds.append("folder")
            continue
        try:
            kind = check_output_path(out.path, out.kinds)
        except MeshFormatError as exc:
            if isinstance(exc, OSError) or out.option == "-o":
                raise
            raise MeshFormatError(f"{out.option} {exc}") from None
        if kind == "carp":
            from ..io.carp import carp_base

            base = carp_base(out.path)
            _check_not_special(base, out.option)
            for suffix in CARP_FILES:
                _check_not_special(base.with_name(base.name + suffix), out.option)
        kinds.append(kind)
    seen: list[tuple[Path, Output]] = []
    for out, kind in zip(outs, kinds):
        for f in expand(out, kind):
            for g, other in seen:
                if _same(f, g):
                    which = f"{other.option} and {out.option}" if other.option != out.option else out.option
                    raise MeshFormatError(
                        f"{which} both write {shown(f)}. Fix: give each output its own file name")
            seen.append((f, out))
    ins = [p for spec in inputs for p in input_files(spec)]
    for f, out in seen:
        for p in ins:
            if _same(f, p):
                raise MeshFormatError(
                    f"{out.option} {shown(f)} is also an input of this command: writing it would replace "
                    "the input. Fix: write to another file (and rename it afterwards if you want to replace "
                    "the input)")
    return kinds


class OutputSet:
    """What a command writes, published together: all files appear, or none (see the module docstring).

    ``add_mesh`` (any format; an openCARP set is staged in a temporary folder and published
    with the rest), ``add_text``, ``add_json``, ``add_file`` (a callback writing the
    temporary path), ``add_folder`` (files already written into a staging folder from
    :meth:`staging_folder`). :meth:`publish` writes everything. Use it as a context manager
    (``with OutputSet() as outs:``) so that staging folders are removed on any failure.
    """

    def __init__(self) -> None:
        self._items: list[tuple[str, Path, Any]] = []
        self._stages: list[Path] = []

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()  # staging folders never outlive the command, whatever happened

    def add_mesh(self, mesh, path: str | os.PathLike, regions: Any = None, compression: str | None = None) -> None:
        """Write ``mesh`` at ``path`` (format from the extension; openCARP base names too).

        ``regions``: openCARP ``.elem`` region ids (a TOML file or a dict; see :func:`otrbm.io.carp.write_carp`);
        ``compression``: of a ``.vtu`` (:data:`otrbm.io.vtk.COMPRESSIONS`).
        """
        self._items.append(("mesh", Path(path), (mesh, regions, compression)))

    def add_text(self, path: str | os.PathLike, text: str) -> None:
        """Write UTF-8 ``text`` at ``path``."""
        self._items.append(("file", Path(path), lambda tmp: Path(tmp).write_text(text, encoding="utf-8")))

    def add_json(self, path: str | os.PathLike, data: Any) -> None:
        """Write ``data`` as JSON (numpy values as numbers, NaN/inf as null)."""
        self._items.append(("file", Path(path), lambda tmp: write_json(tmp, data)))

    def add_file(self, path: str | os.PathLike, write: Callable[[Path], Any]) -> None:
        """Write ``path`` with ``write(tmp)`` (it must write the temporary path it is given)."""
        self._items.append(("file", Path(path), write))

    def staging_folder(self, near: str | os.PathLike) -> Path:
        """A fresh, empty temporary folder on the file system of ``near`` (removed after :meth:`publish`)."""
        from ..io.atomic import existing_ancestor, temp_name

        target = Path(near)
        base = existing_ancestor(Path(os.path.abspath(target)).parent)
        _clean_stale_stages(base)
        stage = temp_name(base / (target.name or "out"), suffix=STAGE_SUFFIX)
        stage.mkdir()
        self._stages.append(stage)
        return stage

    def add_folder(self, folder: str | os.PathLike, stage: Path, stale: Callable[[str], bool] | None = None) -> None:
        """Publish the files of ``stage`` into ``folder``; existing files there for which ``stale(name)`` is
        true (and that are not replaced) are removed."""
        self._items.append(("folder", Path(folder), (stage, stale)))

    def discard(self) -> None:
        """Remove the staging folders."""
        import shutil

        for stage in self._stages:
            shutil.rmtree(stage, ignore_errors=True)
        self._stages = []

    def publish(self) -> list[Path]:
        """Write and publish everything (all or nothing); returns the files published."""
        from ..io import detect_format, write_mesh
        from ..io.atomic import atomic_paths

        targets: list[Path] = []
        fills: list[tuple[str, Any]] = []
        stale: list[Path] = []
        try:
            for kind, path, what in self._items:
                if kind == "mesh":
                    what, regions, compression = what
                    check_tag_names(what, path)
                if kind == "mesh" and detect_format(path, reading=False) == "carp":
                    from ..io.carp import carp_base

                    base = carp_base(path)
                    stage = self.staging_folder(base)
                    try:
                        write_mesh(what, stage / (base.name + ".pts"), regions=regions)
                    except OSError as exc:  # WriteError passes as it is
                        from ..io.atomic import write_error

                        raise write_error(base.with_name(base.name + ".pts"), exc) from None
                    names = sorted(os.listdir(stage))
                    for name in names:
                        targets.append(base.with_name(name))
                        fills.append(("move", stage / name))
                    stale += _stale_carp(base, names)
                elif kind == "mesh":
                    targets.append(path)
                    fills.append(("call", lambda tmp, m=what, c=compression: write_mesh(m, tmp, compression=c)))
                elif kind == "folder":
                    stage, is_stale = what
                    names = sorted(os.listdir(stage))
                    for name in names:
                        targets.append(path / name)
                        fills.append(("move", stage / name))
                    if is_stale is not None and path.is_dir():
                        stale += [path / n for n in os.listdir(path) if n not in names and is_stale(n)]
                else:
                    targets.append(path)
                    fills.append(("call", what))
            with atomic_paths(targets, remove=stale) as tmps:
                for tmp, (how, what) in zip(tmps, fills):
                    if how == "move":
                        os.replace(what, tmp)
                    else:
                        what(tmp)
        finally:
            self.discard()
        return targets


#: suffix of the staging folders of :class:`OutputSet` (after the temporary-name marker)
STAGE_SUFFIX = ".stage"


def _clean_stale_stages(folder: Path) -> None:
    """Remove staging folders left in ``folder`` by otrbm processes of this host that are gone (SIGKILL)."""
    import shutil

    from ..io.atomic import HOST_ID, TMP_MARK

    try:
        names = [n for n in os.listdir(folder) if n.startswith(".") and TMP_MARK in n and n.endswith(STAGE_SUFFIX)]
    except OSError:
        return
    for name in names:
        pid, _, rest = name.split(TMP_MARK, 1)[1].partition("-")
        if not pid.isdigit() or rest[:8] != HOST_ID or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
            continue  # still running
        except ProcessLookupError:
            pass
        except OSError:
            continue
        shutil.rmtree(folder / name, ignore_errors=True)


def _stale_carp(base: Path, names: list[str]) -> list[Path]:
    """Files of an earlier openCARP set at ``base`` that the new set (``names``) does not replace."""
    folder = base.parent if str(base.parent) else Path(".")
    try:
        existing = os.listdir(folder)
    except OSError:
        return []
    prefix = base.name + "."
    out = []
    for n in existing:
        if n in names or not n.startswith(prefix):
            continue
        rest = n[len(prefix):]
        if rest == "lon" or rest == "surf" or (re.fullmatch(r"[^.]+\.(surf|vtx)", rest) is not None):
            out.append(folder / n)
    return out


def plain(v: Any) -> Any:
    """``v`` with numpy values as Python ones and non-finite floats as ``None`` (valid JSON)."""
    import math

    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "tolist") and callable(v.tolist) and getattr(v, "ndim", 0) > 0:
        return plain(v.tolist())
    if hasattr(v, "item") and callable(v.item) and getattr(v, "ndim", 0) == 0:
        v = v.item()
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, (str, int, bool)):
        return v
    return str(v)


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as indented JSON at ``path`` (see :func:`plain`)."""
    import json

    Path(path).write_text(json.dumps(plain(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")
