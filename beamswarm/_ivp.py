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


def integrate(fun, t_span, y0, *, what: str, max_evaluations: int = MAX_EVALUATIONS, **options):
    """``scipy.integrate.solve_ivp(fun, t_span, y0, **options)``, guarded (see the module docstring)."""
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
