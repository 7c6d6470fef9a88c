"""N-sweeps, the variance-reduced gap estimator, and the statistics they use."""

from .gap import gap_control_variate, limit_mean_path
from .run import COLUMNS, SweepError, joint_gap_test, load_sweep, point_seed, run_sweep
from .stats import PowerLawFit, fit_power_law, z_quantile

__all__ = ["run_sweep", "load_sweep", "joint_gap_test", "point_seed", "COLUMNS", "SweepError",
           "gap_control_variate", "limit_mean_path", "fit_power_law", "PowerLawFit", "z_quantile"]
