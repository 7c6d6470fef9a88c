"""Mean field solvers: the MFG (Nash) and MFC (social optimum) solution by four methods.

Every method returns a :class:`MeanFieldSolution` on the grid ``t_i = i T/K``:

``decoupling``
    ``chi = K(t) eta`` with the non-symmetric Riccati equation for ``K``; adaptive
    high-order integration (DOP853), no iteration. The reference.
``fixed-point``
    damped Picard iteration on the Crank-Nicolson discretized forward-backward system.
``newton``
    Newton's method on the whole discretized system, Riccati equation included.
``direct``
    one sparse LU solve of the discretized forward-backward system.

The payoff per agent is

* MFG: ``J = 1/2 x0'phi0 x0 + x0'chi0 + zeta0 + 1/2 tr(phi0 Sigma0) + int tr(rho phi) dt + J_common``
* MFC: ``J = 1/2 x0'Pi0 x0 + 1/2 tr(phi0 Sigma0) + int tr(rho phi) dt + J_common`` with
  ``Pi0 x0 = phi0 x0 + chi0``,

where ``J_common = 1/2 int tr(W_m P_m) dt + 1/2 tr(W_T P_m(T))`` is the cost of the
common-noise fluctuation of the population mean (covariance ``P_m``) under the
measured-mean feedback; it is zero without common noise. See docs/mathematics.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import trapezoid

from ..errors import SolverError
from . import _continuous, _discrete
from . import _equations as eq

METHODS = ("decoupling", "fixed-point", "newton", "direct")
DEFAULT_STEPS = 2000


@dataclass(frozen=True)
class MeanFieldSolution:
    """Solution of one concept by one method, on a time grid.

    Attributes
    ----------
    concept : {"mfg", "mfc"}
    method : str
    times : ndarray (K+1,)
    phi : ndarray (K+1, n, n)
        Riccati solution; feedback ``u = -R^{-1}B'(phi x + chi)``.
    eta : ndarray (K+1, n)
        Mean field (population mean) flow.
    chi : ndarray (K+1, n)
        Offset of the value function gradient.
    J : float
        Payoff per agent (MFG: equilibrium cost; MFC: social optimum per agent).
    J_parts : dict
        ``mean``, ``idiosyncratic`` and ``common`` parts of ``J``.
    iterations : int
    differences : ndarray
        L2-in-time norm of consecutive iterate differences (empty for non-iterative methods).
    residual : float
        Largest scaled residual of the method's own equations at its solution.
    success : bool
    message : str
    """

    concept: str
    method: str
    times: np.ndarray
    phi: np.ndarray
    eta: np.ndarray
    chi: np.ndarray
    J: float
    J_parts: dict
    iterations: int
    differences: np.ndarray
    residual: float
    success: bool = True
    message: str = ""
    info: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return self.times.size - 1

    def gains(self, model):
        """``(Kx, k)`` with ``u = -Kx x - k``: ``Kx = R^{-1}B' phi``, ``k = R^{-1}B' chi``."""
        RB = np.linalg.solve(model.R, model.B.T)
        return RB @ self.phi, self.chi @ RB.T

    def to_pandas(self):
        """Long table: columns ``concept, method, time, variable, component, value``."""
        import pandas as pd

        n = self.eta.shape[1]
        frames = []
        for var, arr in (("eta", self.eta), ("chi", self.chi)):
            for c in range(n):
                frames.append(pd.DataFrame({"time": self.times, "variable": var, "component": c + 1, "value": arr[:, c]}))
        df = pd.concat(frames, ignore_index=True)
        df.insert(0, "method", self.method)
        df.insert(0, "concept", self.concept)
        return df

    def plot(self, ax=None, **kw):
        from ..plotting import plot_solution

        return plot_solution(self, ax=ax, **kw)


def _payoff(model, concept, times, phi, eta, chi, common):
    """Payoff parts by the trapezoid rule on the grid (consistent with Crank-Nicolson)."""
    idio = 0.5 * np.sum(phi[0] * model.Sigma0) + trapezoid(np.einsum("ij,kji->k", model.rho, phi), times)
    if concept == "mfg":
        rate = np.array([eq.zeta_rate_mfg(model, p, e, c) for p, e, c in zip(phi, eta, chi)])
        zeta0 = eq.zeta_terminal_mfg(model, eta[-1]) + trapezoid(rate, times)
    else:
        zeta0 = 0.0
    mean = eq.mean_part_payoff(model, concept, phi[0], chi[0], zeta0)
    return {"mean": float(mean), "idiosyncratic": float(idio), "common": float(common)}


def _simpson_residual(model, concept, sol, times):
    """Continuous-ODE residual of the dense solution, in integral form by Simpson's rule.

    ``|y(t_{i+1}) - y(t_i) - int f(y)|`` per interval with the integral from the dense
    output at the end points and the midpoint, scaled by ``1 + max|y|`` times the rate size.
    """
    mid = 0.5 * (times[:-1] + times[1:])
    h = times[1] - times[0]
    err = 0.0
    for name, y_of, f_of in (
        ("eta", sol.eta, lambda t: np.einsum("kij,kj->ki", _fb_a(model, concept, sol.phi(t)), sol.eta(t)) - sol.chi(t) @ model.G.T),
        ("chi", sol.chi, lambda t: -(np.einsum("kij,kj->ki", _fb_b(model, concept, sol.phi(t)), sol.chi(t))
                                     + np.einsum("kij,kj->ki", _fb_M(model, concept, sol.phi(t)), sol.eta(t)))),
        ("phi", sol.phi, lambda t: -eq.riccati_rhs(model, sol.phi(t))),
    ):
        y = y_of(times)
        f0, fm, f1 = f_of(times[:-1]), f_of(mid), f_of(times[1:])
        r = y[1:] - y[:-1] - h / 6.0 * (f0 + 4 * fm + f1)
        scale = (1.0 + np.max(np.abs(y))) * h * (1.0 + np.max(np.abs(f0)) / (1.0 + np.max(np.abs(y))))
        err = max(err, float(np.max(np.abs(r)) / scale))
    return err


def _fb_a(model, concept, phis):
    return eq.fb_coefficients(model, concept, phis)[0]


def _fb_b(model, concept, phis):
    return eq.fb_coefficients(model, concept, phis)[1]


def _fb_M(model, concept, phis):
    return np.broadcast_to(eq.fb_coefficients(model, concept, phis)[2], phis.shape)


def solve(model, *, concept: str, method: str = "decoupling", steps: int | None = None,
          damping: float = 0.5, tol: float | None = None, max_iter: int | None = None) -> MeanFieldSolution:
    """Solve the mean field game (``concept="mfg"``) or control (``"mfc"``) problem.

    Parameters
    ----------
    model : LQModel
    concept : {"mfg", "mfc"}
    method : {"decoupling", "fixed-point", "newton", "direct"}
    steps : int, optional
        Number of grid intervals K (default 2000).
    damping : float
        Initial Picard damping (fixed-point only).
    tol, max_iter : optional
        Stopping rule of the iterative methods (relative L2 iterate difference).

    Raises
    ------
    SolverError
        Riccati blow-up, singular discrete system, or no convergence.
    """
    if concept not in eq.CONCEPTS:
        raise SolverError(f"concept: expected one of {', '.join(eq.CONCEPTS)}, got {concept!r}")
    if method not in METHODS:
        raise SolverError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    K = DEFAULT_STEPS if steps is None else int(steps)
    if K < 2:
        raise SolverError(f"steps: expected an integer >= 2, got {steps!r}")
    times = np.linspace(0.0, model.T, K + 1)
    h = model.T / K
    ref = _continuous.dense(model, concept)
    common = ref.common
    info = {}
    if method == "decoupling":
        phi, eta, chi = ref.phi(times), ref.eta(times), ref.chi(times)
        its, diffs = 0, np.array([])
        residual = _simpson_residual(model, concept, ref, times)
        parts = {"mean": ref.mean_part, "idiosyncratic": ref.idiosyncratic, "common": ref.common}
        info["nfev"] = ref.nfev
    else:
        if method == "newton":
            kw = {} if tol is None else {"tol": tol}
            if max_iter is not None:
                kw["max_iter"] = max_iter
            phi, eta, chi, it_info = _discrete.solve_newton(model, concept, h, K, **kw)
            residual = max(_discrete.fb_residual(model, concept, h, phi, eta, chi), _discrete.riccati_residual(model, h, phi))
        else:
            phi = ref.phi(times)
            if method == "direct":
                eta, chi, it_info = _discrete.solve_direct(model, concept, h, phi)
            else:
                kw = {"damping": damping}
                if tol is not None:
                    kw["tol"] = tol
                if max_iter is not None:
                    kw["max_iter"] = max_iter
                eta, chi, it_info = _discrete.solve_fixed_point(model, concept, h, phi, **kw)
            residual = _discrete.fb_residual(model, concept, h, phi, eta, chi)
        its, diffs = it_info["iterations"], it_info["differences"]
        info.update({k: v for k, v in it_info.items() if k not in ("iterations", "differences")})
        parts = _payoff(model, concept, times, phi, eta, chi, common)
    J = sum(parts.values())
    if not np.isfinite(J):
        raise SolverError(f"{concept.upper()} {method}: the payoff is not finite")
    return MeanFieldSolution(
        concept=concept, method=method, times=times, phi=phi, eta=eta, chi=chi, J=float(J), J_parts=parts,
        iterations=int(its), differences=np.asarray(diffs), residual=float(residual), success=True,
        message="converged" if its else "solved", info=info,
    )
