"""Price of anarchy ``PoA = J_MFG / J_MFC``, for the whole cost and per decoupled block."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import LQModel
from .solve import MeanFieldSolution, solve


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
    """Both solutions and ``PoA = J_MFG / J_MFC`` (overall and per block)."""

    mfg: MeanFieldSolution
    mfc: MeanFieldSolution
    poa: float
    blocks: tuple  # of dicts: states, names, J_mfg, J_mfc, poa

    @property
    def J_mfg(self) -> float:
        return self.mfg.J

    @property
    def J_mfc(self) -> float:
        return self.mfc.J

    def to_pandas(self):
        import pandas as pd

        rows = [{"block": "all", "J_mfg": self.J_mfg, "J_mfc": self.J_mfc, "poa": self.poa}]
        rows += [{"block": "+".join(b["names"]), "J_mfg": b["J_mfg"], "J_mfc": b["J_mfc"], "poa": b["poa"]} for b in self.blocks]
        return pd.DataFrame(rows)


def price_of_anarchy(model, *, method: str = "decoupling", steps: int | None = None, **kw) -> PriceOfAnarchy:
    """Solve both concepts with ``method`` and form ``PoA = J_MFG / J_MFC``.

    When the model splits into uncoupled blocks (:func:`state_blocks`) each block is solved
    on its own as well and its PoA reported; the block payoffs add up to the total.
    """
    mfg = solve(model, concept="mfg", method=method, steps=steps, **kw)
    mfc = solve(model, concept="mfc", method=method, steps=steps, **kw)
    blocks = []
    parts = state_blocks(model)
    if len(parts) > 1:
        for idx in parts:
            sub = block_model(model, idx)
            g = solve(sub, concept="mfg", method=method, steps=steps, **kw)
            c = solve(sub, concept="mfc", method=method, steps=steps, **kw)
            blocks.append({"states": tuple(idx), "names": sub.state_names, "J_mfg": g.J, "J_mfc": c.J, "poa": g.J / c.J})
    return PriceOfAnarchy(mfg=mfg, mfc=mfc, poa=mfg.J / mfc.J, blocks=tuple(blocks))
