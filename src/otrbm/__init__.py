"""otrbm: rule-based myocardial fibres for biventricular hearts with outflow tracts.

Implements Doste et al. (2019), "A rule-based method to model myocardial fiber
orientation in cardiac biventricular geometries with outflow tracts", with its
baselines, comparison tools and electrophysiology. Units: millimetres, milliseconds.
"""

from .errors import LabelError, MeshError, MeshFormatError, OtrbmError, ParameterError, SolverError
from .mesh import Mesh
from .rules import FiberParams, FiberResult, load_params


def fibers(mesh: Mesh, params: FiberParams | None = None) -> FiberResult:
    """OT-RBM fibres (Doste et al. 2019) on a labelled mesh; see :func:`otrbm.rules.compute_fibers`."""
    from .rules import compute_fibers

    return compute_fibers(mesh, params)

__version__ = "0.1.0"

__all__ = [
    "Mesh",
    "fibers",
    "FiberParams",
    "FiberResult",
    "load_params",
    "OtrbmError",
    "MeshError",
    "LabelError",
    "MeshFormatError",
    "SolverError",
    "ParameterError",
    "__version__",
]
