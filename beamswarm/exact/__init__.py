"""Exact finite-N theory of the LQ N-agent system (no Monte Carlo, no N-sized arrays).

- :func:`exact_cost`: exact moments and expected costs under any affine policy, with an
  optional deviating agent 0, in continuous time or as the exact expectation of the
  Euler-Maruyama estimator at a given step.
- :func:`best_response`, :func:`exploitability`: agent 0's exact best response to a
  population policy and the epsilon-Nash gap ``eps_N``.
- :func:`gaussian_attenuation`: ``E exp(-a|theta|^2)`` for a Gaussian ``theta``.
- :func:`offset_error`: the exact RMS error of the deterministic offset of ``mfg`` or
  ``mfc`` against the measured mean, ``R^{-1}B'K_t (xbar^{-0}_t - eta_t)``.
- :func:`graph_exact_cost`, :func:`graph_exploitability`: the same on an interaction graph
  (per-agent costs, best responses; docs/networks.md).
- :func:`social_optimum`, :func:`price_of_anarchy`: the cooperative optimum at finite N
  and ``PoA_N = J^N(policy) / J^N_soc``.
- :func:`exact_reference`, :class:`ExactReference`: every exact value a Monte Carlo run should
  match, assembled in one place (:func:`beamswarm.compare` and the link reports take theirs
  from here); :func:`euler_rounding_tolerance`, the tolerance of a zero-variance check.

Derivations: docs/finite_n.md.
"""

from .chaos import exact_chaos
from .deviation import BestResponse, best_response, exploitability
from .moments import METHODS, ExactCost, exact_cost, gaussian_attenuation
from .policy_offsets import OffsetError, offset_error
from .social import SocialOptimum, price_of_anarchy, social_optimum
from .reference import (BEST_RESPONSE, EXPLOITABILITY, GRAPH_EXPLOITABILITY_AGENTS_LIMIT, GRAPH_EXPLOITABILITY_LIMIT,
                        ExactReference, check_exploitability,
                        euler_rounding_tolerance, exact_reference, is_deterministic, run_rounding)
from .graph import GraphBestResponse, GraphExactCost, GraphExploitability, graph_best_response, graph_exact_cost, graph_exploitability  # noqa: E501

__all__ = [
    "exact_chaos",
    "METHODS", "ExactCost", "exact_cost", "gaussian_attenuation",
    "BestResponse", "best_response", "exploitability",
    "OffsetError", "offset_error",
    "SocialOptimum", "social_optimum", "price_of_anarchy",
    "GraphExactCost", "graph_exact_cost", "GraphBestResponse", "graph_best_response", "GraphExploitability",
    "graph_exploitability",
    "ExactReference", "exact_reference", "EXPLOITABILITY", "check_exploitability",
    "euler_rounding_tolerance", "is_deterministic", "run_rounding", "BEST_RESPONSE", "GRAPH_EXPLOITABILITY_LIMIT",
    "GRAPH_EXPLOITABILITY_AGENTS_LIMIT",
]
