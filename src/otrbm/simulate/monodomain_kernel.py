"""Compiled (numba) passes of the monodomain time step: fewer sweeps over the nodes, the same arithmetic.

The numpy path of one step (:class:`~otrbm.simulate.ionic.MitchellSchaeffer`,
:class:`~otrbm.simulate.diffusion.ExplicitDiffusion`, the engine's threshold crossings) makes about
twenty passes over the node arrays, with temporaries. Here:

* :func:`reaction` — ``u_prev ← u``, then the Mitchell–Schaeffer step (forward Euler for ``u``,
  Rush–Larsen for ``h``) in one pass;
* :func:`matvec` — ``y ← K u`` for a CSR matrix, rows split over numba's threads (each row summed
  in the order of scipy's ``csr_matvec``);
* :func:`explicit_update` — ``u ← u − scale · y``, and on the last diffusion sub-step the threshold
  crossings (activation time interpolated inside the step, as the numpy path does).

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


@numba.njit(**_JIT)
def reaction(u, h, u_prev, a, b, v_gate, e_open, e_close):  # pragma: no cover - compiled
    """``u_prev ← u``; ``u ← b u + a h u²(1 − u)``; then ``h ← h e_open + (1 − e_open)`` below ``v_gate``,
    else ``h e_close``."""
    one_minus_open = 1.0 - e_open
    for i in range(u.shape[0]):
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
def matvec(indptr, indices, data, x, y):  # pragma: no cover - compiled
    """``y ← A x`` for CSR ``A`` (rows over threads; each row summed left to right, as scipy does)."""
    for i in numba.prange(y.shape[0]):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * x[indices[k]]
        y[i] = s


@numba.njit(**_JIT)
def explicit_update(u, y, scale, record, u_prev, waiting, activation, thr, t, dt):  # pragma: no cover
    """``u ← u − y · scale``; with ``record``, nodes still ``waiting`` that reach ``thr`` get their activation
    time ``t + frac · dt`` (``frac`` where the line from ``u_prev`` to ``u`` crosses ``thr``). Returns how many."""
    count = 0
    for i in range(u.shape[0]):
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
#: Python threads enter parallel code at once: :func:`product` then takes this lock
_WORKQUEUE = threading.Lock()


def product(indptr, indices, data, x, y) -> None:
    """:func:`matvec`, safe to call from several Python threads whatever numba's threading layer is."""
    if numba.threading_layer() == "workqueue":
        with _WORKQUEUE:
            matvec(indptr, indices, data, x, y)
    else:
        matvec(indptr, indices, data, x, y)


def warm_up() -> None:
    """Compile (or load from the cache) every kernel for the dtypes the engine passes."""
    u, h, y, s = (np.zeros(2) for _ in range(4))
    reaction(u, h, y, 0.1, 0.9, 0.13, 0.9, 0.9)
    for index in (np.uint32, np.uint64):  # the engine passes unsigned views of scipy's int32 / int64 indices
        matvec(np.array([0, 1, 2], dtype=index), np.array([0, 1], dtype=index), np.ones(2), u, y)
    explicit_update(u, y, s, True, h, np.ones(2, dtype=bool), np.full(2, np.inf), 0.5, 0.0, 0.02)
