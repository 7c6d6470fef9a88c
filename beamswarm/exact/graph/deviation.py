"""Agent k's exact best response on a graph and the exploitability over the agents."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..._ivp import integrate
from ...errors import ModelError, SolverError
from ...policy import resolve_policy
from ...tables import LongTable
from .. import _lq
from .._coupled import pair_weight
from .._gains import evaluator
from ..moments import check_steps
from ._spectrum import DENSE_LIMIT, Spectrum
from .cost import graph_exact_cost, network_of

@dataclass(frozen=True)
class GraphBestResponse:
    """Agent k's exact best response on a graph (the others keep the population policy).

    Attributes
    ----------
    agent : int
    J_best : float
        Agent k's optimal expected cost (value function of the ``p n``-dimensional LQ problem).
    J_conform : float
        Its cost when it follows the policy (:func:`graph_exact_cost`).
    epsilon : float
        ``J_conform - J_best`` by completing the square along the conforming dynamics
        (``1/2 E int (u - u*)'R(u - u*) dt``; Euler: ``1/2 dt sum E (u - u*)'H(u - u*)``).
    epsilon_difference : float
        ``J_conform - J_best`` itself (a check).
    feedback : tuple
        ``(G, g)`` of the optimal ``u^k = -G zeta - g`` on the cluster sums ``zeta`` (Euler:
        arrays on the grid; continuous: a callable of ``t``).
    n_states : int
        ``p n``, the size of agent k's problem.
    method : str
    steps : int or None
    """

    agent: int
    J_best: float
    J_conform: float
    epsilon: float
    epsilon_difference: float
    feedback: tuple = field(repr=False)
    n_states: int = 0
    method: str = "continuous"
    steps: int | None = None


class _AgentProblem:
    """Agent k's cluster-sum system (docs/networks.md, best response)."""

    def __init__(self, model, spec: Spectrum, k: int):
        e, g = spec.agent(k)
        lam = spec.lam
        p, n = spec.p, model.n
        h = np.zeros(p)
        h[spec.one] = 1.0
        self.model, self.e, self.h, self.lam, self.p, self.n = model, e, h, lam, p, n
        I = np.eye(n)
        DD, C0 = model.D @ model.D.T, model.D0 @ model.D0.T
        self.Z = np.vstack([np.kron(np.ones((1, p)), I), np.kron(lam[None, :], I)])    # z = Z zeta
        self.calB = np.kron(e[:, None], model.B)
        self.Qz = self.Z.T @ pair_weight(model.Q, model.Qbar, model.S) @ self.Z
        self.QzT = self.Z.T @ pair_weight(model.Q_T, model.Qbar_T, model.S_T) @ self.Z
        self.Sigma_w = np.kron(g, DD) + np.kron(np.outer(h, h), C0)
        self.mu0 = np.kron(h, model.x0)
        self.P0 = np.kron(g, model.Sigma0)

    def closed(self, K, L, k):
        """Conforming drift ``(blockdiag M_alpha, -h (x) Bk)``."""
        m = self.model
        Abar, Gbar = m.A - m.B @ K, m.Gamma - m.B @ L
        blocks = [Abar + l * Gbar for l in self.lam]
        from scipy.linalg import block_diag

        return block_diag(*blocks), -np.kron(self.h, m.B @ k)

    def open(self, K, L, k):
        """Agent k's control free: ``(calA_0, b)``."""
        calA, b = self.closed(K, L, k)
        FZ = np.hstack([K, L]) @ self.Z
        return calA + self.calB @ FZ, b + self.calB @ k

    def conform_gains(self, K, L, k):
        return np.hstack([K, L]) @ self.Z, k


def graph_best_response(model, policy, *, network, agent=0, n_agents=None, steps=None,
                        J_conform=None) -> GraphBestResponse:
    """Agent ``agent``'s exact best response when every other agent keeps ``policy`` on the graph.

    The problem has ``p n`` states (``p`` distinct eigenvalues of the weights, ``p <= N``);
    continuous time integrates its Riccati equation (``(p n)^2`` unknowns), ``steps`` solves the
    Euler scheme's discrete Riccati recursion exactly. Undirected graphs.
    """
    net = network_of(network, n_agents, model)
    pop = resolve_policy(model, policy)
    if not net.symmetric:
        raise ModelError(f"network '{net.label}': the best response is solved in the modes of an undirected graph "
                         f"(A = A'); this graph is directed")
    spec = Spectrum(net)
    if spec.p * model.n > DENSE_LIMIT:
        raise ModelError(f"best response: p n = {spec.p * model.n} states > {DENSE_LIMIT}")
    k_agent = int(agent)
    if not 0 <= k_agent < net.n_agents:
        raise ModelError(f"agent: expected an agent in 0..{net.n_agents - 1}, got {agent!r}")
    pr = _AgentProblem(model, spec, k_agent)
    kw = dict(B=pr.calB, Qz=pr.Qz, R=np.asarray(model.R), QzT=pr.QzT, Sigma_w=pr.Sigma_w, mu0=pr.mu0, P0=pr.P0)
    ns = pr.p * pr.n
    R = np.asarray(model.R)
    if steps is None:
        gains = evaluator(pop, model.T)
        sol = _lq.solve_continuous(lambda t: pr.open(*gains(t)), T=model.T, what="graph best-response Riccati "
                                   "equation", **kw)
        if J_conform is None:
            J_conform = graph_exact_cost(model, pop, network=net).J_agents[k_agent]

        def rhs(t, y):
            K, L, k = gains(t)
            G, g = sol.feedback(t)
            calA, b = pr.closed(K, L, k)
            Fc, kc = pr.conform_gains(K, L, k)
            mu, P = y[:ns], y[ns:ns + ns * ns].reshape(ns, ns)
            dF, dk = Fc - G[0], kc - g[0]
            RdF = R @ dF
            M2 = P + np.outer(mu, mu)
            rate = np.sum((dF.T @ RdF) * M2) + 2.0 * (dk @ RdF) @ mu + dk @ R @ dk
            AP = calA @ P
            return np.concatenate([calA @ mu + b, (AP + AP.T + pr.Sigma_w).ravel(), [0.5 * rate]])

        y0 = np.concatenate([pr.mu0, pr.P0.ravel(), [0.0]])
        atol = np.full(y0.size, _lq.RTOL * max(1.0, float(np.max(np.abs(model.x0)))))
        atol[-1] = np.inf
        reg = integrate(rhs, (0.0, model.T), y0, what="graph best-response regret", method="DOP853", rtol=_lq.RTOL,
                        atol=atol)
        if not reg.success:
            raise SolverError(f"graph best-response regret integration failed: {reg.message}")
        eps = float(reg.y[-1, -1])
        feedback, method = sol.feedback, "continuous"
    else:
        K_steps = check_steps(steps)
        dt = model.T / K_steps
        t = np.arange(K_steps) * dt
        Kp, Lp, kp = pop.sample(t)
        A_grid = np.empty((K_steps, ns, ns))
        b_grid = np.empty((K_steps, ns))
        for i in range(K_steps):
            A_grid[i], b_grid[i] = pr.open(Kp[i], Lp[i], kp[i])
        sol = _lq.solve_euler(A_grid, b_grid, dt=dt, **kw)
        if J_conform is None:
            J_conform = graph_exact_cost(model, pop, network=net, steps=K_steps).J_agents[k_agent]
        mu, P = pr.mu0.copy(), pr.P0.copy()
        eps = 0.0
        for i in range(K_steps):
            calA, b = pr.closed(Kp[i], Lp[i], kp[i])
            Fc, kc = pr.conform_gains(Kp[i], Lp[i], kp[i])
            dF, dk = Fc - sol.G[i], kc - sol.g[i]
            H = sol.H[i]
            M2 = P + np.outer(mu, mu)
            eps += 0.5 * dt * (np.sum((dF.T @ H @ dF) * M2) + 2.0 * (dk @ H @ dF) @ mu + dk @ H @ dk)
            Ph = np.eye(ns) + dt * calA
            mu = Ph @ mu + dt * b
            P = Ph @ P @ Ph.T + dt * pr.Sigma_w
        feedback, method = (sol.G, sol.g), "euler"
    return GraphBestResponse(agent=k_agent, J_best=float(sol.value), J_conform=float(J_conform), epsilon=float(eps),
                             epsilon_difference=float(J_conform - sol.value), feedback=feedback, n_states=ns,
                             method=method, steps=steps)


@dataclass(frozen=True)
class GraphExploitability:
    """Exploitability of a policy on a graph, agent by agent.

    Attributes
    ----------
    agents : ndarray (k,)
        The agents solved (all by default; agent 0 alone stands for all on the complete graph
        and on a ring, whose automorphisms map any agent to any other).
    epsilon, J_best, J_conform : ndarray (k,)
    max, mean : float
        Over the agents solved (over all agents when one stands for all).
    argmax : int
    method : str
    steps : int or None
    """

    agents: np.ndarray
    epsilon: np.ndarray
    J_best: np.ndarray
    J_conform: np.ndarray
    max: float
    mean: float
    argmax: int
    method: str
    steps: int | None

    def to_pandas(self):
        """Long table: per agent ``epsilon``, ``J_best``, ``J_conform`` (component = agent);
        scalars ``epsilon_max``, ``epsilon_mean``."""
        table = LongTable().scalars({"epsilon_max": self.max, "epsilon_mean": self.mean})
        comps = tuple(str(int(a)) for a in self.agents)
        for q in ("epsilon", "J_best", "J_conform"):
            table.series(q, [np.nan], np.asarray(getattr(self, q))[None, :], comps)
        return table.frame(method=self.method, steps=self.steps)


def graph_exploitability(model, policy, *, network, n_agents=None, steps=None, agents=None) -> GraphExploitability:
    """``eps^k = J^k(policy) - min J^k`` for the agents asked (default: all; see
    :class:`GraphExploitability`). Cost: one ``p n``-state LQ problem per agent."""
    net = network_of(network, n_agents)
    pop = resolve_policy(model, policy)
    transitive = net.is_complete or net.kind == "ring"
    if agents is None:
        agents = [0] if transitive else range(net.n_agents)
    agents = np.array(list(agents), dtype=np.int64)
    ex = graph_exact_cost(model, pop, network=net, steps=steps)
    res = [graph_best_response(model, pop, network=net, agent=int(a), steps=steps, J_conform=ex.J_agents[a])
           for a in agents]
    eps = np.array([r.epsilon for r in res])
    i = int(np.argmax(eps))
    return GraphExploitability(agents=agents, epsilon=eps, J_best=np.array([r.J_best for r in res]),
                               J_conform=np.array([r.J_conform for r in res]), max=float(eps.max()),
                               mean=float(eps.mean()), argmax=int(agents[i]),
                               method="continuous" if steps is None else "euler", steps=steps)
