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
    :func:`outage_fraction`; over time :data:`LINK_PATHS`, :func:`monte_carlo_link_paths`,
    :func:`exact_link_paths`.
Studies
    :func:`link_study`, :class:`LinkStudy` (several policies on the same random numbers, with
    pathwise differences of :data:`POLICY_PAIRS`), :data:`STUDY_QUANTITIES`, :data:`MIN_EVENTS`,
    :class:`JointCheck` (Bonferroni z-test), :class:`PairVerdict`, :data:`WORSE_IF_LARGER`.
Statistics
    :class:`Estimate`, :func:`mean_estimate`, :func:`rms_estimate`, :func:`z_score`,
    :func:`two_sided_p_value` (delta method on per-replicate values); over time
    :class:`PathEstimate`, :func:`mean_path_estimate`, :func:`rms_path_estimate`.
"""

from ._estimate import (Estimate, PathEstimate, mean_estimate, mean_path_estimate, rms_estimate, rms_path_estimate,
                        two_sided_p_value, z_score)
from ._law import ThetaLaw, theta_law
from ._metrics import (LinkMetrics, OutageProbability, exact_outage, link_metrics, mean_power_factor,
                       outage_probability, outage_threshold, power_factor, quadratic_tail, time_average)
from ._montecarlo import (LINK_PATHS, LINK_QUANTITIES, exact_link_paths, exact_link_values, monte_carlo_link_paths,
                          monte_carlo_link_values, outage_fraction)
from ._study import (MIN_EVENTS, POLICY_PAIRS, STUDY_QUANTITIES, WORSE_IF_LARGER, JointCheck, LinkStudy, PairVerdict,
                     link_study)

__all__ = [
    "ThetaLaw", "theta_law",
    "power_factor", "mean_power_factor", "outage_threshold", "quadratic_tail", "outage_probability",
    "OutageProbability", "exact_outage", "time_average", "LinkMetrics", "link_metrics",
    "LINK_QUANTITIES", "monte_carlo_link_values", "exact_link_values", "outage_fraction",
    "LINK_PATHS", "monte_carlo_link_paths", "exact_link_paths",
    "STUDY_QUANTITIES", "POLICY_PAIRS", "MIN_EVENTS", "WORSE_IF_LARGER", "LinkStudy", "link_study", "JointCheck",
    "PairVerdict",
    "Estimate", "mean_estimate", "rms_estimate", "z_score", "two_sided_p_value",
    "PathEstimate", "mean_path_estimate", "rms_path_estimate",
]
