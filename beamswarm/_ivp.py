"""``solve_ivp`` with a bounded cost: every integration in beamswarm ends, in finite time, with a
solution or one clear error.

scipy's adaptive integrators can loop for a very long time when the right-hand side
overflows (NaN step-size estimates) or when the tolerance asks for more steps than double
precision allows. :func:`integrate` stops both at once: a right-hand side that returns a
non-finite value, or more than ``max_evaluations`` evaluations, ends the integration with a
:class:`~beamswarm.errors.SolverError` naming what was being solved and where. The guard does
not touch the values, so a run that finishes gives the same numbers as plain ``solve_ivp``.
"""

from __future__ import annotations

import numpy as np

from .errors import SolverError

#: Right-hand side evaluations after which an integration is abandoned (a DOP853 step costs
#: 12; the tightest solves of the test suite use a few thousand).
MAX_EVALUATIONS = 2_000_000


class _Stop(Exception):
    def __init__(self, t, why):
        super().__init__(why)
        self.t = t
        self.why = why


def integrate(fun, t_span, y0, *, what: str, max_evaluations: int = MAX_EVALUATIONS, breakpoints=(), **options):
    """``scipy.integrate.solve_ivp(fun, t_span, y0, **options)``, guarded (see the module docstring).

    ``breakpoints``: times inside ``t_span`` where ``fun`` may have a kink or a jump (the
    breakpoints of time-varying coefficients). The integration restarts at each, so that no
    step straddles one, and the pieces are joined into one result (``t``, ``y``, ``sol``,
    ``nfev``, ``status``, ``success``, ``message``); each piece reads ``fun`` inside itself
    (:func:`_inside`). Without breakpoints (constant coefficients) it is plain ``solve_ivp``.
    """
    breakpoints = np.asarray(breakpoints, dtype=float).reshape(-1)
    t0, t1 = float(t_span[0]), float(t_span[1])
    lo, hi = min(t0, t1), max(t0, t1)
    inner = sorted({float(b) for b in breakpoints if lo < b < hi}, reverse=t1 < t0)
    if breakpoints.size == 0:
        return _integrate_one(fun, t_span, y0, what=what, max_evaluations=max_evaluations, **options)
    edges = [t0] + inner + [t1]
    pieces = []
    y = np.asarray(y0, dtype=float)
    for a, b in zip(edges[:-1], edges[1:]):
        sol = _integrate_one(_inside(fun, a, b), (a, b), y, what=what, max_evaluations=max_evaluations, **options)
        pieces.append(sol)
        if sol.status != 0 or not sol.success:
            break
        y = sol.y[:, -1]
    return _join(pieces)


def _inside(fun, a, b):
    """``fun`` with its time held inside the piece ``[lo, hi)``: at the upper end it is read one
    rounding unit below, so that a right-continuous step (``"previous"`` interpolation) gives
    the piece its own value at both ends (the shift is below any tolerance)."""
    lo, hi = min(a, b), max(a, b)
    top = float(np.nextafter(hi, lo))

    def inner(t, y):
        return fun(min(max(t, lo), top), y)

    return inner


def _join(pieces):
    from types import SimpleNamespace

    from scipy.integrate import OdeSolution

    last = pieces[-1]
    t = np.concatenate([pieces[0].t] + [p.t[1:] for p in pieces[1:]])
    y = np.concatenate([pieces[0].y] + [p.y[:, 1:] for p in pieces[1:]], axis=1)
    dense = None
    if all(p.sol is not None for p in pieces):
        ts = np.concatenate([pieces[0].sol.ts] + [p.sol.ts[1:] for p in pieces[1:]])
        dense = OdeSolution(ts, [f for p in pieces for f in p.sol.interpolants])
    return SimpleNamespace(t=t, y=y, sol=dense, nfev=sum(p.nfev for p in pieces), status=last.status,
                           success=last.success, message=last.message)


def _integrate_one(fun, t_span, y0, *, what: str, max_evaluations: int, **options):
    from scipy.integrate import solve_ivp

    count = [0]

    def guarded(t, y):
        count[0] += 1
        if count[0] > max_evaluations:
            raise _Stop(t, f"more than {max_evaluations} right-hand side evaluations")
        out = fun(t, y)
        if not np.all(np.isfinite(out)):
            raise _Stop(t, "the right-hand side is not finite (overflow)")
        return out

    with np.errstate(over="ignore", invalid="ignore"):
        try:
            return solve_ivp(guarded, t_span, y0, **options)
        except _Stop as stop:
            raise SolverError(f"{what} failed near t={stop.t:.6g}: {stop.why}; the problem's scale is out of "
                              f"double precision's range, or it has no solution on the horizon") from None
