"""The dense (any-time) decoupling solution of the mean field equations, cached per model.

With ``chi = K(t) eta`` the forward-backward system decouples into the Riccati equation for
``phi``, the non-symmetric Riccati equation for ``K`` (both backward from ``T``) and the
mean equation for ``eta`` (forward from ``x0``):

.. math::

    -\\dot\\phi = A'\\phi + \\phi A - \\phi G\\phi + Q + \\bar Q, \\qquad
    -\\dot K = K a + b K - K G K + M, \\qquad
    \\dot\\eta = (a - G K)\\eta,

integrated adaptively (DOP853, ``rtol = 1e-11``) with dense output. This is the reference
every grid method is checked against, the ``decoupling`` method of :func:`solve`, and the
source of the gains of the mean field policies (:func:`beamswarm.policy.build_policy`).
"""

from __future__ import annotations

from ._continuous import RTOL, DenseSolution, dense


def decoupling_solution(model, concept: str) -> DenseSolution:
    """The dense decoupling solution of ``concept`` (``"mfg"`` or ``"mfc"``) for ``model``.

    Cached by model identity (models are immutable), so the policies, the solvers and the
    CLI share one integration per model and concept.

    Returns
    -------
    DenseSolution
        ``phi(t)``, ``K(t)``, ``eta(t)``, ``chi(t)`` at any times in ``[0, T]``; the payoff
        ``J`` and its parts; the integration tolerances ``rtol``, ``atol_backward``,
        ``atol_forward``.

    Raises
    ------
    SolverError
        If a Riccati or mean equation blows up before reaching the end of ``[0, T]``.
    """
    return dense(model, concept)


__all__ = ["decoupling_solution", "DenseSolution", "RTOL"]
