"""Mean field solvers: the MFG (Nash) and MFC (social optimum) solution by four methods.

The methods live in the registry :data:`SOLVERS` (name -> :class:`SolverMethod`, like
scipy's ``solve_ivp`` METHODS); :data:`METHODS` is the tuple of their names.

``decoupling``
    ``chi = K(t) eta`` with the non-symmetric Riccati equation for ``K``; adaptive
    high-order integration (DOP853), no iteration. The reference.
``fixed-point``
    damped Picard iteration on the Crank-Nicolson discretized forward-backward system.
``newton``
    Newton's method on the whole discretized system, Riccati equation included.
``direct``
    one sparse LU solve of the discretized forward-backward system.

The solver contract
-------------------
A method is a function ``method(model, concept, times, reference, **options)`` returning a
:class:`MethodOutput`; :func:`solve` validates the arguments, builds the grid
``t_i = i T/K`` (``K = steps``, default :data:`beamswarm.defaults.SOLVER_STEPS`), passes the
cached dense decoupling solution as ``reference`` (its ``phi`` for the fixed-point and
direct methods, its common-noise payoff for all), and assembles the
:class:`MeanFieldSolution`. The fields mean, for every method:

``iterations``
    iterations performed (0 for ``decoupling``, 1 for the single ``direct`` solve);
``differences``
    ``d_j``, the discrete L2-in-time norm ``sqrt(h sum_i |y^j_i - y^{j-1}_i|^2)`` of
    consecutive iterates (``eta, chi`` for fixed-point; ``phi, eta, chi`` for Newton);
    empty for non-iterative methods. An iterative method stops at the first ``j`` with
    ``d_j <= tol (1 + |y^j|)``;
``residual``
    largest scaled residual of the method's own equations at the returned solution
    (discrete Crank-Nicolson equations for the grid methods, the ODEs in integral form by
    Simpson's rule for ``decoupling``);
``status``
    :data:`STATUS_CONVERGED` (0): solved, or the stopping rule was met;
    :data:`STATUS_MAX_ITERATIONS` (1): ``max_iterations`` reached first;
    :data:`STATUS_STALLED` (2): the fixed-point damping fell below its floor;
``success``
    ``status == 0``; ``message`` says what happened in words.

A method that cannot return a finite solution (a Riccati blow-up, a singular system, a
diverging iterate) raises :class:`~beamswarm.errors.SolverError` instead; so does
:func:`solve` with ``raise_on_failure=True`` when ``success`` is False. By default it
returns the unconverged last iterate with ``success=False``.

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
from types import MappingProxyType
from typing import Callable

import numpy as np
from scipy.integrate import trapezoid

from .. import defaults
from .. import budget
from ..errors import SolverError
from ..model.timevar import frozen, is_time_varying, on_grid, point
from ..tables import LongTable
from . import _discrete
from . import _equations as eq
from ._discrete import STATUS_CONVERGED, STATUS_MAX_ITERATIONS, STATUS_STALLED
from .decoupling import decoupling_solution

#: Deprecated alias of :data:`beamswarm.defaults.SOLVER_STEPS`.
DEFAULT_STEPS = defaults.SOLVER_STEPS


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
    iterations, differences, residual, status, success, message
        As in the solver contract (:mod:`beamswarm.meanfield.solver`).
    state_names : tuple of str
        The model's state names (components of ``eta`` and ``chi``).
    info : dict
        Method-specific extras (``nfev`` of the decoupling integration, the final
        ``damping`` of the fixed point).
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
    status: int
    success: bool
    message: str
    state_names: tuple
    info: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return self.times.size - 1

    def gains(self, model):
        """``(Kx, k)`` with ``u = -Kx x - k``: ``Kx = R^{-1}B' phi``, ``k = R^{-1}B' chi`` (``R, B``
        at the grid times when they vary)."""
        if is_time_varying(model):
            c = on_grid(model, self.times)
            RB = np.linalg.solve(c.R, np.swapaxes(c.B, -1, -2))
            return RB @ self.phi, np.einsum("kij,kj->ki", RB, self.chi)
        RB = np.linalg.solve(model.R, model.B.T)
        return RB @ self.phi, self.chi @ RB.T

    def to_pandas(self):
        """Long table (:data:`beamswarm.tables.LONG_COLUMNS`).

        Scalars ``J`` (component ``""``), ``J_part`` (components ``mean``,
        ``idiosyncratic``, ``common``), ``residual`` and ``iterations``; series ``eta`` and
        ``chi`` by state name and ``phi`` by ``"row,column"`` state names. ``attrs``:
        ``concept``, ``method``, ``steps``, ``status``, ``success``, ``message``.
        """
        names = self.state_names
        pairs = [f"{a},{b}" for a in names for b in names]
        table = LongTable().scalar("J", self.J)
        for part, value in self.J_parts.items():
            table.scalar("J_part", value, part)
        table.scalars({"residual": self.residual, "iterations": self.iterations})
        table.series("eta", self.times, self.eta, names)
        table.series("chi", self.times, self.chi, names)
        table.series("phi", self.times, self.phi.reshape(self.times.size, -1), pairs)
        return table.frame(concept=self.concept, method=self.method, steps=self.steps, status=self.status,
                           success=self.success, message=self.message)

    def plot(self, ax=None, **kw):
        from ..plotting import plot_solution

        return plot_solution(self, ax=ax, **kw)


@dataclass(frozen=True)
class MethodOutput:
    """What a registered method returns to :func:`solve` (see the solver contract).

    ``phi, eta, chi`` on the grid, the payoff parts, and the fields of the same names of
    :class:`MeanFieldSolution`.
    """

    phi: np.ndarray
    eta: np.ndarray
    chi: np.ndarray
    J_parts: dict
    iterations: int
    differences: np.ndarray
    residual: float
    status: int
    message: str
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SolverMethod:
    """One entry of :data:`SOLVERS`.

    Attributes
    ----------
    name : str
    function : callable
        ``function(model, concept, times, reference, **options) -> MethodOutput``.
    options : mapping
        The options the method accepts, with their defaults (``tol``, ``max_iterations``,
        ``damping``); :func:`solve` refuses any other.
    iterative : bool
    summary : str
    """

    name: str
    function: Callable
    options: MappingProxyType
    iterative: bool
    summary: str


def _payoff(model, concept, times, phi, eta, chi, common):
    """Payoff parts by the trapezoid rule on the grid (consistent with Crank-Nicolson); a
    time-varying model's ``rho(t) = 1/2 DD'(t)`` and rates are read at the grid points, its
    terminal weights at ``T``."""
    c = on_grid(model, times)
    rho_phi = np.einsum("ij,kji->k", c.rho, phi) if c.rho.ndim == 2 else np.einsum("kij,kji->k", c.rho, phi)
    idio = 0.5 * np.sum(phi[0] * model.Sigma0) + trapezoid(rho_phi, times)
    if concept == "mfg":
        rate = np.array([eq.zeta_rate_mfg(point(c, i), p, e, x) for i, (p, e, x) in enumerate(zip(phi, eta, chi))])
        zeta0 = eq.zeta_terminal_mfg(frozen(model, model.T), eta[-1]) + trapezoid(rate, times)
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
    # a time-varying model's rates are read inside each interval (a jump at a grid point
    # belongs to the interval it starts)
    ends = np.nextafter(times[1:], times[:-1]) if is_time_varying(model) else times[1:]
    rates = [_dense_rates(model, concept, sol, t) for t in (times[:-1], mid, ends)]
    phi, _, eta, chi = sol.sample(times)
    err = 0.0
    for name, y in (("eta", eta), ("chi", chi), ("phi", phi)):
        f0, fm, f1 = (r[name] for r in rates)
        r = y[1:] - y[:-1] - h / 6.0 * (f0 + 4 * fm + f1)
        scale = (1.0 + np.max(np.abs(y))) * h * (1.0 + np.max(np.abs(f0)) / (1.0 + np.max(np.abs(y))))
        err = max(err, float(np.max(np.abs(r)) / scale))
    return err


def _dense_rates(model, concept, sol, t):
    """The right-hand sides of the ``eta``, ``chi`` and ``phi`` equations at the dense solution,
    at the times ``t`` (the dense output evaluated once for all three)."""
    c = on_grid(model, t) if is_time_varying(model) else model
    phi, _, eta, chi = sol.sample(t)
    a, b, M = eq.fb_coefficients(c, concept, phi)
    return {
        "eta": np.einsum("kij,kj->ki", a, eta) - eq.apply(c.G, chi),
        "chi": -(np.einsum("kij,kj->ki", b, chi) + np.einsum("kij,kj->ki", np.broadcast_to(M, phi.shape), eta)),
        "phi": -eq.riccati_rhs(c, phi),
    }


def _decoupling(model, concept, times, reference):
    """Sample the dense decoupling solution on the grid; residual by Simpson's rule."""
    ref = reference
    return MethodOutput(
        phi=ref.phi(times), eta=ref.eta(times), chi=ref.chi(times),
        J_parts={"mean": ref.mean_part, "idiosyncratic": ref.idiosyncratic, "common": ref.common},
        iterations=0, differences=np.array([]), residual=_simpson_residual(model, concept, ref, times),
        status=STATUS_CONVERGED, message=f"solved (adaptive DOP853, rtol {ref.rtol:.0e}, {ref.nfev} evaluations)",
        info={"nfev": ref.nfev},
    )


def _grid_output(model, concept, times, reference, phi, eta, chi, it_info, residual):
    h = times[1] - times[0]
    extra = {k: v for k, v in it_info.items() if k not in ("iterations", "differences", "status", "message")}
    return MethodOutput(
        phi=phi, eta=eta, chi=chi, J_parts=_payoff(model, concept, times, phi, eta, chi, reference.common),
        iterations=int(it_info["iterations"]), differences=np.asarray(it_info["differences"]),
        residual=float(residual if residual is not None
                       else _discrete.fb_residual(on_grid(model, times), concept, h, phi, eta, chi)),
        status=int(it_info["status"]), message=str(it_info["message"]), info=extra,
    )


def _fixed_point(model, concept, times, reference, *, damping, tol, max_iterations):
    """Damped Picard iteration (:func:`beamswarm.meanfield._discrete.solve_fixed_point`) given ``phi``."""
    h = times[1] - times[0]
    phi = reference.phi(times)
    eta, chi, it_info = _discrete.solve_fixed_point(on_grid(model, times), concept, h, phi, damping=damping, tol=tol,
                                                    max_iterations=max_iterations)
    return _grid_output(model, concept, times, reference, phi, eta, chi, it_info, None)


def _newton(model, concept, times, reference, *, tol, max_iterations):
    """Newton on the whole discrete system (:func:`beamswarm.meanfield._discrete.solve_newton`)."""
    K = times.size - 1
    h = times[1] - times[0]
    c = on_grid(model, times)
    phi, eta, chi, it_info = _discrete.solve_newton(c, concept, h, K, tol=tol, max_iterations=max_iterations)
    residual = max(_discrete.fb_residual(c, concept, h, phi, eta, chi), _discrete.riccati_residual(c, h, phi))
    return _grid_output(model, concept, times, reference, phi, eta, chi, it_info, residual)


def _direct(model, concept, times, reference):
    """One sparse LU solve of the discrete FB system given ``phi``."""
    h = times[1] - times[0]
    phi = reference.phi(times)
    eta, chi, it_info = _discrete.solve_direct(on_grid(model, times), concept, h, phi)
    return _grid_output(model, concept, times, reference, phi, eta, chi, it_info, None)


def _method(name, function, iterative, summary, **options):
    return SolverMethod(name=name, function=function, options=MappingProxyType(options), iterative=iterative,
                        summary=summary)


#: The registry of mean field methods: name -> :class:`SolverMethod`.
SOLVERS = MappingProxyType({m.name: m for m in (
    _method("decoupling", _decoupling, False, "adaptive DOP853 on the decoupled Riccati equations (the reference)"),
    _method("fixed-point", _fixed_point, True, "damped Picard iteration on the Crank-Nicolson FB system",
            damping=0.5, tol=1e-11, max_iterations=5000),
    _method("newton", _newton, True, "Newton on the whole Crank-Nicolson system, Riccati included",
            tol=1e-12, max_iterations=50),
    _method("direct", _direct, False, "one sparse LU solve of the Crank-Nicolson FB system"),
)})
#: Names of the registered methods, in order.
METHODS = tuple(SOLVERS)


def solve(model, concept: str, *, method: str = "decoupling", steps: int | None = None,
          damping: float | None = None, tol: float | None = None, max_iterations: int | None = None,
          raise_on_failure: bool = False) -> MeanFieldSolution:
    """Solve the mean field game (``concept="mfg"``) or control (``"mfc"``) problem.

    Parameters
    ----------
    model : LQModel or TimeVaryingLQModel
        A time-varying model is read at each method's own times: inside the right-hand side
        (``decoupling``, integrated piecewise between breakpoints) or at the grid points
        (Crank-Nicolson methods); terminal weights at ``T``.
    concept : {"mfg", "mfc"}
    method : str
        A name in :data:`METHODS` (registry :data:`SOLVERS`).
    steps : int, optional
        Number of grid intervals K (default :data:`beamswarm.defaults.SOLVER_STEPS`).
    damping : float, optional
        Initial Picard damping (``fixed-point`` only; default 0.5).
    tol, max_iterations : optional
        Stopping rule of the iterative methods: ``d_j <= tol (1 + |iterate|)`` within
        ``max_iterations`` (defaults: fixed-point 1e-11 and 5000, newton 1e-12 and 50).
    raise_on_failure : bool
        Raise :class:`SolverError` when the method returns ``success=False`` (default
        False: the result carries ``success``, ``status`` and ``message``).

    Raises
    ------
    SolverError
        Bad arguments, an option the method does not take, a Riccati blow-up, a singular
        discrete system, a diverging iterate; with ``raise_on_failure``, no convergence.
    """
    if concept not in eq.CONCEPTS:
        raise SolverError(f"concept: expected one of {', '.join(eq.CONCEPTS)}, got {concept!r}")
    if method not in SOLVERS:
        raise SolverError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    entry = SOLVERS[method]
    given = {k: v for k, v in (("damping", damping), ("tol", tol), ("max_iterations", max_iterations)) if v is not None}
    unknown = sorted(set(given) - set(entry.options))
    if unknown:
        raise SolverError(f"method {method!r} takes no option {', '.join(unknown)} "
                          f"(its options: {', '.join(entry.options) or 'none'})")
    options = {**entry.options, **given}
    K = defaults.solver_steps(steps)
    if K < 2:
        raise SolverError(f"steps: expected an integer >= 2, got {steps!r}")
    # grid arrays of phi, eta, chi and the method's work arrays (Newton's banded Jacobian the largest)
    n = model.n
    budget.check(f"the {method} solve", {"steps": 8 * (K + 1) * (40 * n * n + 20 * n)}, {"steps": K})
    times = np.linspace(0.0, model.T, K + 1)
    out = entry.function(model, concept, times, decoupling_solution(model, concept), **options)
    J = sum(out.J_parts.values())
    if not np.isfinite(J):
        raise SolverError(f"{concept.upper()} {method}: the payoff is not finite")
    success = out.status == STATUS_CONVERGED
    if raise_on_failure and not success:
        raise SolverError(out.message)
    return MeanFieldSolution(
        concept=concept, method=method, times=times, phi=out.phi, eta=out.eta, chi=out.chi, J=float(J),
        J_parts=out.J_parts, iterations=out.iterations, differences=out.differences, residual=out.residual,
        status=out.status, success=success, message=out.message, state_names=tuple(model.state_names),
        info=dict(out.info),
    )
