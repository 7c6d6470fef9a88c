"""Optical beam tracking as a linear-quadratic mean field model.

Each agent ``k`` (a transmitter) steers its pointing angle ``p^k`` in R^{n_p} with the
control ``u^k`` in R^m, while the line of sight (LoS) ``l^k`` in R^{n_l} to its receiver
wanders on its own:

.. math::

    dp^k = [A_p p^k + B_p u^k + \\Gamma_p \\bar p^{-k}] dt + D_p dW^{p,k}, \\qquad
    dl^k = [A_l l^k + \\Gamma_l \\bar l^{-k}] dt + D_l dW^{l,k}.

The tracking error (pointing minus line of sight) is

.. math::  \\theta^k = C_p p^k - C_l l^k \\in R^p,

and it attenuates the received power by ``exp(-2 |theta|^2 / divergence^2)``. The augmented
state ``x = [p; l]`` turns this into an :class:`~beamswarm.model.LQModel` with

.. math::

    A = \\mathrm{diag}(A_p, A_l), \\quad B = \\begin{bmatrix} B_p \\\\ 0 \\end{bmatrix}, \\quad
    \\Gamma = \\mathrm{diag}(\\Gamma_p, \\Gamma_l), \\quad C = [C_p, \\; -C_l].

Two readings of the LoS noise:

``shared_los=False``
    the paper's augmented model: every agent has its own LoS driven by its own noise,
    ``D = diag(D_p, D_l)`` and no common noise (``D0`` is n x 0).
``shared_los=True``
    one LoS common to all agents, driven by the common Brownian motion ``W^0``:
    ``D = [D_p; 0]``, ``D0 = [0; D_l]``, and the LoS states are marked ``shared``. The LoS must
    then start deterministic (the same for every agent). Since every agent sees the same
    LoS, ``\\bar l^{-k} = l`` and the LoS drift is effectively ``(A_l + Gamma_l) l``.

Noise may be given as a loading ``D`` or as the intensity ``rho = 1/2 D D'`` (the paper's
parametrisation); :func:`noise_loading` recovers ``D`` from ``rho``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import block_diag

from ..errors import ModelError
from ._model import LQModel, _as_matrix, _check_psd

__all__ = ["PointingBlock", "LosBlock", "QuadraticCost", "optical_beam_model", "noise_loading"]


# ---------------------------------------------------------------- coercion helpers
def _matrix(name: str, value: Any, *, rows: int | None = None, cols: int | None = None,
            vector: str = "column") -> np.ndarray:
    """A finite float matrix from a scalar (1 x 1), a vector (a column, or a row) or a matrix."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"field '{name}': expected a matrix of numbers, got {value!r}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(-1, 1) if vector == "column" else arr.reshape(1, -1)
    arr = _as_matrix(name, arr)
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        want = f"({'?' if rows is None else rows}, {'?' if cols is None else cols})"
        raise ModelError(f"field '{name}': expected shape {want}, got {arr.shape}")
    return arr


def _square(name: str, value: Any, size: int | None = None) -> np.ndarray:
    arr = _matrix(name, value)
    if arr.shape[0] != arr.shape[1] or (size is not None and arr.shape[0] != size):
        want = "a square matrix" if size is None else f"shape ({size}, {size})"
        raise ModelError(f"field '{name}': expected {want}, got shape {arr.shape}")
    return arr


def noise_loading(rho: Any, *, name: str = "rho") -> np.ndarray:
    """The noise loading ``D`` with intensity ``rho``.

    Returns the symmetric positive semidefinite square root

    .. math::  D = (2\\rho)^{1/2}, \\qquad \\text{so that} \\quad \\tfrac12 D D' = \\rho,

    computed from the eigendecomposition of ``2 rho`` (round-off negative eigenvalues are
    clipped to zero).

    Parameters
    ----------
    rho : array_like
        Symmetric positive semidefinite (n, n) intensity; a scalar means a 1 x 1 matrix.
    name : str
        Field name used in error messages.

    Returns
    -------
    numpy.ndarray
        The (n, n) loading ``D``.

    Raises
    ------
    ModelError
        If ``rho`` is not a finite, square, symmetric positive semidefinite matrix.
    """
    r = _square(name, rho)
    _check_psd(name, r)
    lam, V = np.linalg.eigh(r + r.T)  # = 2 rho, symmetrised
    D = (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T
    return 0.5 * (D + D.T)


def _loading(prefix: str, D: Any, rho: Any, rows: int) -> np.ndarray:
    if D is not None:
        return _matrix(f"{prefix}.D", D, rows=rows)
    return noise_loading(_square(f"{prefix}.rho", rho, rows), name=f"{prefix}.rho")


def _check_one_noise(prefix: str, D: Any, rho: Any) -> None:
    if (D is None) == (rho is None):
        got = "both" if D is not None else "neither"
        raise ModelError(f"field '{prefix}.D': give exactly one of '{prefix}.D' or '{prefix}.rho', got {got}")


def _add_tracking_cost(Q: np.ndarray, C: np.ndarray, W: Any, *, name: str) -> np.ndarray:
    """``Q + C' W C``: the weight ``W`` on the tracking error ``theta = C x``, as a state weight."""
    if W is None:
        return Q
    if C is None:
        from ..errors import ModelError

        raise ModelError(f"field '{name}': a weight on the tracking error needs the output map C")
    p = C.shape[0]
    W = _square(name, W, p)
    _check_psd(name, W)
    return Q + C.T @ W @ C


def _names(given, prefix: str, size: int, field: str) -> tuple:
    if given is None or len(given) == 0:
        return (prefix,) if size == 1 else tuple(f"{prefix}_{i + 1}" for i in range(size))
    names = tuple(str(s) for s in given)
    if len(names) != size:
        raise ModelError(f"field '{field}': expected {size} names, got {len(names)}")
    return names


# ---------------------------------------------------------------- parameter blocks
@dataclass(frozen=True)
class PointingBlock:
    """Dynamics of one agent's pointing angle ``p`` (n_p states, m controls).

    .. math::  dp = [A p + B u + \\Gamma \\bar p^{-k}] dt + D dW^{p,k}

    Parameters
    ----------
    A, Gamma : array_like
        (n_p, n_p) drift and coupling to the others' mean pointing.
    B : array_like
        (n_p, m) control input; a vector is a column (m = 1).
    C : array_like
        (p, n_p) map from pointing to the tracking-error space; a vector is a row (p = 1).
    D, rho : array_like, optional
        Exactly one: the (n_p, q_p) noise loading ``D``, or the (n_p, n_p) intensity
        ``rho = 1/2 D D'``.
    state_names : sequence of str, optional
        Labels of the n_p pointing states; default ``pointing`` or ``pointing_1, ...``.

    A scalar stands for a 1 x 1 matrix throughout. The arrays are validated when the
    model is built by :func:`optical_beam_model`.
    """

    A: Any
    B: Any
    Gamma: Any
    C: Any
    D: Any = None
    rho: Any = None
    state_names: tuple = ()

    def __post_init__(self):
        _check_one_noise("pointing", self.D, self.rho)


@dataclass(frozen=True)
class LosBlock:
    """Dynamics of the line of sight ``l`` (n_l states, no control).

    .. math::  dl = [A l + \\Gamma \\bar l^{-k}] dt + D dW^{l}

    Parameters
    ----------
    A : array_like
        (n_l, n_l) drift.
    C : array_like
        (p, n_l) map from LoS to the tracking-error space; a vector is a row (p = 1).
    Gamma : array_like, optional
        (n_l, n_l) coupling to the others' mean LoS; default zero. The paper's augmented
        model has ``Gamma = I`` on the whole state, i.e. ``Gamma_l = 1``.
    D, rho : array_like, optional
        Exactly one: the (n_l, q_l) noise loading ``D``, or the (n_l, n_l) intensity
        ``rho = 1/2 D D'``.
    state_names : sequence of str, optional
        Labels of the n_l LoS states; default ``los`` or ``los_1, ...``.
    """

    A: Any
    C: Any
    Gamma: Any = None
    D: Any = None
    rho: Any = None
    state_names: tuple = ()

    def __post_init__(self):
        _check_one_noise("los", self.D, self.rho)


@dataclass(frozen=True)
class QuadraticCost:
    """Cost weights on the augmented state ``x = [p; l]`` (n = n_p + n_l) and the control.

    Parameters
    ----------
    Q, Qbar, Q_T, Qbar_T : array_like
        (n, n) symmetric positive semidefinite running and terminal weights of the state and
        of its deviation ``x - S xbar`` from the (mapped) mean of the others.
    R : array_like
        (m, m) symmetric positive definite control weight; a scalar when m = 1.
    S, S_T : array_like, optional
        (n, n) target maps of the deviation penalty; default the identity (penalise the
        deviation from the others' mean itself).
    """

    Q: Any
    Qbar: Any
    Q_T: Any
    Qbar_T: Any
    R: Any
    S: Any = None
    S_T: Any = None


# ---------------------------------------------------------------- builder
def optical_beam_model(
    *,
    pointing: PointingBlock,
    los: LosBlock,
    cost: QuadraticCost,
    x0: Any,
    T: float,
    divergence: float,
    shared_los: bool,
    Sigma0: Any = None,
    tracking_weight: Any = None,
    tracking_weight_T: Any = None,
    name: str = "optical",
) -> LQModel:
    """Build the augmented LQ mean field model of optical beam tracking.

    The state is ``x = [p; l]`` (pointing, then line of sight), with

    .. math::

        A = \\mathrm{diag}(A_p, A_l), \\quad B = [B_p; 0], \\quad
        \\Gamma = \\mathrm{diag}(\\Gamma_p, \\Gamma_l), \\quad
        C = [C_p, -C_l] \\;\\Rightarrow\\; \\theta = C_p p - C_l l,

    and the noise ``D = diag(D_p, D_l)``, ``D0`` empty (``shared_los=False``), or
    ``D = [D_p; 0]``, ``D0 = [0; D_l]`` with the LoS states shared (``shared_los=True``).
    A tracking weight adds a cost on ``theta``:

    .. math::  Q \\leftarrow Q + C' W C, \\qquad Q_T \\leftarrow Q_T + C' W_T C.

    Parameters
    ----------
    pointing : PointingBlock
        Pointing dynamics (n_p states, m controls).
    los : LosBlock
        Line-of-sight dynamics (n_l states); its ``C`` must have as many rows as the
        pointing ``C``.
    cost : QuadraticCost
        Weights on the augmented (n, n) state and the (m, m) control.
    x0 : array_like
        (n,) mean initial state ``[p0; l0]``.
    T : float
        Horizon, > 0.
    divergence : float
        Beam divergence, in the units of ``theta``, > 0.
    shared_los : bool
        Whether the LoS is one process common to all agents (see above).
    Sigma0 : array_like, optional
        (n, n) covariance of the initial state; default zero (deterministic). With
        ``shared_los=True`` its LoS rows and columns must be zero.
    tracking_weight, tracking_weight_T : array_like, optional
        (p, p) symmetric positive semidefinite running and terminal weights ``W``, ``W_T``
        on the tracking error ``theta``; default none.
    name : str
        Model name.

    Returns
    -------
    LQModel
        The validated augmented model; ``state_names`` joins the pointing and LoS names.

    Raises
    ------
    ModelError
        Naming the offending field (``pointing.A``, ``los.C``, ``Q``, ``Sigma0``, ...).
    """
    A_p = _square("pointing.A", pointing.A)
    n_p = A_p.shape[0]
    B_p = _matrix("pointing.B", pointing.B, rows=n_p)
    Gamma_p = _square("pointing.Gamma", pointing.Gamma, n_p)
    D_p = _loading("pointing", pointing.D, pointing.rho, n_p)
    C_p = _matrix("pointing.C", pointing.C, cols=n_p, vector="row")
    p = C_p.shape[0]

    A_l = _square("los.A", los.A)
    n_l = A_l.shape[0]
    Gamma_l = np.zeros((n_l, n_l)) if los.Gamma is None else _square("los.Gamma", los.Gamma, n_l)
    D_l = _loading("los", los.D, los.rho, n_l)
    C_l = _matrix("los.C", los.C, rows=p, cols=n_l, vector="row")

    n, m = n_p + n_l, B_p.shape[1]
    C = np.hstack([C_p, 0.0 - C_l])  # 0 - C_l, not -C_l: no negative zeros
    Q = _add_tracking_cost(_square("Q", cost.Q, n), C, tracking_weight, name="tracking_weight")
    Q_T = _add_tracking_cost(_square("Q_T", cost.Q_T, n), C, tracking_weight_T, name="tracking_weight_T")
    Sigma0 = np.zeros((n, n)) if Sigma0 is None else _square("Sigma0", Sigma0, n)

    if shared_los:
        if np.any(Sigma0[n_p:, :]) or np.any(Sigma0[:, n_p:]):
            raise ModelError(
                "field 'Sigma0': with a shared line of sight the LoS is the same for every agent, "
                f"so its initial state must be deterministic; the LoS rows/columns (states {n_p + 1}..{n}) "
                f"of Sigma0 must be zero, got {Sigma0.tolist()}"
            )
        D = np.vstack([D_p, np.zeros((n_l, D_p.shape[1]))])
        D0 = np.vstack([np.zeros((n_p, D_l.shape[1])), D_l])
        shared = (False,) * n_p + (True,) * n_l
    else:
        D = block_diag(D_p, D_l)
        D0 = np.zeros((n, 0))
        shared = (False,) * n

    state_names = (_names(pointing.state_names, "pointing", n_p, "pointing.state_names")
                   + _names(los.state_names, "los", n_l, "los.state_names"))
    eye = np.eye(n)
    return LQModel(
        A=block_diag(A_p, A_l),
        B=np.vstack([B_p, np.zeros((n_l, m))]),
        Gamma=block_diag(Gamma_p, Gamma_l),
        D=D,
        D0=D0,
        Q=Q,
        Qbar=_square("Qbar", cost.Qbar, n),
        Q_T=Q_T,
        Qbar_T=_square("Qbar_T", cost.Qbar_T, n),
        R=_square("R", cost.R, m),
        S=eye if cost.S is None else _square("S", cost.S, n),
        S_T=eye if cost.S_T is None else _square("S_T", cost.S_T, n),
        x0=x0,
        Sigma0=Sigma0,
        T=T,
        C=C,
        divergence=divergence,
        shared=shared,
        name=name,
        state_names=state_names,
    )
