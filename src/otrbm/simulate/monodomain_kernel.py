"""Compiled (numba) passes of the monodomain time step: fewer sweeps over the nodes, the same arithmetic.

The numpy path of one step (:class:`~otrbm.simulate.ionic.MitchellSchaeffer`,
:class:`~otrbm.simulate.diffusion.ExplicitDiffusion`, the engine's threshold crossings) makes about
twenty passes over the node arrays, with temporaries. Here:

* :func:`reaction` — ``u_prev ← u``, then the Mitchell–Schaeffer step (forward Euler for ``u``,
  Rush–Larsen for ``h``) in one pass;
* :func:`product` — ``y ← K u`` for a CSR matrix (each row summed in the order of scipy's ``csr_matvec``);
* :func:`explicit_update` — ``u ← u − scale · y``, and on the last diffusion sub-step the threshold
  crossings (activation time interpolated inside the step, as the numpy path does).

Each pass splits the nodes over numba's threads (every node's arithmetic is independent of the
others'). Measured at 81 k nodes on 2 cores, per step: reaction 0.06–0.08 → 0.04–0.05 ms, update
0.20–0.26 → 0.09–0.14 ms.

Every operation is the numpy path's, in its order, with no fast-math contraction, so a run gives the
same ``u``, ``h`` and activation times to the last bit (a test checks it). This module imports numba at
the top; :mod:`~otrbm.simulate.engine` imports it only when a run uses it. Compiled code is cached on
disk (``cache=True``).
"""

from __future__ import annotations

import threading

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@numba.njit(parallel=True, **_JIT)
def _reaction(u, h, u_prev, a, b, v_gate, e_open, e_close):  # pragma: no cover - compiled
    """Compiled :func:`reaction`."""
    one_minus_open = 1.0 - e_open
    for i in numba.prange(u.shape[0]):
        ui = u[i]
        u_prev[i] = ui
        w = ui * ui
        w *= h[i]
        w *= 1.0 - ui
        w *= a
        un = ui * b + w
        u[i] = un
        if un < v_gate:
            h[i] = h[i] * e_open + one_minus_open
        else:
            h[i] = h[i] * e_close


@numba.njit(parallel=True, **_JIT)
def _matvec(indptr, indices, data, x, y):  # pragma: no cover - compiled
    """Compiled :func:`product`."""
    for i in numba.prange(y.shape[0]):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * x[indices[k]]
        y[i] = s


@numba.njit(parallel=True, **_JIT)
def _explicit_update(u, y, scale, record, u_prev, waiting, activation, thr, t, dt):  # pragma: no cover
    """Compiled :func:`explicit_update`."""
    count = 0
    for i in numba.prange(u.shape[0]):
        ui = u[i] - y[i] * scale[i]
        u[i] = ui
        if record and waiting[i] and ui >= thr:
            a = u_prev[i]
            frac = (thr - a) / ((ui - a) if ui > a else 1.0)
            frac = min(max(frac, 0.0), 1.0)
            activation[i] = t + frac * dt
            waiting[i] = False
            count += 1
    return count


#: numba's "workqueue" threading layer (used when neither OpenMP nor TBB is found) aborts the process when two
#: Python threads enter parallel code at once: every pass then takes this lock
_WORKQUEUE = threading.Lock()


def _guarded(kernel, *args):
    """``kernel(*args)``, safe to call from several Python threads whatever numba's threading layer is."""
    if numba.threading_layer() == "workqueue":
        with _WORKQUEUE:
            return kernel(*args)
    return kernel(*args)


def reaction(u, h, u_prev, a, b, v_gate, e_open, e_close) -> None:
    """``u_prev ← u``; ``u ← b u + a h u²(1 − u)``; then ``h ← h e_open + (1 − e_open)`` below ``v_gate``,
    else ``h e_close``."""
    _guarded(_reaction, u, h, u_prev, a, b, v_gate, e_open, e_close)


def product(indptr, indices, data, x, y) -> None:
    """``y ← A x`` for CSR ``A`` (each row summed left to right, as scipy does)."""
    _guarded(_matvec, indptr, indices, data, x, y)


def explicit_update(u, y, scale, record, u_prev, waiting, activation, thr, t, dt) -> int:
    """``u ← u − y · scale``; with ``record``, nodes still ``waiting`` that reach ``thr`` get their activation
    time ``t + frac · dt`` (``frac`` where the line from ``u_prev`` to ``u`` crosses ``thr``). Returns how many."""
    return _guarded(_explicit_update, u, y, scale, record, u_prev, waiting, activation, thr, t, dt)


def warm_up() -> None:
    """Compile (or load from the cache) every kernel for the dtypes the engine passes.

    Under the lock: numba's threading layer is chosen by the first parallel call, so it is not known yet.
    """
    u, h, y, s = (np.zeros(2) for _ in range(4))
    with _WORKQUEUE:
        _reaction(u, h, y, 0.1, 0.9, 0.13, 0.9, 0.9)
        for index in (np.uint32, np.uint64):  # the engine passes unsigned views of scipy's int32 / int64 indices
            _matvec(np.array([0, 1, 2], dtype=index), np.array([0, 1], dtype=index), np.ones(2), u, y)
        _explicit_update(u, y, s, True, h, np.ones(2, dtype=bool), np.full(2, np.inf), 0.5, 0.0, 0.02)
