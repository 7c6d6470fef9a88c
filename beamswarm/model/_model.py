"""The linear-quadratic mean field model.

Agent ``k`` of ``N`` has state ``x^k`` in R^n and control ``u^k`` in R^m:

.. math::

    dx^k = [A x^k + B u^k + \\Gamma \\bar x^{-k}] dt + D dW^k + D_0 dW^0,
    \\qquad \\bar x^{-k} = \\frac{1}{N-1} \\sum_{i \\ne k} x^i,

with ``W^k`` agent k's own Brownian motion (dimension q) and ``W^0`` one Brownian
motion common to all agents (dimension q0). Initial states are iid
``N(x0, Sigma0)``. The cost of agent k is

.. math::

    J^k = \\tfrac12 E\\Big[\\int_0^T x'Qx + u'Ru + (x - S\\bar x^{-k})'\\bar Q(x - S\\bar x^{-k})\\,dt
          + x_T'Q_T x_T + (x_T - S_T\\bar x_T^{-k})'\\bar Q_T(x_T - S_T\\bar x_T^{-k})\\Big].

The tracking error is ``theta = C x``; the received-power attenuation factor is
``exp(-2 |theta|^2 / divergence^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import cached_property

import math

import numpy as np

from ..errors import ModelError

_SYM_RTOL = 1e-10


def _as_matrix(name: str, value, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Convert ``value`` to a finite float matrix, checking its shape."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"field '{name}': expected a matrix of numbers, got {value!r}") from exc
    if arr.ndim == 1 and shape is not None and shape[1] == 1 and arr.shape[0] == shape[0]:
        arr = arr.reshape(shape)
    if arr.ndim != 2:
        raise ModelError(f"field '{name}': expected a 2-D matrix, got an array of shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ModelError(f"field '{name}': expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"field '{name}': all entries must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _as_vector(name: str, value, size: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"field '{name}': expected a vector of numbers, got {value!r}") from exc
    if arr.shape != (size,):
        raise ModelError(f"field '{name}': expected a vector of length {size}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"field '{name}': all entries must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _check_symmetric(name: str, M: np.ndarray) -> None:
    scale = max(1.0, float(np.max(np.abs(M))))
    if not np.allclose(M, M.T, rtol=0.0, atol=_SYM_RTOL * scale):
        raise ModelError(f"field '{name}': expected a symmetric matrix, got {M.tolist()}")


def _check_psd(name: str, M: np.ndarray) -> None:
    _check_symmetric(name, M)
    lam = np.linalg.eigvalsh(M)
    scale = max(1.0, float(np.max(np.abs(lam))))
    if lam.min() < -1e-12 * scale:
        raise ModelError(
            f"field '{name}': expected a symmetric positive semidefinite matrix, "
            f"got smallest eigenvalue {lam.min():.6g}"
        )


def _check_pd(name: str, M: np.ndarray) -> None:
    _check_symmetric(name, M)
    lam = np.linalg.eigvalsh(M)
    if lam.min() <= 0.0:
        raise ModelError(
            f"field '{name}': expected a symmetric positive definite matrix, "
            f"got smallest eigenvalue {lam.min():.6g}"
        )
    if lam.min() < MAX_CONDITION_INV * lam.max():
        raise ModelError(
            f"field '{name}': positive definite only to within rounding (eigenvalues {lam.min():.3g} to "
            f"{lam.max():.3g}, condition number {lam.max() / lam.min():.3g} > {1 / MAX_CONDITION_INV:.0g}): "
            f"its inverse cannot be computed accurately; rescale the controls"
        )


#: A positive definite weight whose eigenvalues spread over more than 1e12 is refused: solving
#: with it loses more than 12 of double precision's 16 digits.
MAX_CONDITION_INV = 1e-12



def power_rate(divergence) -> float:
    """``a = 2 / divergence^2``, the rate of the power factor ``h = exp(-a |theta|^2)`` of a beam of
    divergence ``divergence`` pointed off by ``theta`` (0 for ``None``: no power factor). The one home
    of the formula: the model, the engine, the exact theory and the link metrics all take it here."""
    return 0.0 if divergence is None else 2.0 / float(divergence) ** 2


@dataclass(frozen=True, repr=False)
class LQModel:
    """An immutable, validated linear-quadratic mean field model.

    Parameters
    ----------
    A, B, Gamma : array_like
        Drift ``A`` (n, n), control input ``B`` (n, m), mean field coupling ``Gamma`` (n, n).
    D, D0 : array_like
        Each agent's own noise loading ``D`` (n, q) and the common-noise loading ``D0``
        (n, q0); ``q0 = 0`` (or an all-zero ``D0``) means no common noise.
    Q, Qbar, Q_T, Qbar_T : array_like
        Symmetric positive semidefinite (n, n) state weights (running and terminal).
    R : array_like
        Symmetric positive definite (m, m) control weight.
    S, S_T : array_like
        (n, n) target maps of the mean field deviation penalty.
    x0, Sigma0 : array_like
        Mean (n,) and covariance (n, n) of the iid Gaussian initial states.
    T : float
        Horizon, > 0.
    C : array_like, optional
        (p, n) output map of the tracking error ``theta = C x``; absent (a generic LQ model, no
        optics) means no tracking-error metrics (stored as a (0, n) map).
    divergence : float, optional
        Beam divergence angle of the attenuation factor ``exp(-2|theta|^2/divergence^2)``;
        absent means no power-factor metrics.
    shared : tuple of bool
        ``shared[i]`` marks state ``i`` as one process common to all agents (the shared LoS).
        Validation checks it is consistent: such a state is driven only by shared states and
        common noise and starts deterministic, so it is identical across agents.
    name, state_names : str, tuple of str
        Labels for output.
    """

    A: np.ndarray
    B: np.ndarray
    Gamma: np.ndarray
    D: np.ndarray
    D0: np.ndarray
    Q: np.ndarray
    Qbar: np.ndarray
    Q_T: np.ndarray
    Qbar_T: np.ndarray
    R: np.ndarray
    S: np.ndarray
    S_T: np.ndarray
    x0: np.ndarray
    Sigma0: np.ndarray
    T: float
    C: np.ndarray | None = None
    divergence: float | None = None
    shared: tuple = ()
    name: str = "model"
    state_names: tuple = field(default=())

    def __post_init__(self):
        A = _as_matrix("A", self.A)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ModelError(f"field 'A': expected a square matrix, got shape {A.shape}")
        B = np.array(self.B, dtype=float)
        if B.ndim == 1:
            B = B.reshape(n, -1) if B.size % max(n, 1) == 0 else B
        B = _as_matrix("B", B)
        if B.shape[0] != n or B.shape[1] < 1:
            raise ModelError(f"field 'B': expected shape ({n}, m) with m >= 1, got {B.shape}")
        m = B.shape[1]
        D = _as_matrix("D", np.array(self.D, dtype=float).reshape(n, -1) if np.size(self.D) else np.zeros((n, 0)))
        D0 = _as_matrix("D0", np.array(self.D0, dtype=float).reshape(n, -1) if np.size(self.D0) else np.zeros((n, 0)))
        if D.shape[0] != n:
            raise ModelError(f"field 'D': expected shape ({n}, q), got {D.shape}")
        if D0.shape[0] != n:
            raise ModelError(f"field 'D0': expected shape ({n}, q0), got {D0.shape}")
        sq = (n, n)
        values = {
            "A": A, "B": B, "D": D, "D0": D0,
            "Gamma": _as_matrix("Gamma", self.Gamma, sq),
            "Q": _as_matrix("Q", self.Q, sq),
            "Qbar": _as_matrix("Qbar", self.Qbar, sq),
            "Q_T": _as_matrix("Q_T", self.Q_T, sq),
            "Qbar_T": _as_matrix("Qbar_T", self.Qbar_T, sq),
            "R": _as_matrix("R", self.R, (m, m)),
            "S": _as_matrix("S", self.S, sq),
            "S_T": _as_matrix("S_T", self.S_T, sq),
            "x0": _as_vector("x0", self.x0, n),
            "Sigma0": _as_matrix("Sigma0", self.Sigma0, sq),
        }
        C = (np.zeros((0, n)) if self.C is None or np.size(self.C) == 0
             else _as_matrix("C", np.atleast_2d(np.array(self.C, dtype=float))))
        if C.shape[1] != n:
            raise ModelError(f"field 'C': expected shape (p, {n}), got {C.shape}")
        values["C"] = C
        for name in ("Q", "Qbar", "Q_T", "Qbar_T", "Sigma0"):
            _check_psd(name, values[name])
        _check_pd("R", values["R"])
        try:
            T = float(self.T)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"field 'T': expected a positive number, got {self.T!r}") from exc
        if not np.isfinite(T) or T <= 0:
            raise ModelError(f"field 'T': expected a positive finite horizon, got {self.T!r}")
        values["T"] = T
        if self.divergence is None:
            div = None
        else:
            try:
                div = float(self.divergence)
            except (TypeError, ValueError) as exc:
                raise ModelError(f"field 'divergence': expected a positive number, got {self.divergence!r}") from exc
            if not np.isfinite(div) or div <= 0:
                raise ModelError(f"field 'divergence': expected a positive finite angle, got {self.divergence!r}")
            if not (0.0 < div * div < math.inf):
                # the power factor exp(-2|theta|^2/div^2) needs a finite, nonzero 2/div^2
                raise ModelError(f"field 'divergence': {self.divergence!r} is outside double precision's range "
                                 f"for the power factor exp(-2|theta|^2/div^2) (div^2 = {div * div:g}); expected "
                                 f"1e-150 <= divergence <= 1e150")
        values["divergence"] = div
        shared = tuple(bool(s) for s in self.shared) if len(self.shared) else (False,) * n
        if len(shared) != n:
            raise ModelError(f"field 'shared': expected {n} booleans (one per state), got {len(shared)}")
        values["shared"] = shared
        names = tuple(str(s) for s in self.state_names) if len(self.state_names) else tuple(f"x{i + 1}" for i in range(n))
        if len(names) != n:
            raise ModelError(f"field 'state_names': expected {n} names, got {len(names)}")
        values["state_names"] = names
        for key, val in values.items():
            object.__setattr__(self, key, val)
        self._check_shared()

    def _check_shared(self) -> None:
        c = np.array(self.shared, dtype=bool)
        if not c.any():
            return
        o = ~c
        problems = []
        if np.any(self.A[np.ix_(c, o)]):
            problems.append("A couples a shared state to an agent's own states")
        if np.any(self.Gamma[np.ix_(c, o)]):
            problems.append("Gamma couples a shared state to the others' own states")
        if np.any(self.B[c, :]):
            problems.append("B lets the control act on a shared state")
        if np.any(self.D[c, :]):
            problems.append("D gives a shared state an agent's own noise")
        if np.any(self.Sigma0[c, :]) or np.any(self.Sigma0[:, c]):
            problems.append("Sigma0 gives a shared state a random initial value per agent")
        if problems:
            raise ModelError("field 'shared': a shared state must be identical across agents, but " + "; ".join(problems))

    # ----------------------------------------------------------------- sizes
    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Control dimension."""
        return self.B.shape[1]

    @property
    def q(self) -> int:
        """Dimension of each agent's own Brownian motion."""
        return self.D.shape[1]

    @property
    def q0(self) -> int:
        """Dimension of the common Brownian motion."""
        return self.D0.shape[1]

    @property
    def has_tracking_error(self) -> bool:
        """Whether the model has a tracking-error output ``theta = C x`` (``C`` given)."""
        return self.C.shape[0] > 0

    @property
    def has_power_factor(self) -> bool:
        """Whether the power factor ``exp(-2|theta|^2/divergence^2)`` is defined (``C`` and ``divergence`` given)."""
        return self.has_tracking_error and self.divergence is not None

    @property
    def power_rate(self) -> float:
        """``a = 2 / divergence^2`` of the power factor ``exp(-a |theta|^2)``; 0 without a divergence
        (:func:`power_rate`)."""
        return power_rate(self.divergence)

    @property
    def has_common_noise(self) -> bool:
        return bool(self.q0 and np.any(self.D0))

    @cached_property
    def G(self) -> np.ndarray:
        """``G = B R^{-1} B'``, the control's effect on the drift (computed once, read-only)."""
        G = self.B @ np.linalg.solve(self.R, self.B.T)
        G.setflags(write=False)
        return G

    @property
    def rho(self) -> np.ndarray:
        """``rho = 1/2 D D'`` (the paper prints ``1/2 D' D``, a transpose)."""
        return 0.5 * self.D @ self.D.T

    @property
    def rho0(self) -> np.ndarray:
        """``rho0 = 1/2 D0 D0'``, the common-noise intensity."""
        return 0.5 * self.D0 @ self.D0.T

    def replace(self, **changes) -> "LQModel":
        """A copy with some fields changed (validated again)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        kw.update(changes)
        return LQModel(**kw)

    def __repr__(self) -> str:
        def fmt(a):
            return np.array2string(np.asarray(a), precision=4, suppress_small=True, separator=", ").replace("\n", "")

        lines = [f"LQModel(name={self.name!r}, n={self.n}, m={self.m}, q={self.q}, q0={self.q0}, T={self.T:g}"]
        for name in ("A", "B", "Gamma", "D", "D0", "Q", "Qbar", "Q_T", "Qbar_T", "R", "S", "S_T", "x0", "Sigma0", "C"):
            lines.append(f"  {name}={fmt(getattr(self, name))}")
        lines.append(f"  divergence={self.divergence:g}, shared={self.shared}, state_names={self.state_names})")
        return "\n".join(lines)

    __str__ = __repr__

    # frozen dataclass with arrays: compare by value, hash by identity
    def __eq__(self, other):
        if not isinstance(other, LQModel):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if a.shape != b.shape or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = object.__hash__
