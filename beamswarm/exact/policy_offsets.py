"""How wrong the deterministic offset of ``mfg`` (or ``mfc``) is when the mean is random.

The deterministic-offset policies compute their offset in advance from the mean field
``eta_t``; their measured-mean twins (``mfg-feedback``, ``mfc-feedback``) use the realised
mean of the others instead (:mod:`beamswarm.policy`):

.. math::

    u^{det} = -R^{-1}B'(\\phi_t x + K_t \\eta_t), \\qquad
    u^{fb} = -R^{-1}B'(\\phi_t x + K_t \\bar x^{-k}_t).

Along the population of the deterministic policy the two offsets differ by

.. math::

    e_t = R^{-1}B'K_t\\,(\\bar x^{-0}_t - \\eta_t) = L_t\\,(\\bar x^{-0}_t - \\eta_t),

with ``L_t`` the mean gain of the measured-mean policy. With common noise (a shared line of
sight) ``xbar^{-0}_t`` is random and does not tend to ``eta_t`` as ``N -> inf``, so ``e_t``
does not vanish. Its mean square is exact from the Gaussian moments of
``xi = (x^0, xbar^{-0})`` that :func:`~beamswarm.exact.exact_cost` returns: with
``d_t = E xbar^{-0}_t - eta_t`` and ``S_t = Cov(xbar^{-0}_t)``,

.. math::

    E|e_t|^2 = |L_t d_t|^2 + \\operatorname{tr}(L_t S_t L_t').
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import integrate

from ..errors import ModelError
from ..policy import build_policy

#: The deterministic-offset policies and their measured-mean counterparts.
MEASURED_TWIN = {"mfg": "mfg-feedback", "mfc": "mfc-feedback"}


@dataclass(frozen=True)
class OffsetError:
    """The offset error ``e_t = L_t (xbar^{-0}_t - eta_t)`` of a deterministic-offset policy.

    Attributes
    ----------
    policy, measured : str
        The deterministic-offset policy (``"mfg"`` or ``"mfc"``) and its measured-mean twin.
    times : ndarray (nt,)
        The time grid of the exact moments.
    mean_square : ndarray (nt,)
        ``E|e_t|^2`` [control units squared].
    rms : float
        ``sqrt((1/T) int_0^T E|e_t|^2 dt)`` (trapezoid on :attr:`times`) [control units].
    state_gain, mean_gain : float
        Time averages of the spectral norms ``|R^{-1}B'phi_t|`` (the gain on the agent's own
        state) and ``|L_t| = |R^{-1}B'K_t|`` (the gain on the mean), plain means over the
        grid points.
    """

    policy: str
    measured: str
    times: np.ndarray = field(repr=False)
    mean_square: np.ndarray = field(repr=False)
    rms: float
    state_gain: float
    mean_gain: float


def offset_error(model, exact) -> OffsetError:
    """Exact RMS over ``[0, T]`` of the offset error of a deterministic-offset policy.

    Parameters
    ----------
    model : LQModel
    exact : ExactCost
        Exact moments (:func:`~beamswarm.exact.exact_cost`, continuous or Euler) of the
        population playing ``"mfg"`` or ``"mfc"``, without a deviator.

    Returns
    -------
    OffsetError
        ``E|e_t|^2 = |L_t (E xbar^{-0}_t - eta_t)|^2 + tr(L_t Cov(xbar^{-0}_t) L_t')`` on
        ``exact.times``, its RMS over ``[0, T]`` and the mean sizes of the two gains.

    Raises
    ------
    ModelError
        If ``exact`` is not of ``mfg`` or ``mfc``, or has a deviator.
    """
    if exact.policy not in MEASURED_TWIN or exact.deviator is not None:
        raise ModelError(f"offset_error: expected the exact moments of {' or '.join(MEASURED_TWIN)} without a "
                         f"deviator, got policy {exact.policy!r}, deviator {exact.deviator!r}")
    n = model.n
    t = np.asarray(exact.times, dtype=float)
    measured = MEASURED_TWIN[exact.policy]
    _, L, _ = build_policy(model, measured).sample(t)
    K, _, _ = build_policy(model, exact.policy).sample(t)
    d_mean = exact.xi_mean[:, n:] - exact.eta
    d_cov = exact.xi_cov[:, n:, n:]
    msq = (np.einsum("tai,ti->ta", L, d_mean) ** 2).sum(axis=1) + np.einsum("tai,tij,taj->t", L, d_cov, L)
    rms = math.sqrt(integrate.trapezoid(msq, t, axis=-1) / (t[-1] - t[0]))
    return OffsetError(policy=exact.policy, measured=measured, times=t, mean_square=msq, rms=rms,
                       state_gain=float(np.mean(np.linalg.norm(K, ord=2, axis=(1, 2)))),
                       mean_gain=float(np.mean(np.linalg.norm(L, ord=2, axis=(1, 2)))))


__all__ = ["MEASURED_TWIN", "OffsetError", "offset_error"]
