"""Electrophysiology on tetrahedral meshes with fibres: monodomain (Mitchell–Schaeffer) and eikonal.

Units throughout: mm, ms, conductivity mm²/ms, speed m/s (= mm/ms). The
membrane potential is the dimensionless MS variable ``u`` (mV view
``V = −80 + 100 u``). Activation time = first upward crossing of ``u = 0.5``
(monodomain) or the eikonal arrival time; nodes never reached are ``+inf``
in memory, with an ``activated`` mask (−1 on file).

Typical use::

    from otrbm.simulate import (EPParams, Stimulus, calibrate_conductivity, calibrate_eikonal,
                                simulate_monodomain, solve_eikonal)
    cal = calibrate_conductivity(mesh_size=1.0, target_cv=0.6)      # D_l, D_t for this edge length
    p = cal.params(EPParams(t_end=150.0))
    mono = simulate_monodomain(mesh, fibers, Stimulus(point=(x, y, z), radius=2.0), p)
    p = calibrate_eikonal(1.0, p).params(p)                          # eikonal speeds matching the monodomain
    eik = solve_eikonal(mesh, fibers, Stimulus(point=(x, y, z), radius=2.0), p)
"""

from .calibrate import (
    Calibration,
    EikonalCalibration,
    calibrate_conductivity,
    calibrate_eikonal,
    cv_from_activation,
    plane_wave_cv,
    slab,
    wall_slab,
)
from .conductivity import as_tet_fibers, conductivity_tensors, tet_fibers, travel_metric
from .eikonal import Eikonal, solve_eikonal
from .ionic import MitchellSchaeffer, from_mV, ionic_current, to_mV
from .monodomain import Monodomain, largest_eigenvalue, lumped_mass, simulate_monodomain
from .params import EPParams, dump_ep_toml, load_ep_params, params_from_dict
from .results import ActivationResult
from .snapshots import SnapshotWriter
from .stimulus import Stimulus, nodes_near, parse_point, resolve

__all__ = [
    "ActivationResult",
    "Calibration",
    "EPParams",
    "Eikonal",
    "EikonalCalibration",
    "MitchellSchaeffer",
    "Monodomain",
    "SnapshotWriter",
    "Stimulus",
    "as_tet_fibers",
    "calibrate_conductivity",
    "calibrate_eikonal",
    "conductivity_tensors",
    "cv_from_activation",
    "dump_ep_toml",
    "from_mV",
    "ionic_current",
    "largest_eigenvalue",
    "load_ep_params",
    "lumped_mass",
    "nodes_near",
    "params_from_dict",
    "parse_point",
    "plane_wave_cv",
    "resolve",
    "simulate_monodomain",
    "slab",
    "solve_eikonal",
    "tet_fibers",
    "to_mV",
    "travel_metric",
    "wall_slab",
]
