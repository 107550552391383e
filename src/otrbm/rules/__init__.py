"""Rule-based fibre methods: the OT-RBM (Doste et al. 2019), its parameters and the rotation convention;
the BY-RBM (Bayer et al. 2012) and ST-RBM (Streeter-type) baselines."""

from .ot_rbm import REGIONS, FiberResult, compute_fibers
from .params import AngleSet, FiberParams, dump_toml, load_params, params_from_dict
from .bayer import BaselineResult, BayerParams, compute_bayer_fibers, dump_bayer_toml, load_bayer_params
from .streeter import StreeterParams, compute_streeter_fibers, dump_streeter_toml, load_streeter_params

__all__ = ["REGIONS", "FiberResult", "compute_fibers", "AngleSet", "FiberParams", "dump_toml", "load_params",
           "params_from_dict"]
__all__ += ["BaselineResult", "BayerParams", "compute_bayer_fibers", "dump_bayer_toml", "load_bayer_params",
            "StreeterParams", "compute_streeter_fibers", "dump_streeter_toml", "load_streeter_params"]
