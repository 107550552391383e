"""Time series of nodal fields as VTU files plus a ParaView ``.pvd`` index.

``SnapshotWriter(mesh, folder)`` writes ``folder/<name>_<k:05d>.vtu`` (volume
tets only, point data ``u`` dimensionless and ``V`` in mV) through
:func:`otrbm.io.write_mesh`, which is atomic per file, and rewrites
``folder/<name>.pvd`` atomically after every snapshot, so an interrupted run
leaves a consistent, readable series. Times in the index are in ms.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..io import write_mesh
from ..io.atomic import atomic_path
from ..mesh.core import Mesh
from .ionic import to_mV


class SnapshotWriter:
    """Writes ``u`` snapshots of a run into ``folder`` (created if needed)."""

    def __init__(self, mesh: Mesh, folder: str | os.PathLike, name: str = "u") -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.name = name
        self._mesh = Mesh(mesh.points, mesh.tets)  # geometry only: small files
        self.entries: list[tuple[float, str]] = []

    @property
    def index_path(self) -> Path:
        return self.folder / f"{self.name}.pvd"

    def write(self, t: float, u: np.ndarray) -> Path:
        """Write the snapshot at time ``t`` (ms) of dimensionless ``u`` and update the index."""
        file = f"{self.name}_{len(self.entries):05d}.vtu"
        self._mesh.point_data = {"u": np.asarray(u, dtype=np.float32), "V": to_mV(u).astype(np.float32)}
        write_mesh(self._mesh, self.folder / file)
        self.entries.append((float(t), file))
        self._write_index()
        return self.folder / file

    def _write_index(self) -> None:
        rows = "\n".join(
            f'    <DataSet timestep="{t:.6g}" group="" part="0" file={quoteattr(f)}/>' for t, f in self.entries
        )
        text = (
            '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n"
        )
        with atomic_path(self.index_path) as tmp:
            tmp.write_text(text)
