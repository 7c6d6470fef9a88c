"""N-sweeps: in memory (:func:`sweep`) or into a resumable folder (:func:`run_sweep`), with the
variance-reduced gap estimator."""

from .core import (COLUMNS, GAP_METHOD, PointPaths, SweepError, SweepPlan, SweepResult, joint_gap_test, point_seed,
                   sweep)
from .gap import gap_control_variate, limit_mean_path
from .store import SweepWarning, load_sweep, open_sweep, run_sweep, write_figures

__all__ = ["sweep", "run_sweep", "load_sweep", "open_sweep", "write_figures", "SweepResult", "SweepPlan",
           "PointPaths", "SweepError", "SweepWarning", "joint_gap_test", "point_seed", "COLUMNS", "GAP_METHOD",
           "gap_control_variate", "limit_mean_path"]
