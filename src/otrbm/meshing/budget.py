"""Run a native mesher in a child process with a time and memory budget.

gmsh is C++: a crash (segmentation fault, abort) takes the interpreter with it, and a
pathological surface can keep it busy for hours. :func:`run_in_child` runs a function in a
fresh Python process, so that a crash, a kill by the kernel's out-of-memory handler, a
memory budget exceeded or a time budget exceeded each becomes a clear
:class:`~otrbm.errors.MeshError` in the caller, which keeps running; the child is killed
when the caller is interrupted. otrbm's own errors raised in the child are raised again in
the caller with their type and message.

The budgets default to :data:`ENV_SECONDS` / :data:`ENV_MEMORY_GB` when set in the
environment (``OTRBM_GMSH_SECONDS=0`` turns the child process off: gmsh then runs in this
process, as before).
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
from collections.abc import Callable
from typing import Any

from ..errors import MeshError, OtrbmError, ParameterError

#: environment variable: time budget (s) of one gmsh run; 0 runs gmsh in this process
ENV_SECONDS = "OTRBM_GMSH_SECONDS"
#: environment variable: address-space budget (GB) of the gmsh process (default: none)
ENV_MEMORY_GB = "OTRBM_GMSH_MEMORY_GB"


def budget_from_env(default_seconds: float) -> tuple[float, float | None]:
    """``(seconds, memory GB or None)`` from :data:`ENV_SECONDS` / :data:`ENV_MEMORY_GB`, else the defaults."""
    def number(name: str) -> float | None:
        text = os.environ.get(name, "").strip()
        if not text:
            return None
        try:
            value = float(text)
        except ValueError:
            raise ParameterError(f"{name}={text!r} is not a number. Fix: give seconds / GB, e.g. {name}=600") from None
        if not value >= 0:
            raise ParameterError(f"{name}={text!r} must be ≥ 0. Fix: e.g. {name}=600")
        return value

    seconds = number(ENV_SECONDS)
    return (default_seconds if seconds is None else seconds), number(ENV_MEMORY_GB)


def run_in_child(fn: Callable[..., Any], args: tuple, *, seconds: float, memory_gb: float | None = None,
                 what: str = "gmsh") -> Any:
    """``fn(*args)`` in a fresh Python process within ``seconds`` (wall) and ``memory_gb`` (address space).

    ``fn`` and ``args`` must be picklable (a module-level function, arrays). Raises
    :class:`MeshError` naming ``what`` when the child crashes, is killed, or runs out of
    either budget; re-raises otrbm's errors from the child.

    The child is a plain ``python -c`` process that imports only ``fn``'s module (not
    multiprocessing's "spawn", which imports the caller's ``__main__`` again: a user's script
    without an ``if __name__ == "__main__":`` guard then ran a second time inside the child,
    or stopped with multiprocessing's bootstrapping error). So it works the same from a
    script, a notebook and a daemonic process (a Dask worker).
    """
    request = pickle.dumps((fn, args, None if memory_gb is None else int(memory_gb * 2**30)), protocol=5)
    child = subprocess.Popen([sys.executable, "-c", _BOOT], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        try:
            out, _ = child.communicate(pickle.dumps(sys.path) + request, timeout=seconds)
        except subprocess.TimeoutExpired:
            raise MeshError(f"{what} did not finish within its time budget of {seconds:g} s and was stopped. "
                            f"Fix: check the surface (near-touching walls, a shape far from a heart), try "
                            f"another size, or raise the budget with {ENV_SECONDS}=<seconds>") from None
    finally:
        if child.poll() is None:  # a budget ran out, or the caller was interrupted
            child.kill()
            child.wait(10)
    try:
        status, payload = pickle.loads(out)
    except Exception:  # nothing (or not all) came back: the child died
        raise MeshError(_crash_message(what, child.returncode, memory_gb)) from None
    if status == "ok":
        return payload
    name, message = payload
    cls = _otrbm_errors().get(name)
    if cls is not None:
        raise cls(message)
    if name == "MemoryError":
        raise MeshError(f"{what} ran out of memory" + (f" (budget {memory_gb:g} GB)" if memory_gb else "")
                        + f". Fix: use a larger size, or raise {ENV_MEMORY_GB}")
    raise MeshError(f"{what} failed: {name}: {message}")


#: the child's program: the caller's import path (first pickle on stdin), then :func:`_serve`
_BOOT = ("import pickle, sys; sys.path[:0] = [p for p in pickle.load(sys.stdin.buffer) if p not in sys.path]; "
         "from otrbm.meshing.budget import _serve; _serve()")


def _otrbm_errors() -> dict[str, type[OtrbmError]]:
    """otrbm's error types by name (the child sends the name and the message)."""
    found, todo = {}, [OtrbmError]
    while todo:
        cls = todo.pop()
        found[cls.__name__] = cls
        todo.extend(cls.__subclasses__())
    return found


def _crash_message(what: str, exitcode: int | None, memory_gb: float | None) -> str:
    if exitcode is not None and exitcode < 0:
        sig = -exitcode
        name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else f"signal {sig}"
        why = ("killed, most likely by the kernel for lack of memory" if sig == signal.SIGKILL
               else f"crashed ({name})")
    else:
        why = f"exited with code {exitcode}"
    budget = f" within a {memory_gb:g} GB budget" if memory_gb else ""
    return (f"{what} {why}{budget} while meshing; otrbm itself is fine. Fix: use a larger size (fewer "
            f"tetrahedra), free memory, check the surface for near-touching walls, or set {ENV_MEMORY_GB}")


def _serve() -> None:
    """The child's side: read ``(fn, args, memory limit)`` from stdin, set the limit, run ``fn``, write
    ``("ok", result)`` or ``("error", (type, message))`` to stdout (what ``fn`` prints goes to stderr)."""
    fn, args, limit = pickle.load(sys.stdin.buffer)
    reply = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # gmsh and friends may print: keep stdout for the reply
    if limit is not None:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    try:
        result = ("ok", fn(*args))
    except BaseException as exc:  # everything goes back to the caller, which decides
        result = ("error", (type(exc).__name__, str(exc)))
    with reply:
        pickle.dump(result, reply, protocol=5)
