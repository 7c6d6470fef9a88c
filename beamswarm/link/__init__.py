"""Optical link metrics of the tracking error ``theta = C x``: exact Gaussian values and Monte Carlo.

A transceiver pointing off by ``theta`` receives the power factor
``h = exp(-2|theta|^2/div^2)``. Exact finite-N theory (:func:`beamswarm.exact.exact_cost`)
gives ``theta`` a Gaussian law at each time; this package turns it into link metrics and
sets them beside Monte Carlo estimates with standard errors.

Laws
    :class:`ThetaLaw`, :func:`theta_law` -- the Gaussian laws of agent 0's and any other
    agent's ``theta_t``.
Metrics
    :func:`power_factor` (samples), :func:`mean_power_factor` (exact ``E h``),
    :func:`outage_threshold`, :func:`quadratic_tail`, :func:`outage_probability` (exact
    ``P(h < tau)``: normal tails for ``p = 1``, Imhof for ``p > 1``), :func:`exact_outage`,
    :class:`OutageProbability`, :func:`time_average`, :class:`LinkMetrics`,
    :func:`link_metrics` (all of them over time, with averages over ``[0, T]``).
Monte Carlo beside exact
    :data:`LINK_QUANTITIES`, :func:`monte_carlo_link_values`, :func:`exact_link_values`,
    :func:`outage_fraction`.
Statistics
    :class:`Estimate`, :func:`mean_estimate`, :func:`rms_estimate`, :func:`z_score`,
    :func:`two_sided_p_value` (delta method on per-replicate values).
"""

from ._estimate import Estimate, mean_estimate, rms_estimate, two_sided_p_value, z_score
from ._law import ThetaLaw, theta_law
from ._metrics import (LinkMetrics, OutageProbability, exact_outage, link_metrics, mean_power_factor,
                       outage_probability, outage_threshold, power_factor, quadratic_tail, time_average)
from ._montecarlo import LINK_QUANTITIES, exact_link_values, monte_carlo_link_values, outage_fraction

__all__ = [
    "ThetaLaw", "theta_law",
    "power_factor", "mean_power_factor", "outage_threshold", "quadratic_tail", "outage_probability",
    "OutageProbability", "exact_outage", "time_average", "LinkMetrics", "link_metrics",
    "LINK_QUANTITIES", "monte_carlo_link_values", "exact_link_values", "outage_fraction",
    "Estimate", "mean_estimate", "rms_estimate", "z_score", "two_sided_p_value",
]
