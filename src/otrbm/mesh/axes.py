"""Fields of axes (fibres: f and −f are the same direction) moved from nodes to tetrahedra."""

from __future__ import annotations

import numpy as np

_CHUNK = 16_384  # tets per chunk: the temporaries stay in cache (and memory bounded on large meshes)


def tet_axis_mean(vectors: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Per-tet mean (M, 3) of nodal axes, sign-aligned onto each tet's first node; not normalised.

    Each node's vector is flipped onto the hemisphere of the tet's first node
    before summing (in corner order), so opposite-signed copies of one axis add up instead of cancelling.
    """
    vectors = np.asarray(vectors, dtype=np.float64)
    out = np.empty((len(tets), 3))
    cols = [vectors[:, k] for k in range(3)]  # gathered per component: 2.4x faster than (c, 3) rows (81 k nodes)
    for s in range(0, len(tets), _CHUNK):
        t = tets[s : s + _CHUNK]
        X, Y, Z = (c[t] for c in cols)  # (c, 4) each
        acc = [X[:, 0].copy(), Y[:, 0].copy(), Z[:, 0].copy()]
        for k in (1, 2, 3):
            v = X[:, k], Y[:, k], Z[:, k]
            sign = np.where(X[:, 0] * v[0] + Y[:, 0] * v[1] + Z[:, 0] * v[2] < 0, -1.0, 1.0)
            for a, c in zip(acc, v):
                a += sign * c
        for q in range(3):
            out[s : s + _CHUNK, q] = acc[q] / 4.0
    return out


def _unit(a: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(a, axis=1, keepdims=True)
    return np.divide(a, n, out=np.zeros_like(a), where=n > 0)


def tet_frames(fiber: np.ndarray, sheet: np.ndarray | None, tets: np.ndarray):
    """Per-tet unit fibre, and (if ``sheet`` is given) the sheet made orthogonal to it and the normal.

    Returns ``f`` alone, or ``(f, s, n)`` with n = f × s.
    """
    f = _unit(tet_axis_mean(fiber, tets))
    if sheet is None:
        return f
    s = tet_axis_mean(sheet, tets)
    s = _unit(s - np.einsum("ij,ij->i", s, f)[:, None] * f)
    return f, s, np.cross(f, s)
