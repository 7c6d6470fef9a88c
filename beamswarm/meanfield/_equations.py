"""The mean field equations, derived from first principles (see docs/mathematics.md).

With ``G = B R^{-1} B'`` and the Riccati solution ``phi``, both solution concepts
reduce to one linear forward-backward system for the mean ``eta`` and offset ``chi``:

.. math::

    \\dot\\eta = a(t)\\eta - G\\chi, \\quad \\eta(0) = x_0, \\qquad
    -\\dot\\chi = b(t)\\chi + M(t)\\eta, \\quad \\chi(T) = M_T\\eta(T),

where, for the mean field game (Nash),

    a = A + Gamma - G phi,  b = (A - G phi)',  M = phi Gamma - Qbar S,  M_T = -Qbar_T S_T,

and for mean field control (social optimum), ``b`` gains the transpose of the coupling
(the paper's missing term) and ``M`` the derivative of the coupling cost:

    a = A + Gamma - G phi,  b = (A + Gamma - G phi)',
    M = Gamma' phi + phi Gamma + S'Qbar S - Qbar S - S'Qbar,
    M_T = S_T'Qbar_T S_T - Qbar_T S_T - S_T'Qbar_T.

The decoupling ``chi = K eta`` turns it into the non-symmetric Riccati equation
``-K' = K a + b K - K G K + M``, ``K(T) = M_T``.
"""

from __future__ import annotations

import numpy as np

CONCEPTS = ("mfg", "mfc")


def _t(X):
    """Transpose of a matrix or of each matrix of a stack (for 2-D, the same view as ``X.T``).

    Every function here takes either a model (constant coefficients) or the coefficients of a
    time-varying model stacked over a grid (:func:`beamswarm.model.timevar.on_grid`), whose
    fields are ``(K+1, r, c)`` stacks: the formulas broadcast over the leading axis.
    """
    return np.swapaxes(X, -1, -2)


def apply(M, v):
    """``M v`` for a stack of vectors ``v`` (K+1, c): ``v @ M'`` for one matrix, row by row for a stack."""
    return v @ M.T if M.ndim == 2 else np.einsum("kij,kj->ki", M, v)


def riccati_rhs(model, phi: np.ndarray) -> np.ndarray:
    """``-dphi/dt = A'phi + phi A - phi G phi + Q + Qbar`` (right side; ``phi`` may be a stack)."""
    A = model.A
    return _t(A) @ phi + phi @ A - phi @ model.G @ phi + model.Q + model.Qbar


def riccati_terminal(model) -> np.ndarray:
    """``phi(T) = Q_T + Qbar_T``."""
    return model.Q_T + model.Qbar_T


def mean_riccati_rhs(model, Pi: np.ndarray) -> np.ndarray:
    """MFC Riccati for the mean part: ``-Pi' = (A+Gamma)'Pi + Pi(A+Gamma) - Pi G Pi + Q_m``.

    ``Q_m = Q + (I-S)'Qbar(I-S)`` is the weight of the population mean in the social cost.
    """
    F = model.A + model.Gamma
    I = np.eye(model.n)
    Qm = model.Q + _t(I - model.S) @ model.Qbar @ (I - model.S)
    return _t(F) @ Pi + Pi @ F - Pi @ model.G @ Pi + Qm


def mean_riccati_terminal(model) -> np.ndarray:
    I = np.eye(model.n)
    return model.Q_T + _t(I - model.S_T) @ model.Qbar_T @ (I - model.S_T)


def fb_coefficients(model, concept: str, phi: np.ndarray):
    """``(a, b, M)`` of the forward-backward system given ``phi`` (one matrix or a stack)."""
    A, Gam, G, S, Qb = model.A, model.Gamma, model.G, model.S, model.Qbar
    a = A + Gam - G @ phi
    if concept == "mfg":
        b = np.swapaxes(A - G @ phi, -1, -2)
        M = phi @ Gam - Qb @ S
    elif concept == "mfc":
        b = np.swapaxes(A + Gam - G @ phi, -1, -2)
        M = _t(Gam) @ phi + phi @ Gam + _t(S) @ Qb @ S - Qb @ S - _t(S) @ Qb
    else:
        raise ValueError(f"concept must be one of {CONCEPTS}, got {concept!r}")
    return a, b, M


def fb_terminal(model, concept: str) -> np.ndarray:
    """``M_T`` with ``chi(T) = M_T eta(T)``."""
    ST, QbT = model.S_T, model.Qbar_T
    if concept == "mfg":
        return -QbT @ ST
    if concept == "mfc":
        return _t(ST) @ QbT @ ST - QbT @ ST - _t(ST) @ QbT
    raise ValueError(f"concept must be one of {CONCEPTS}, got {concept!r}")


def decoupling_rhs(model, concept: str, phi: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``-dK/dt = K a + b K - K G K + M``."""
    a, b, M = fb_coefficients(model, concept, phi)
    return K @ a + b @ K - K @ model.G @ K + M


def zeta_rate_mfg(model, phi, eta, chi) -> float:
    """Deterministic part of ``-dzeta/dt`` for the MFG value function.

    ``-zeta' = tr(rho phi) - 1/2 chi'G chi + chi'Gamma eta + 1/2 eta'S'Qbar S eta``; the
    ``tr(rho phi)`` term is kept apart (it is the idiosyncratic-noise cost).
    """
    S, Qb = model.S, model.Qbar
    return -0.5 * chi @ model.G @ chi + chi @ model.Gamma @ eta + 0.5 * eta @ _t(S) @ Qb @ S @ eta


def zeta_terminal_mfg(model, eta_T) -> float:
    ST = model.S_T
    return 0.5 * eta_T @ _t(ST) @ model.Qbar_T @ ST @ eta_T


def mean_part_payoff(model, concept: str, phi0, chi0, zeta0_det: float) -> float:
    """Payoff carried by the mean (no noise, no initial spread).

    MFG: ``1/2 x0'phi0 x0 + x0'chi0 + zeta0`` (value function at the mean).
    MFC: ``1/2 x0'Pi0 x0 = 1/2 x0'phi0 x0 + 1/2 x0'chi0`` since ``chi = (Pi - phi) eta``.
    """
    x0 = model.x0
    if concept == "mfg":
        return 0.5 * x0 @ phi0 @ x0 + x0 @ chi0 + zeta0_det
    return 0.5 * x0 @ phi0 @ x0 + 0.5 * x0 @ chi0


def gain_from_phi(model, phi) -> np.ndarray:
    """``R^{-1} B' phi`` (works on stacks of matrices)."""
    return np.linalg.solve(model.R, model.B.T) @ phi
