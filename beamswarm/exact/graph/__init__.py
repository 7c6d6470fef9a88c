"""Exact finite-N theory on an interaction graph (no Monte Carlo).

Every agent follows ``u^k = -K x^k - L xbar^{-k} - k`` with the neighbour mean
``xbar^{-k} = sum_j W_kj x^j``, ``W = Delta^{-1} A`` (:class:`beamswarm.network.Network`).
The stacked state ``X = (x^1..x^N)`` solves

.. math::

    dX = [(I \\otimes \\bar A + W \\otimes \\bar\\Gamma) X - \\mathbf 1 \\otimes Bk]dt
         + (I \\otimes D) dW + (\\mathbf 1 \\otimes D_0) dW^0 ,

and agent k's cost reads ``z^k = (x^k, xbar^{-k})``. Two methods (docs/networks.md):

``modal`` (undirected graphs)
    ``W`` is similar to the symmetric ``S = Delta^{-1/2} A Delta^{-1/2} = U Lambda U'``;
    in the modes ``(U' Delta^{1/2} \\otimes I) X`` the drift is block diagonal,
    ``M_a = Abar + lambda_a Gbar``, so the covariance of modes ``(a, b)`` is
    ``G_ab Phi(lambda_a, lambda_b) + c_a c_b Psi(lambda_a, lambda_b)`` with
    ``G = U' Delta U``, ``c = U' Delta^{1/2} 1`` and ``n x n`` matrices solving
    ``Phi' = M_a Phi + Phi M_b' + DD'`` (``Phi(0) = Sigma0``), ``Psi`` alike with ``D0D0'``
    from 0. Only one ``Phi`` per pair of *distinct* eigenvalues is needed (2 on the complete
    graph, about N/2 on a ring), and ``c`` lives on the eigenvalue 1 (``W 1 = 1``), so every
    agent's mean is the mean field ``eta`` and the common noise enters through one ``Psi``.
    Agent k's cost is ``shared + sum_{alpha,beta} g^k_{alpha beta} j_{alpha beta}`` with the
    pair costs ``j`` and ``g^k_{alpha beta} = (Delta^{-1/2} P_alpha Delta P_beta
    Delta^{-1/2})_kk`` (``P_alpha`` the spectral projectors of ``S``). Cost: one
    eigendecomposition O(N^3), ``p(p+1)/2`` Lyapunov equations of size ``n`` (``p`` distinct
    eigenvalues), and O(N^3) once for all agents' costs.
``dense`` (any graph, directed included, and a deviating agent)
    the full ``N n``-dimensional moment equations ``mu' = calA mu + b``,
    ``P' = calA P + P calA' + Sigma``: O((N n)^3) per step.

Both come in continuous time and as the exact expectation of the Euler-Maruyama estimator
at ``dt = T/steps`` (left-point cost), which is what the engine computes.

:func:`graph_best_response` and :func:`graph_exploitability`: agent k's exact best response
when the others keep their feedbacks. With agent k's control free, the cluster sums
``zeta_alpha = sum_j (E_alpha)_kj x^j`` (``E_alpha = Delta^{-1/2} P_alpha Delta^{1/2}`` the
spectral projectors of ``W``) form a closed controlled system of size ``p n``:
``d zeta_alpha = (M_alpha zeta_alpha + e_alpha B v - h_alpha B k) dt + noise`` with
``v = u^k + K x^k + L xbar^{-k} + k``, ``e_alpha = (P_alpha)_kk``, ``x^k = sum zeta``,
``xbar^{-k} = sum lambda_alpha zeta_alpha``; its LQ problem is agent k's exact best response
(the complete graph gives the ``(x^0, m)`` system of docs/finite_n.md).
"""

from .deviation import GraphBestResponse, GraphExploitability, graph_best_response, graph_exploitability
from .cost import check_graph_theory, graph_exact_cost
from ._result import GraphExactCost
from ._spectrum import CLUSTER_TOL, DENSE_LIMIT, GRAPH_METHODS, circulant_row

__all__ = ["graph_exact_cost", "GraphExactCost", "graph_best_response", "GraphBestResponse", "graph_exploitability",
           "GraphExploitability", "check_graph_theory", "circulant_row", "GRAPH_METHODS", "CLUSTER_TOL",
           "DENSE_LIMIT"]
