"""Activation maps, the common output of the monodomain and eikonal models.

Convention: ``activation`` is in ms, ``+inf`` at nodes that never activated
(never NaN); ``activated`` is the matching boolean mask. Written to a mesh
(:meth:`ActivationResult.to_mesh`) the array ``activation`` carries ``-1`` at
unactivated nodes instead of ``+inf`` (readers and viewers choke on inf) and
``activated`` is stored as uint8 (1 activated, 0 not).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..mesh.core import Mesh

UNACTIVATED_ON_FILE = -1.0


@dataclass
class ActivationResult:
    """Activation times per node (ms) and run information."""

    activation: np.ndarray
    """(N,) ms; +inf where never activated"""
    activated: np.ndarray
    """(N,) bool"""
    model: str
    """'monodomain' or 'eikonal'"""
    info: dict[str, Any] = field(default_factory=dict)
    """scheme, dt, stability limit, steps, timings (s), solver iterations, ..."""

    @property
    def n_unactivated(self) -> int:
        return int((~self.activated).sum())

    def point_data(self) -> dict[str, np.ndarray]:
        """``{"activation": ms with -1 where unactivated, "activated": uint8}``."""
        act = np.where(self.activated, self.activation, UNACTIVATED_ON_FILE)
        return {"activation": act, "activated": self.activated.astype(np.uint8)}

    def to_mesh(self, mesh: Mesh) -> Mesh:
        """Copy of ``mesh`` with :meth:`point_data` added."""
        out = mesh.copy()
        out.point_data.update(self.point_data())
        return out

    def summary(self) -> str:
        """One line: range of activation times and how many nodes stayed at rest."""
        if self.activated.any():
            a = self.activation[self.activated]
            text = f"activation {a.min():.2f}–{a.max():.2f} ms (mean {a.mean():.2f})"
        else:
            text = "no node activated"
        if self.n_unactivated:
            text += f"; {self.n_unactivated} of {len(self.activated)} nodes not activated"
        return text
