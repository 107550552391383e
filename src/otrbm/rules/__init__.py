"""Rule-based fibre methods: the OT-RBM (Doste et al. 2019), its parameters and the rotation convention."""

from .ot_rbm import REGIONS, FiberResult, compute_fibers
from .params import AngleSet, FiberParams, dump_toml, load_params, params_from_dict

__all__ = ["REGIONS", "FiberResult", "compute_fibers", "AngleSet", "FiberParams", "dump_toml", "load_params",
           "params_from_dict"]
