"""Atomic output: stage beside the target, verify, rename on success; nothing partial is left behind.

:func:`atomic_path` yields a temporary path beside the target (:mod:`otrbm.io.tempfiles`),
runs the optional ``verify(tmp)`` read-back, ``fsync``s and renames it onto the target; a
failure (exception, Ctrl-C) removes it, and folders the write created. Writers with a size
estimate call :func:`check_space` first; :func:`incomplete_write` is the error of a file that
reads back short (ENOSPC when the disk is full). Every :class:`OSError` becomes a
:class:`WriteError` (:mod:`otrbm.io.write_checks`). Several files that must appear together:
:func:`atomic_paths` (:mod:`otrbm.io.fileset`). The guarantees, the temporary names and the
cleanup of those left by killed processes are described in ``docs/formats.md``.

This module also re-exports the names of those modules (the public interface of earlier
versions, where they all lived here).
"""

from __future__ import annotations

import errno as _errno
import os
import shutil
from contextlib import contextmanager
from pathlib import Path

from .fileset import LOCK_SUFFIX, LOCK_TIMEOUT, atomic_paths, lock_name  # noqa: F401 - re-exported
from .tempfiles import (  # noqa: F401 - re-exported
    HOST_ID,
    TMP_MARK,
    clean_stale,
    discard,
    fsync_file,
    fsync_folder,
    new_temp,
    remove_folders,
    temp_name,
)
from .write_checks import (  # noqa: F401 - re-exported
    Verify,
    WriteError,
    check_output_dir,
    existing_ancestor,
    finish_temp,
    prepare_target,
    write_error,
)

PathLike = str | os.PathLike

_HOST = HOST_ID  # the name of earlier versions
_CHUNK = 1 << 24


def _size(n: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TB"  # pragma: no cover


def free_bytes(folder: PathLike) -> int | None:
    """Bytes that can still be written in ``folder``'s file system (``None`` when unknown)."""
    try:
        if hasattr(os, "statvfs"):
            st = os.statvfs(folder)
            blocks = st.f_bfree if hasattr(os, "geteuid") and os.geteuid() == 0 else st.f_bavail
            return int(blocks) * int(st.f_frsize)
        return int(shutil.disk_usage(folder).free)  # pragma: no cover - Windows
    except OSError:
        return None


def check_space(target: PathLike, nbytes: int) -> None:
    """Raise :class:`WriteError` (ENOSPC) when ``target``'s disk has less than ``nbytes`` free."""
    folder = existing_ancestor(Path(target).parent)
    free = free_bytes(folder)
    if free is not None and nbytes > free:
        raise WriteError(
            f"{target}: not enough disk space: the file needs about {_size(nbytes)} but only "
            f"{_size(free)} are free on that disk (no space left on device). "
            "Fix: free some space on that disk, or write to another disk",
            _errno.ENOSPC,
            os.fspath(target),
        )


def incomplete_write(target: PathLike, problem: str) -> WriteError:
    """:class:`WriteError` for a written file that reads back wrong (ENOSPC when the disk is full)."""
    free = free_bytes(Path(target).parent)
    if free is not None and free < (1 << 16):
        return WriteError(
            f"{target}: cannot write the file: no space left on device (the written file is incomplete: "
            f"{problem}). Fix: free some space on that disk, or write to another disk",
            _errno.ENOSPC,
            os.fspath(target),
        )
    return WriteError(
        f"{target}: the written file reads back incomplete ({problem}). "
        "Fix: check the disk (free space, quota, errors) and write again",
        _errno.EIO,
        os.fspath(target),
    )


def write_data(path: PathLike, data: bytes | str | list[bytes]) -> None:
    """Write ``data`` (or the pieces of a list, one after the other) to ``path`` in chunks (a ``str`` is UTF-8
    encoded chunk by chunk); no extra copy."""
    with open(path, "wb") as fh:
        for piece in data if isinstance(data, list) else [data]:
            if isinstance(piece, str):
                fh.writelines(piece[i : i + _CHUNK].encode("utf-8") for i in range(0, len(piece), _CHUNK))
            else:
                view = memoryview(piece)
                fh.writelines(view[i : i + _CHUNK] for i in range(0, len(view), _CHUNK))


# ------------------------------------------------------------------ one file
@contextmanager
def atomic_path(path: PathLike, suffix: str | None = None, verify: Verify | None = None):
    """Yield a temporary path (with the target's suffix, or ``suffix``); move it onto ``path`` on success.

    ``verify(tmp)`` runs after the body, before the rename, and raises when the
    written file is incomplete. Any :class:`OSError` becomes a :class:`WriteError`.
    """
    target = Path(path)
    created: list[Path] = []
    try:
        created = prepare_target(target)
        tmp = new_temp(target, suffix)
    except OSError as exc:
        remove_folders(created)
        raise write_error(target, exc) from None
    ok = False
    try:
        yield tmp
        finish_temp(tmp, target, verify)
        os.replace(tmp, target)
        ok = True
        fsync_folder(target.parent)
    except OSError as exc:
        raise write_error(target, exc) from None
    finally:
        discard(tmp)
        if not ok:
            remove_folders(created)


__all__ = [
    "WriteError",
    "atomic_path",
    "atomic_paths",
    "check_output_dir",
    "check_space",
    "clean_stale",
    "free_bytes",
    "incomplete_write",
    "temp_name",
    "write_data",
    "write_error",
]
