"""Price of anarchy ``PoA = J_MFG / J_MFC``, for the whole cost and per decoupled block."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import LQModel
from ..model.timevar import is_time_varying
from ..tables import LongTable
from .solver import MeanFieldSolution, solve


def state_blocks(model) -> list[list[int]]:
    """Groups of states that no matrix of the model couples (connected components).

    Two states are linked if any of A, Gamma, Q, Qbar, Q_T, Qbar_T, S, S_T, Sigma0,
    D D', D0 D0' or B R^{-1} B' has a nonzero entry between them, or one control drives
    both. Within a block the cost and dynamics are closed, so the model's payoff is the
    sum of the blocks' payoffs.
    """
    n = model.n
    link = np.zeros((n, n), dtype=bool)
    for M in (model.A, model.Gamma, model.Q, model.Qbar, model.Q_T, model.Qbar_T, model.S, model.S_T,
              model.Sigma0, model.D @ model.D.T, model.D0 @ model.D0.T, model.G):
        link |= (M != 0) | (M.T != 0)
    Bnz = model.B != 0
    Rnz = model.R != 0
    ctrl_link = (Bnz.astype(int) @ Rnz.astype(int) @ Bnz.T.astype(int)) > 0
    link |= ctrl_link
    seen, blocks = set(), []
    for start in range(n):
        if start in seen:
            continue
        comp, stack = [], [start]
        while stack:
            i = stack.pop()
            if i in seen:
                continue
            seen.add(i)
            comp.append(i)
            stack.extend(int(j) for j in np.nonzero(link[i])[0] if j not in seen)
        blocks.append(sorted(comp))
    return blocks


def block_model(model, idx) -> LQModel:
    """The sub-model on the states ``idx`` (a block of :func:`state_blocks`)."""
    idx = np.asarray(idx)
    ix = np.ix_(idx, idx)
    ctrl = np.nonzero(np.any(model.B[idx] != 0, axis=0))[0]
    if ctrl.size:
        B, R = model.B[np.ix_(idx, ctrl)], model.R[np.ix_(ctrl, ctrl)]
    else:  # an uncontrolled block (the LoS): a zero input with a unit weight changes nothing
        B, R = np.zeros((idx.size, 1)), np.eye(1)
    D = model.D[idx][:, np.any(model.D[idx] != 0, axis=0)]
    D0 = model.D0[idx][:, np.any(model.D0[idx] != 0, axis=0)] if model.q0 else np.zeros((idx.size, 0))
    return LQModel(
        A=model.A[ix], B=B, Gamma=model.Gamma[ix], D=D if D.size else np.zeros((idx.size, 0)),
        D0=D0 if D0.size else np.zeros((idx.size, 0)), Q=model.Q[ix], Qbar=model.Qbar[ix], Q_T=model.Q_T[ix],
        Qbar_T=model.Qbar_T[ix], R=R, S=model.S[ix], S_T=model.S_T[ix], x0=model.x0[idx],
        Sigma0=model.Sigma0[ix], T=model.T, C=np.eye(idx.size), divergence=model.divergence,
        shared=tuple(model.shared[i] for i in idx), name=f"{model.name}[{','.join(model.state_names[i] for i in idx)}]",
        state_names=tuple(model.state_names[i] for i in idx),
    )


@dataclass(frozen=True)
class PriceOfAnarchy:
    """``PoA = J_policy / J_social``: the cost of a non-cooperative policy over the social optimum.

    One type for the mean field limit (:func:`price_of_anarchy` here, ``n_agents = inf``) and
    for finite N (:func:`beamswarm.exact.price_of_anarchy`).

    Attributes
    ----------
    poa : float
        ``J_policy / J_social`` (``>= 1`` up to solver error).
    J_policy : float
        Per-agent cost of ``policy``: in the limit the MFG equilibrium payoff ``J_MFG``; at
        finite N the exact ``J^N(policy)``.
    J_social : float
        Per-agent social optimum: ``J_MFC`` in the limit, ``J^N_soc`` at finite N.
    n_agents : float
        ``N``; ``math.inf`` for the mean field limit.
    policy : str
        The non-cooperative policy (``"mfg"`` in the limit: the equilibrium).
    method : str
        The mean field method (limit), or ``"continuous"`` / ``"euler"`` (finite N).
    steps : int or None
        Grid intervals of the mean field solve, or the Euler steps at finite N (None: continuous).
    blocks : tuple of dict
        Limit only, when the model splits into uncoupled blocks (:func:`state_blocks`): per
        block ``states`` (indices), ``names``, ``J_mfg``, ``J_mfc``, ``poa``.
    success : bool
        Every solve behind the numbers succeeded; ``message`` says which did not.
    message : str
    mfg, mfc : MeanFieldSolution or None
        The two mean field solutions (limit only).
    cost, social : ExactCost, SocialOptimum or None
        The exact finite-N results (finite N only).
    """

    poa: float
    J_policy: float
    J_social: float
    n_agents: float
    policy: str
    method: str
    steps: int | None
    success: bool
    message: str
    blocks: tuple = ()
    mfg: MeanFieldSolution | None = None
    mfc: MeanFieldSolution | None = None
    cost: object = None
    social: object = None

    @property
    def J_mfg(self) -> float:
        """Alias of :attr:`J_policy` (the name in the mean field limit)."""
        return self.J_policy

    @property
    def J_mfc(self) -> float:
        """Alias of :attr:`J_social` (the name in the mean field limit)."""
        return self.J_social

    def to_pandas(self):
        """Long table (:data:`beamswarm.tables.LONG_COLUMNS`).

        Scalars ``poa``, ``J_mfg``, ``J_mfc`` (the names of ``beamswarm solve`` and its JSON):
        ``J_mfg`` is :attr:`J_policy` (the equilibrium in the limit; at finite N the cost of
        ``attrs["policy"]``) and ``J_mfc`` is :attr:`J_social` (the social optimum). Component
        ``""`` for the whole model and the block's state names joined by ``+`` for each block.
        ``attrs``: ``n_agents``, ``policy``, ``method``, ``steps``, ``success``.
        """
        table = LongTable().scalars({"poa": self.poa, "J_mfg": self.J_policy, "J_mfc": self.J_social})
        for b in self.blocks:
            table.scalars({"poa": b["poa"], "J_mfg": b["J_mfg"], "J_mfc": b["J_mfc"]}, "+".join(b["names"]))
        return table.frame(n_agents=self.n_agents, policy=self.policy, method=self.method, steps=self.steps,
                           success=self.success)


def _outcome(solutions):
    failed = [f"{s.concept.upper()} {s.method}: {s.message}" for s in solutions if not s.success]
    return not failed, "; ".join(failed) if failed else "all solves succeeded"


def price_of_anarchy(model, *, method: str = "decoupling", steps: int | None = None, **options) -> PriceOfAnarchy:
    """Solve both concepts with ``method`` and form ``PoA = J_MFG / J_MFC`` (mean field limit).

    When the model splits into uncoupled blocks (:func:`state_blocks`) each block is solved
    on its own as well and its PoA reported; the block payoffs add up to the total.
    ``options`` (``tol``, ``max_iterations``, ``damping``, ``raise_on_failure``) go to
    :func:`~beamswarm.meanfield.solve` unchanged.

    Returns
    -------
    PriceOfAnarchy
        With ``n_agents = inf``, ``policy = "mfg"``, ``mfg`` and ``mfc`` set.
    """
    mfg = solve(model, concept="mfg", method=method, steps=steps, **options)
    mfc = solve(model, concept="mfc", method=method, steps=steps, **options)
    solutions = [mfg, mfc]
    blocks = []
    # (a time-varying model is reported whole: its blocks would need the schedules split too)
    parts = [list(range(model.n))] if is_time_varying(model) else state_blocks(model)
    if len(parts) > 1:
        for idx in parts:
            sub = block_model(model, idx)
            g = solve(sub, concept="mfg", method=method, steps=steps, **options)
            c = solve(sub, concept="mfc", method=method, steps=steps, **options)
            solutions += [g, c]
            blocks.append({"states": tuple(idx), "names": sub.state_names, "J_mfg": g.J, "J_mfc": c.J, "poa": g.J / c.J})
    success, message = _outcome(solutions)
    return PriceOfAnarchy(poa=mfg.J / mfc.J, J_policy=mfg.J, J_social=mfc.J, n_agents=math.inf, policy="mfg",
                          method=method, steps=mfg.steps, success=success, message=message, blocks=tuple(blocks),
                          mfg=mfg, mfc=mfc)
