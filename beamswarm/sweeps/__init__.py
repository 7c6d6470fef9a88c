"""N-sweeps: in memory (:func:`sweep`) or into a resumable folder (:func:`run_sweep`), with the
variance-reduced gap estimator; units of work run here, on any executor or on a dask cluster
(``executor=``, ``client=``; :func:`beamswarm.sweeps.cluster.connect`) with identical numbers; and
parameter studies (:func:`run_study`)."""

from .core import (COLUMNS, GAP_METHOD, PATH_BUDGET, PointPaths, SweepError, SweepPlan, SweepResult,
                   default_batch_size, joint_gap_test, point_seed)
from .execute import sweep
from .gap import gap_control_variate, limit_mean_path
from .store import SweepWarning, load_sweep, open_sweep, run_sweep, write_figures

__all__ = ["sweep", "run_sweep", "load_sweep", "open_sweep", "write_figures", "SweepResult", "SweepPlan",
           "PointPaths", "SweepError", "SweepWarning", "joint_gap_test", "point_seed", "default_batch_size",
           "PATH_BUDGET", "COLUMNS", "GAP_METHOD", "gap_control_variate", "limit_mean_path"]
