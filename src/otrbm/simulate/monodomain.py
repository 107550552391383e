"""Monodomain model with Mitchell–Schaeffer kinetics: P1 finite elements, lumped mass.

Equation (dimensionless ``u``, ``t`` in ms, ``x`` in mm, ``D`` in mm²/ms)::

    du/dt = ∇·(D ∇u) + h u²(1 − u)/τ_in − u/τ_out + J_stim,   D ∇u · n = 0 on the boundary

Discretisation and time stepping (Godunov splitting; explicit, sub-stepped or implicit
diffusion; blow-up checks): :mod:`otrbm.simulate.engine` and :mod:`otrbm.simulate.diffusion`.

Conductivities: ``D_l``, ``D_t`` as given in the parameters, or, when ``D_l`` is
unset (the default), calibrated for the conduction velocity ``params.cv`` (and
``cv / speed ratio`` across) at the mesh's edge length
(:func:`otrbm.simulate.calibrate.mesh_conductivities`, cached on disk); ``info["conductivity"]``
says which and how.

Duration: ``t_end`` when given; otherwise (the default) the run stops
``t_margin`` ms after every node has activated, at ``t_max`` at the latest, or
:data:`STALL_MS` ms after the last activation once every stimulus is over and
nodes are still at rest (the wave has died out or cannot reach them: nodes in no
tet, a conduction block). ``info["stop"]`` names the reason.

Activation time of a node: the first upward crossing of ``u = threshold``
(0.5), linearly interpolated inside the step; nodes that never cross are
``+inf`` with ``activated = False`` (see :mod:`otrbm.simulate.results`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ..mesh.core import Mesh
from .calibrate import resolve_conductivities
from .diffusion import ExplicitDiffusion, ImplicitDiffusion, largest_eigenvalue, lumped_mass
from .engine import CHECK_EVERY, SAFETY, STALL_MS, U_RANGE, MonodomainEngine, Observer, Progress
from .params import EPParams
from .results import ActivationResult
from .stimulus import Stimulus

__all__ = [
    "CHECK_EVERY",
    "SAFETY",
    "STALL_MS",
    "U_RANGE",
    "ExplicitDiffusion",
    "ImplicitDiffusion",
    "Monodomain",
    "Observer",
    "Progress",
    "largest_eigenvalue",
    "lumped_mass",
    "simulate_monodomain",
]


class Monodomain(MonodomainEngine):
    """Assembled monodomain problem on a mesh; :meth:`run` simulates it.

    Parameters
    ----------
    mesh : the tetrahedral mesh (mm).
    fibers : unit fibre directions, nodal (N, 3) or per tet (M, 3) (sign-free).
    params : :class:`EPParams` (conductivities, ionic constants, dt, scheme, ...); with ``D_l``
        unset the conductivities are calibrated for ``params.cv`` at this mesh's edge length.
    per_tet : force the interpretation of ``fibers`` (default: from its shape).
    cache : where calibrations are cached: ``True`` (``$XDG_CACHE_HOME/otrbm``), a folder, or
        ``False`` (memory only); see :func:`otrbm.simulate.calibrate.mesh_conductivities`.
    engine : the time loop's inner passes: ``"numba"`` (compiled, :mod:`otrbm.simulate.monodomain_kernel`),
        ``"numpy"``, or ``"auto"`` (numba when it is installed); both give the same numbers to the last bit.
    """

    def __init__(self, mesh: Mesh, fibers: np.ndarray, params: EPParams | None = None,
                 per_tet: bool | None = None, cache: bool | str | os.PathLike | None = True,
                 engine: str = "auto") -> None:
        self._cache = cache
        super().__init__(mesh, fibers, params, per_tet, engine)

    def _parameters(self, p: EPParams) -> EPParams:
        """``p`` with calibrated ``D_l``, ``D_t`` when ``D_l`` is unset (the time counts as assembly)."""
        #: how D_l, D_t were chosen (see :func:`otrbm.simulate.calibrate.mesh_conductivities`)
        p, self.conductivity = resolve_conductivities(self.mesh, p, self._cache)
        return p


def simulate_monodomain(
    mesh: Mesh,
    fibers: np.ndarray,
    stimuli: Stimulus | Sequence[Stimulus],
    params: EPParams | None = None,
    **run_kwargs,
) -> ActivationResult:
    """Assemble and run in one call (see :class:`Monodomain` and :meth:`Monodomain.run`)."""
    return Monodomain(mesh, fibers, params).run(stimuli, **run_kwargs)
