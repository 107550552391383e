"""Repair of zero or degenerate directions by interpolation from valid neighbours.

Gradients vanish where every node of the surrounding tetrahedra carries the same
Dirichlet value (thin valve rims, point apices) — the paper's own limitation
(Sec. 4). Such nodes take the mean of their valid mesh neighbours, repeated
outwards until every node is valid: each sweep is one sparse product, so the
cost is a few matvecs, never a Python loop over nodes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from ..errors import OtrbmError

#: the symmetric node graph, or a function of a boolean node mask giving a graph whose rows of those nodes
#: are the full graph's (only those rows are read: the nodes to repair)
Adjacency = sp.csr_matrix | Callable[[np.ndarray], sp.csr_matrix]


def fill_from_neighbours(values: np.ndarray, valid: np.ndarray, adjacency: Adjacency,
                         max_sweeps: int = 10_000) -> np.ndarray:
    """Replace rows where ``valid`` is False by the mean of valid neighbours (iterated outwards).

    ``values`` is (N,) or (N, k); ``adjacency`` the symmetric node graph, or a function
    building its rows of the invalid nodes (:data:`Adjacency`; called only when something
    needs repair). Raises when some connected part has no valid node at all.
    """
    if callable(adjacency):
        adjacency = adjacency(~valid)
    vals = np.array(values, dtype=np.float64, copy=True)
    two_d = vals.ndim == 2
    if not two_d:
        vals = vals[:, None]
    valid = valid.copy()
    for _ in range(max_sweeps):
        bad = ~valid
        if not bad.any():
            break
        w = adjacency[bad] @ valid.astype(np.float64)
        s = adjacency[bad] @ (vals * valid[:, None])
        can = w > 0
        if not can.any():
            raise OtrbmError(
                f"{int(bad.sum())} nodes have no valid direction anywhere in their connected part; "
                "the Laplace fields are constant there. Fix: check the labels (each part needs its tags)"
            )
        idx = np.flatnonzero(bad)[can]
        vals[idx] = s[can] / w[can, None]
        valid[idx] = True
    return vals if two_d else vals[:, 0]


def repair_directions(vectors: np.ndarray, adjacency: Adjacency,
                      rel_eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Fill near-zero vectors (norm < rel_eps × median norm) from neighbours.

    Returns ``(repaired vectors, mask of nodes that were repaired)``.
    """
    norms = np.linalg.norm(vectors, axis=1)
    nz = norms[norms > 0]
    scale = np.median(nz) if len(nz) else 1.0
    valid = norms > rel_eps * scale
    if valid.all():
        return vectors, ~valid
    return fill_from_neighbours(vectors, valid, adjacency), ~valid
