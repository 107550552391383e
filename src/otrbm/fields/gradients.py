"""Gradients of P1 fields: per tetrahedron, and volume-weighted averages at nodes."""

from __future__ import annotations

import numpy as np

from .laplace import gradient_components


class GradientOperator:
    """Basis-function gradients of a mesh, computed once and applied to many fields.

    Memory: 12 floats per tet (≈ 100 bytes/tet).
    """

    def __init__(self, points: np.ndarray, tets: np.ndarray) -> None:
        self.n_points = len(points)
        self.tets = tets
        self.G, self.volumes = gradient_components(points, tets)  # (3, M, 4), (M,)

    def cell(self, u: np.ndarray) -> np.ndarray:
        """Per-tet gradient (M, 3) of nodal field ``u`` (units of u per mm)."""
        return np.einsum("mi,kmi->mk", u[self.tets], self.G)

    def nodal(self, u: np.ndarray, tet_mask: np.ndarray | None = None) -> np.ndarray:
        """Volume-weighted average at nodes (N, 3) of the per-tet gradients.

        With ``tet_mask`` only those tets contribute (a subdomain field); nodes they
        do not touch get a zero vector.
        """
        return self.average(self.cell(u), tet_mask)

    def average(self, cell_values: np.ndarray, tet_mask: np.ndarray | None = None) -> np.ndarray:
        """Volume-weighted nodal average of per-tet values (M,) or (M, k).

        Sums ``vol · value`` over each node's tets in tet order (``np.bincount``, one component at a time),
        only over the tets of ``tet_mask`` when given: the temporaries are one weight per tet corner, not
        a node × tet matrix (1 M nodes: 0.2 GB instead of 0.7 GB).
        """
        vals = cell_values if cell_values.ndim == 2 else cell_values[:, None]
        tets, w = self.tets, self.volumes
        if tet_mask is not None:
            keep = np.zeros(len(tets), dtype=bool)
            keep[tet_mask] = True
            tets, w, vals = tets[keep], w[keep], vals[keep]  # values outside the mask never enter (not even NaN)
        corner = tets.reshape(-1)
        wsum = np.bincount(corner, weights=np.repeat(w, 4), minlength=self.n_points)
        out = np.empty((self.n_points, vals.shape[1]))
        for k in range(vals.shape[1]):
            out[:, k] = np.bincount(corner, weights=np.repeat(w * vals[:, k], 4), minlength=self.n_points)
        with np.errstate(invalid="ignore", divide="ignore"):
            out /= wsum[:, None]
        out[wsum == 0] = 0.0
        return out if cell_values.ndim == 2 else out[:, 0]


def tet_gradient(points: np.ndarray, tets: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Per-tet gradient (M, 3) of nodal field ``u``."""
    return GradientOperator(points, tets).cell(u)


def nodal_gradient(points: np.ndarray, tets: np.ndarray, u: np.ndarray,
                   tet_mask: np.ndarray | None = None) -> np.ndarray:
    """Volume-weighted nodal gradient (N, 3) of nodal field ``u``."""
    return GradientOperator(points, tets).nodal(u, tet_mask)
