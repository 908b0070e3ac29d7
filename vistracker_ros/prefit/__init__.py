"""SMPL-T prefit (paper Sec. 3.2): the body in camera space with consistent translation."""
from vistracker_ros.prefit.fit import PrefitConfig, fit_fixed_depth, fit_sequence, initialise
from vistracker_ros.prefit.prior import PRIOR_PATH, PosePrior, learn_prior
from vistracker_ros.prefit.windowed import PrefitWindower, fit_windowed

__all__ = ["PRIOR_PATH", "PosePrior", "PrefitConfig", "fit_fixed_depth", "fit_sequence", "fit_windowed", "initialise",
           "learn_prior", "PrefitWindower"]
