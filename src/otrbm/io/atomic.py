"""Atomic output: write to a temporary file beside the target, rename on success.

A failure (exception, Ctrl-C) leaves no partial file behind.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None):
    """Yield a temporary path with the target's suffix; move it onto ``path`` on success."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or "".join(target.suffixes), dir=target.parent)
    os.close(fd)
    _umask_mode(tmp)
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@contextmanager
def atomic_paths(paths: list[str | os.PathLike]):
    """Like :func:`atomic_path` for several files that must appear together (all or none)."""
    targets = [Path(p) for p in paths]
    tmps = []
    try:
        for t in targets:
            t.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{t.name}.", suffix="".join(t.suffixes), dir=t.parent)
            os.close(fd)
            _umask_mode(tmp)
            tmps.append(Path(tmp))
        yield tmps
        for tmp, t in zip(tmps, targets):
            os.replace(tmp, t)
    finally:
        for tmp in tmps:
            if tmp.exists():
                tmp.unlink()


def _umask_mode(path: str) -> None:
    """Give a temporary file the permissions a normal ``open`` would (mkstemp makes it 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)
