"""Compiled (numba) Gauss–Seidel sweeps for the AMG V-cycle, run without holding Python's GIL.

pyamg's ``amg_core.gauss_seidel`` holds the GIL while it sweeps, so the OT-RBM's two concurrent
threads (its field solves, :mod:`otrbm.rules.ot_fields`) took turns in their smoothers: two threads
sweeping a matrix took as long as one after the other (measured). :func:`sweep` is the same loop, row
by row in the same order with the same float32 arithmetic (off-diagonal sum left to right, then
``(b_i − sum) / a_ii``; no fast-math), so it gives the same iterates to the last bit (a test checks
it), and it releases the GIL. Used by :func:`otrbm.fields.solvers.vcycle` on hierarchies of at least
``COMPILED_SWEEP_MIN`` unknowns when numba is installed; pyamg's kernel otherwise. Compiled code is
cached on disk (``cache=True``).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, error_model="numpy")
def sweep(indptr, indices, data, x, b, start, stop, step):  # pragma: no cover - compiled
    """One Gauss–Seidel sweep over rows ``start, start + step, …`` (before ``stop``) of CSR ``A``, in place
    on ``x`` (pyamg's ``gauss_seidel`` signature, without its sweep count)."""
    i = start
    while i != stop:
        rsum = np.float32(0.0)
        diag = np.float32(0.0)
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j == i:
                diag = data[k]
            else:
                rsum += data[k] * x[j]
        if diag != 0.0:
            x[i] = (b[i] - rsum) / diag
        i += step
