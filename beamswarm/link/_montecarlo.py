"""Link metrics estimated by Monte Carlo beside their exact values, under one set of names.

Standard errors come from per-replicate values (:mod:`beamswarm.link._estimate`): agents of
one replicate share the common noise (a shared line of sight), so they are correlated and
are never treated as independent samples.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SimulationError, SolverError
from ._estimate import Estimate, PathEstimate, mean_estimate, mean_path_estimate, rms_estimate, rms_path_estimate
from ._law import theta_law
from ._metrics import OutageProbability, exact_outage, outage_threshold, time_average

#: The link quantities, the same keys on the Monte Carlo and the exact side.
LINK_QUANTITIES = ("rms_T", "rms_avg", "power_T", "power_avg", "outage_T")
#: The link quantities over time, the same keys on the Monte Carlo and the exact side.
LINK_PATHS = ("power", "rms")


def outage_fraction(model, final_states, *, tau) -> np.ndarray:
    """Per-replicate fraction of agents in outage at ``T``: ``mean_k 1{|C x^k_T|^2 > c}``.

    ``|theta|^2 > c`` is ``h < tau`` with ``c = -div^2 ln(tau)/2`` (no rounding of ``exp``).

    Parameters
    ----------
    final_states : ndarray (R, N, n)
    """
    c = outage_threshold(model.divergence, tau)
    theta = np.asarray(final_states, dtype=float) @ np.asarray(model.C, dtype=float).T   # (R, N, p)
    return np.mean(np.sum(theta ** 2, axis=-1) > c, axis=1)


def monte_carlo_link_values(model, result, *, tau) -> dict[str, Estimate]:
    """Monte Carlo estimates of :data:`LINK_QUANTITIES` from one run, with standard errors.

    ``rms_T = sqrt(E|theta_T|^2)``, ``rms_avg = sqrt((1/T) int E|theta|^2 dt)``,
    ``power_T = E h_T``, ``power_avg = (1/T) int E h dt`` (trapezoid on the save grid) and
    ``outage_T = P(h_T < tau)``, each a per-agent average.

    Parameters
    ----------
    model : LQModel
    result : SimulationResult
        A run with per-replicate paths and ``return_final_states=True``.
    tau : float
        Outage threshold on the power factor.
    """
    if result.theta_sq_paths is None or result.power_paths is None or result.final_states is None:
        raise SimulationError("the run kept no per-replicate paths or final states; simulate with "
                              "return_final_states=True and fewer replicates or steps")
    t = result.save_times
    return {
        "rms_T": rms_estimate(result.theta_sq_paths[:, -1]),
        "rms_avg": rms_estimate(time_average(t, result.theta_sq_paths)),
        "power_T": mean_estimate(result.power_paths[:, -1]),
        "power_avg": mean_estimate(time_average(t, result.power_paths)),
        "outage_T": mean_estimate(outage_fraction(model, result.final_states, tau=tau)),
    }


def monte_carlo_link_paths(result) -> dict[str, PathEstimate]:
    """Monte Carlo estimates of :data:`LINK_PATHS` on the run's save grid, with standard errors.

    ``power(t) = E h_t`` (replicate mean of the per-replicate power factor paths) and
    ``rms(t) = sqrt(E|theta_t|^2)`` (delta method on the per-replicate mean squares), each a
    per-agent average; the per-replicate influence makes pathwise differences of two runs on
    the same random numbers (``a - b``) carry the right, smaller, standard error.

    Parameters
    ----------
    result : SimulationResult
        A run that kept its per-replicate paths (``power_paths``, ``theta_sq_paths``).
    """
    if result.theta_sq_paths is None or result.power_paths is None:
        raise SimulationError("the run kept no per-replicate paths; simulate with fewer replicates or steps")
    return {"power": mean_path_estimate(result.power_paths), "rms": rms_path_estimate(result.theta_sq_paths)}


def exact_link_paths(exact) -> dict[str, np.ndarray]:
    """Exact :data:`LINK_PATHS` on ``exact.times``: ``E h_t`` and ``sqrt(E|theta_t|^2)``."""
    return {"power": np.asarray(exact.attenuation, dtype=float), "rms": np.sqrt(exact.theta_msq)}


def exact_link_values(model, exact, *, tau) -> tuple[dict[str, float], OutageProbability]:
    """Exact :data:`LINK_QUANTITIES` from an :class:`~beamswarm.exact.ExactCost`.

    Returns
    -------
    values : dict
        Per-agent averages; the time averages are trapezoids on ``exact.times``.
    outage : OutageProbability
        The outage at ``T`` with its error bound and method.

    Raises
    ------
    SolverError
        If the outage quadrature did not converge.
    """
    t = exact.times
    outage = exact_outage(theta_law(model, exact), divergence=model.divergence, tau=tau)
    if not outage.success:
        raise SolverError(f"outage probability: {outage.message}")
    return {
        "rms_T": math.sqrt(exact.theta_msq[-1]),
        "rms_avg": math.sqrt(time_average(t, exact.theta_msq)),
        "power_T": float(exact.attenuation[-1]),
        "power_avg": float(time_average(t, exact.attenuation)),
        "outage_T": outage.probability,
    }, outage


__all__ = ["LINK_QUANTITIES", "LINK_PATHS", "outage_fraction", "monte_carlo_link_values", "exact_link_values",
           "monte_carlo_link_paths", "exact_link_paths"]
