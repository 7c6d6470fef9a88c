"""One vocabulary for Monte Carlo beside exact theory: a :class:`Check` per quantity, a
:class:`JointTest` per family of checks.

Every comparison (:func:`beamswarm.compare`), link report (:func:`beamswarm.link.link_report`),
link study, sweep gap test (:func:`beamswarm.sweeps.joint_gap_test`), parameter study and
assertion (:mod:`beamswarm.testing`) builds its checks here and judges them here.

A check
-------
A Monte Carlo estimate is the mean of ``R`` independent per-replicate values ``V_r`` (for an
agent average, ``V_r = (1/N) sum_k f(x^k_r)``); its exact expectation is known. The check is a
two-sided test of ``E V = exact`` whose method is chosen by what is known of the law of ``V``:

``z, exact variance``
    ``Var V`` is known from the exact law (the empirical mean, ``|theta|^2``, the power factor
    and the outage indicator are functions of the Gaussian state): ``z = (mean - exact) /
    sqrt(Var V / R)`` against the standard normal;
``t, sample variance``
    otherwise the standard error of the replicates, against Student's t with ``R - 1`` degrees
    of freedom (exact for a Gaussian ``V``, at any ``R >= 2``);
``exact comparison``
    a deterministic estimator (zero variance) is compared with the exact value to the rounding
    of the two computations (a tolerance derived from their floating-point error).

Whether the normal (or t) law is good enough at this ``R`` is decided before the test, from the
skewness and excess kurtosis of the per-unit values (exact where the law is known, else the
replicates' own) and the effective number of independent units ``n_eff = R Var f / Var V``
(between ``R`` and ``R N``: agents of one replicate are correlated): the first Edgeworth term
of the tail must stay within :data:`beamswarm.stats.TAIL_TOLERANCE` of the check's level
(:func:`beamswarm.stats.normal_approximation_samples`). A check that fails it is
``"not-testable"``: neither a pass nor a rejection, and its note says which ``R`` it needs.

A family
--------
:class:`JointTest` combines the testable checks of a family with Holm's step-down correction at
family level ``alpha`` (it rejects every check Bonferroni rejects at the same level, and
controls the family-wise error under any dependence). Not-testable checks are listed, never
counted as passes or rejections; the verdict says how many there are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .defaults import DEFAULT_ALPHA
from .stats import normal_approximation_samples, stderr, two_sided_test

#: The multiple-testing correction of every family.
CORRECTION = "holm"
#: The three states of a check.
PASS, REJECT, NOT_TESTABLE = "pass", "reject", "not-testable"
STATUSES = (PASS, REJECT, NOT_TESTABLE)
#: The verdicts of a family.
CONSISTENT, INCONSISTENT, UNTESTED = "CONSISTENT", "INCONSISTENT", "NOT TESTABLE"
#: Unit roundoff of float64, ``2^-53``.
UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2.0


def check_level(value, name: str = "alpha") -> float:
    """``value`` as a level in ``(0, 1)``, else a ValueError naming ``name`` (one line)."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not (ok and math.isfinite(float(value)) and 0.0 < float(value) < 1.0):
        raise ValueError(f"{name}: expected a level in (0, 1), got {value!r}")
    return float(value)


@dataclass(frozen=True)
class UnitLaw:
    """Moments of the law of the per-unit values ``f`` a per-replicate estimator averages.

    Attributes
    ----------
    variance : float
        ``Var f`` of one unit (an agent, or a pair of agents) drawn uniformly from a replicate.
    skewness, excess_kurtosis : float
        Its standardized third and fourth cumulants.
    units : int
        How many units one replicate averages (``N`` agents, ``N(N-1)/2`` pairs, 1).
    source : str
        Where the moments come from (``"exact Gaussian law"``, ...), for the notes.
    """

    variance: float
    skewness: float
    excess_kurtosis: float
    units: int = 1
    source: str = "exact law"

    @classmethod
    def gaussian(cls, variance: float = 1.0, units: int = 1) -> "UnitLaw":
        """A Gaussian unit: no skewness, no excess kurtosis."""
        return cls(variance=float(variance), skewness=0.0, excess_kurtosis=0.0, units=units,
                   source="Gaussian (exact)")

    @classmethod
    def from_central_moments(cls, m2: float, m3: float, m4: float, *, units: int = 1,
                             source: str = "exact law") -> "UnitLaw":
        """From ``E(f - mu)^2, E(f - mu)^3, E(f - mu)^4``."""
        if not m2 > 0:
            return cls(variance=max(float(m2), 0.0), skewness=0.0, excess_kurtosis=0.0, units=units, source=source)
        lm2 = math.log(m2)     # in logarithms: a variance of 1e-269 has a finite (huge) skewness
        skew = 0.0 if m3 == 0 else math.copysign(math.exp(min(700.0, math.log(abs(m3)) - 1.5 * lm2)), m3)
        kurt = (math.exp(min(700.0, math.log(m4) - 2.0 * lm2)) if m4 > 0 else 0.0) - 3.0
        return cls(variance=float(m2), skewness=skew, excess_kurtosis=kurt, units=units, source=source)


@dataclass(frozen=True)
class Check:
    """One Monte Carlo quantity against its exact value.

    Attributes
    ----------
    quantity, component : str
        What is compared (``"cost"``, ``"mean_T"``, ``"outage_avg"``, ...) and which component
        (a state name, an agent, or ``""``).
    time : float
        The time the quantity is taken at (NaN for a time average or a whole-run quantity).
    estimate, stderr : float
        The Monte Carlo estimate (a replicate mean) and its standard error.
    exact : float
        Its exact expectation; ``exact_error`` bounds the error of its computation (a quadrature's),
        and is subtracted from ``|estimate - exact|`` before the test (conservative).
    statistic, p_value : float
        The test statistic (``z`` or ``t``; for ``"chi-square"`` methods the chi-square) and the
        two-sided p-value. NaN when not testable.
    method : str
        How the test was made (see the module docstring).
    status : str
        ``"pass"``, ``"reject"`` or ``"not-testable"``; in a :class:`JointTest` the pass/reject is
        Holm's verdict at the family level, alone it is ``p < level``.
    note : str
        Why a check is not testable and what ``R`` it needs (or how a deterministic one was
        compared).
    replicates, replicates_needed : int, int or None
        ``R``, and the ``R`` a not-testable check needs (None when more replicates do not help).
    exact_error : float
    level : float
        The level its validity and its own status refer to (``alpha / m`` in a family of ``m``).
    adjusted_p_value : float
        Holm's adjusted p-value in its family (NaN outside one, or when not testable).
    """

    quantity: str
    component: str
    time: float
    estimate: float
    stderr: float
    exact: float
    statistic: float
    p_value: float
    method: str
    status: str
    note: str = ""
    replicates: int = 0
    replicates_needed: int | None = None
    exact_error: float = 0.0
    level: float = DEFAULT_ALPHA
    adjusted_p_value: float = float("nan")

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status: expected one of {STATUSES}, got {self.status!r}")

    @property
    def label(self) -> str:
        """``quantity`` or ``quantity[component]``."""
        return self.quantity if not self.component else f"{self.quantity}[{self.component}]"

    @property
    def z(self) -> float:
        """The standardized statistic (``z`` or ``t``) of a z- or t-test; NaN otherwise."""
        return self.statistic if self.method.startswith(("z", "t", "exact comparison")) else float("nan")

    @property
    def testable(self) -> bool:
        return self.status != NOT_TESTABLE

    def to_dict(self) -> dict:
        """Plain values (what ``--json`` prints); NaN (a not-testable check's statistic, a whole-run
        quantity's time) is None."""
        out = {"quantity": self.quantity, "component": self.component, "time": self.time, "estimate": self.estimate,
               "stderr": self.stderr, "exact": self.exact, "exact_error": self.exact_error,
               "statistic": self.statistic, "p_value": self.p_value, "adjusted_p_value": self.adjusted_p_value,
               "method": self.method, "status": self.status, "note": self.note, "replicates": self.replicates,
               "replicates_needed": self.replicates_needed, "level": self.level}
        return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in out.items()}


def _sample_shape(v: np.ndarray) -> tuple:
    """Skewness and excess kurtosis of a sample, as they enter :func:`normal_approximation_samples`.

    The plain moment estimators ``g`` and ``k`` are noisy at small ``R``: for a Gaussian sample
    ``E g^2 = 6/R`` and ``E k = -6/(R+1)`` to leading order, so ``g^2`` is debiased by ``6/R``
    (floored at 0) and ``k`` by ``6/(R+1)``; otherwise a Gaussian estimator would look skewed
    by noise alone. Returns ``(sqrt(debiased g^2) with the sign of g, k + 6/(R+1))``.
    """
    R = v.size
    d = v - v.mean()
    m2 = float(np.mean(d * d))
    if not m2 > 0 or R < 3:
        return 0.0, 0.0
    g = float(np.mean(d ** 3) / m2 ** 1.5)
    k = float(np.mean(d ** 4) / m2 ** 2 - 3.0)
    return math.copysign(math.sqrt(max(0.0, g * g - 6.0 / R)), g), k + 6.0 / (R + 1)


def _not_testable(quantity, component, time, estimate, stderr, exact, *, method, note, R, needed=None,
                  exact_error=0.0, level=DEFAULT_ALPHA) -> Check:
    return Check(quantity=quantity, component=component, time=float(time), estimate=float(estimate),
                 stderr=float(stderr), exact=float(exact), statistic=float("nan"), p_value=float("nan"),
                 method=method, status=NOT_TESTABLE, note=note, replicates=int(R), replicates_needed=needed,
                 exact_error=float(exact_error), level=float(level))


def mean_check(quantity: str, *, exact, values=None, estimate=None, replicates=None, variance=None, law=None,
               component: str = "", time=float("nan"), level: float = DEFAULT_ALPHA, exact_error: float = 0.0,
               rounding=None) -> Check:
    """The check of a replicate mean against its exact expectation (module docstring).

    Parameters
    ----------
    quantity, component, time : see :class:`Check`
    exact : float
    values : array_like (R,), optional
        The per-replicate values ``V_r``; optional when ``estimate``, ``replicates`` and
        ``variance`` are given.
    estimate, replicates : float, int, optional
        Their mean and ``R`` (taken from ``values`` when given).
    variance : float, optional
        The exact ``Var V_r``; None: the sample variance of ``values`` (a t-test).
    law : UnitLaw, optional
        Exact moments of the units ``V`` averages; None: the moments of ``values`` themselves
        (one unit per replicate).
    level : float
        The level the check's validity and own status refer to (``alpha / m`` in a family).
    exact_error : float
        Error bound of ``exact``.
    rounding : float, optional
        For a deterministic estimator: the absolute rounding tolerance of ``|estimate - exact|``
        (then no test is made, the two are compared).
    """
    level = check_level(level, "level")
    v = None if values is None else np.asarray(values, dtype=float).reshape(-1)
    if v is not None:
        R, est = int(v.size), float(np.mean(v)) if v.size else float("nan")
    else:
        R, est = int(replicates), float(estimate)
    exact, exact_error = float(exact), float(exact_error)
    where = dict(quantity=quantity, component=component, time=time, exact=exact, exact_error=exact_error,
                 level=level, R=R)
    if rounding is not None:
        tol = float(rounding) + exact_error
        dev = est - exact
        ok = abs(dev) <= tol
        stat = dev / tol if tol > 0 else (0.0 if dev == 0 else math.copysign(math.inf, dev))
        return Check(quantity=quantity, component=component, time=float(time), estimate=est, stderr=0.0,
                     exact=exact, statistic=float(stat), p_value=1.0 if ok else 0.0,
                     method="exact comparison (deterministic)", status=PASS if ok else REJECT,
                     note=f"zero variance: |estimate - exact| = {abs(dev):.3g} against the rounding tolerance "
                          f"{tol:.3g} of the two computations", replicates=R, exact_error=exact_error, level=level)
    if variance is not None:
        variance = float(variance)
        if not (math.isfinite(variance) and variance > 0):
            return _not_testable(stderr=float("nan"), estimate=est, method="z, exact variance",
                                 note=f"exact variance {variance!r} is not positive and no rounding tolerance was "
                                      f"given", **where)
        se, dof, studentized, var_v = math.sqrt(variance / R), None, False, variance
        method = "z, exact variance"
    else:
        if v is None or R < 2:
            return _not_testable(stderr=float("nan"), estimate=est, method="t, sample variance",
                                 note=f"not testable at R = {R}: a sample standard error needs R >= 2", needed=2,
                                 **where)
        var_v = float(np.var(v, ddof=1))
        se, dof, studentized = stderr(v), R - 1, True
        method = f"t, {R - 1} dof, sample variance"
        if not var_v > 0:
            return _not_testable(stderr=0.0, estimate=est, method=method,
                                 note=f"not testable at R = {R}: every replicate gave the same value (sample "
                                      f"variance 0) although the estimator is not deterministic", **where)
    if law is not None and not law.variance > 0:
        return _not_testable(stderr=se, estimate=est, method=method,
                             note=f"not testable at R = {R}: the law of one unit ({law.source}) has no variance "
                                  f"that its computation resolves (an event far rarer than 1 in 10^12), while the "
                                  f"estimator's is {var_v:.3g}", **where)
    if law is not None:
        g, k, source = law.skewness, law.excess_kurtosis, law.source
        ratio = law.variance / var_v if var_v > 0 and law.variance > 0 else 1.0
        n_eff = R * min(max(ratio, 1.0), float(law.units))
    elif v is not None:
        (g, k), source, n_eff = _sample_shape(v), "sample of the replicates", float(R)
    else:
        raise ValueError(f"{quantity}: give the replicate values or the law of the units")
    n_min = normal_approximation_samples(g, k, level=level, studentized=studentized)
    if not n_eff >= n_min:
        needed = None if not math.isfinite(n_min) else max(R + 1, int(math.ceil(R * n_min / n_eff)))
        need = "no R suffices" if needed is None else (f"needs R >= {needed}" if needed < 10 ** 7
                                                        else f"needs R >= {float(needed):.3g}")
        note = (f"not testable at R = {R}; {need} (skewness {g:.3g}, excess kurtosis {k:.3g} of the units, "
                f"{source}; {n_eff:.4g} effective units against {n_min:.4g} for the normal approximation at "
                f"level {level:.3g})")
        return _not_testable(stderr=se, estimate=est, method=method, note=note, needed=needed, **where)
    dev = est - exact
    shrunk = est if exact_error == 0 else exact + math.copysign(max(0.0, abs(dev) - exact_error), dev)
    z, p = two_sided_test(shrunk, se, exact, dof=dof)
    return Check(quantity=quantity, component=component, time=float(time), estimate=est, stderr=se, exact=exact,
                 statistic=z, p_value=p, method=method, status=REJECT if p < level else PASS, replicates=R,
                 exact_error=exact_error, level=level)


def statistic_check(quantity: str, *, statistic: float, p_value: float, method: str, estimate=float("nan"),
                    exact=float("nan"), stderr=float("nan"), component: str = "", time=float("nan"),
                    replicates: int = 0, level: float = DEFAULT_ALPHA, note: str = "") -> Check:
    """A check whose statistic and p-value were computed elsewhere (an exact chi-square test, ...)."""
    level = check_level(level, "level")
    status = REJECT if p_value < level else PASS
    if not math.isfinite(p_value):
        status = NOT_TESTABLE
    return Check(quantity=quantity, component=component, time=float(time), estimate=float(estimate),
                 stderr=float(stderr), exact=float(exact), statistic=float(statistic), p_value=float(p_value),
                 method=method, status=status, note=note, replicates=int(replicates), level=level)


def rounding_tolerance(scale: float, *, operations: int, growth: float = 1.0) -> float:
    """The forward error bound ``gamma_n growth scale`` of a computation of ``n`` dependent
    floating-point operations whose errors are amplified at most ``growth`` times,
    ``gamma_n = n u / (1 - n u)`` (Higham, *Accuracy and Stability of Numerical Algorithms*, 3.1)."""
    nu = operations * UNIT_ROUNDOFF
    if not nu < 1:
        return math.inf
    return float(nu / (1.0 - nu) * growth * abs(scale))


def _count(n: int) -> str:
    return f"{n}" if n < 10 ** 7 else f"{float(n):.3g}"


# --------------------------------------------------------------------------- families
def holm_adjusted(p_values) -> np.ndarray:
    """Holm's step-down adjusted p-values (NaN entries stay NaN and do not count in ``m``).

    With the ``m`` finite p-values sorted, ``p_(1) <= ... <= p_(m)``,

    .. math::  \\tilde p_{(i)} = \\max_{j \\le i} \\min\\{1, (m - j + 1)\\, p_{(j)}\\},

    and hypothesis ``i`` is rejected at family level ``alpha`` when ``\\tilde p_i < alpha``.
    The smallest adjusted p-value, ``min(1, m p_(1))``, is the family p-value of the global null.
    """
    p = np.asarray(p_values, dtype=float).ravel()
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(scaled)
    return out


def holm(p_values, alpha: float) -> np.ndarray:
    """Holm's step-down test at family level ``alpha``: which hypotheses are rejected.

    Sort the ``m`` finite p-values; reject ``H_(1), ..., H_(k-1)`` where ``k`` is the first
    rank with ``p_(k) >= alpha / (m - k + 1)``. The probability of any false rejection is at
    most ``alpha`` under any dependence between the p-values (as for Bonferroni, which it
    rejects a superset of; its "any rejection" verdict is Bonferroni's). NaN p-values are
    never rejected. Returns a boolean array in the input's order.
    """
    check_level(alpha, "alpha")
    return holm_adjusted(p_values) < alpha


def family_level(alpha: float, m: int) -> float:
    """The level each of ``m`` checks is judged valid at in a family of level ``alpha``: ``alpha / m``
    (Holm's first, strictest, threshold)."""
    return check_level(alpha, "alpha") / max(1, int(m))


@dataclass(frozen=True)
class JointTest:
    """A family of checks judged together (:meth:`of`): Holm at family level ``alpha``.

    Attributes
    ----------
    checks : tuple of Check
        Every check of the family; the testable ones carry Holm's status and adjusted p-value.
    alpha : float
    correction : str
        ``"holm"``.
    verdict : str
        ``"CONSISTENT"`` (no testable check rejected), ``"INCONSISTENT"`` (some rejected) or
        ``"NOT TESTABLE"`` (no check could be tested).
    """

    checks: tuple = field(repr=False)
    alpha: float = DEFAULT_ALPHA
    correction: str = CORRECTION
    verdict: str = CONSISTENT

    @classmethod
    def of(cls, checks, alpha: float = DEFAULT_ALPHA) -> "JointTest":
        """Judge ``checks`` jointly: Holm over the testable ones at family level ``alpha``."""
        alpha = check_level(alpha, "alpha")
        checks = tuple(checks)
        for c in checks:
            if not isinstance(c, Check):
                raise TypeError(f"checks: expected Check objects, got {type(c).__name__}")
        idx = [i for i, c in enumerate(checks) if c.testable]
        adj = holm_adjusted([checks[i].p_value for i in idx])
        out = list(checks)
        for i, a in zip(idx, adj):
            out[i] = replace(checks[i], status=REJECT if a < alpha else PASS, adjusted_p_value=float(a))
        if not idx:
            verdict = UNTESTED
        else:
            verdict = INCONSISTENT if any(out[i].status == REJECT for i in idx) else CONSISTENT
        return cls(checks=tuple(out), alpha=alpha, correction=CORRECTION, verdict=verdict)

    # ------------------------------------------------------------------ counts
    @property
    def consistent(self) -> bool:
        """No testable check is rejected (not-testable checks do not count either way)."""
        return self.verdict != INCONSISTENT

    @property
    def tested(self) -> tuple:
        return tuple(c for c in self.checks if c.testable)

    @property
    def not_testable(self) -> tuple:
        return tuple(c for c in self.checks if not c.testable)

    @property
    def rejected(self) -> tuple:
        return tuple(c for c in self.checks if c.status == REJECT)

    @property
    def family_p_value(self) -> float:
        """``min(1, m min p)`` over the tested checks (NaN when none was tested)."""
        p = [c.adjusted_p_value for c in self.tested]
        return float(np.nanmin(p)) if p and np.any(np.isfinite(p)) else float("nan")

    def check(self, quantity: str, component: str = "", time=None) -> Check:
        """The check of ``quantity[component]`` (at ``time`` when several times are checked)."""
        for c in self.checks:
            same_time = time is None or c.time == time or (math.isnan(c.time) and math.isnan(float(time)))
            if (c.quantity, c.component) == (quantity, component) and same_time:
                return c
        raise KeyError(f"no check of {quantity}[{component}]")

    # ------------------------------------------------------------------ output
    @property
    def verdict_line(self) -> str:
        """``CONSISTENT``, ``CONSISTENT, 2 not testable``, ``INCONSISTENT, 1 not testable``, ..."""
        k = len(self.not_testable)
        return self.verdict + (f", {k} not testable" if k and self.verdict != UNTESTED else "")

    def summary(self, what: str = "Monte Carlo vs exact") -> str:
        """One line: what was judged, the verdict, the family, the smallest adjusted p-value, what was
        rejected and what was not testable (with the ``R`` it needs)."""
        tested = self.tested
        line = (f"{what}: {self.verdict_line} at family level {self.alpha:g} (Holm over "
                f"{len(tested)} tested check{'s' if len(tested) != 1 else ''}")
        if tested:
            worst = min(tested, key=lambda c: c.adjusted_p_value if math.isfinite(c.adjusted_p_value) else 2.0)
            line += f"; smallest adjusted p = {worst.adjusted_p_value:.3g} for {worst.label}"
        line += ")"
        if self.rejected:
            line += "; rejected: " + ", ".join(c.label for c in self.rejected)
        if self.not_testable:
            line += "; not testable: " + ", ".join(
                c.label + (f" (needs R >= {_count(c.replicates_needed)})" if c.replicates_needed else "")
                for c in self.not_testable)
        return line

    def table(self) -> list:
        """Readable lines, one per check: estimate, standard error, exact, statistic, p, status."""
        if not self.checks:
            return []
        width = max(12, max(len(c.label) for c in self.checks))
        timed = any(math.isfinite(c.time) for c in self.checks)
        head = f"{'check':<{width}}" + (f"{'t':>8}" if timed else "")
        lines = [head + f"{'estimate':>16}{'s.e.':>11}{'exact':>16}{'stat':>9}{'p':>10}{'Holm p':>10}  status"]
        for c in self.checks:
            t = (f"{c.time:8.4g}" if math.isfinite(c.time) else f"{'avg' if c.quantity.endswith('_avg') else '':>8}"
                 ) if timed else ""
            stat = f"{c.statistic:9.3f}" if math.isfinite(c.statistic) else f"{'-':>9}"
            p = f"{c.p_value:10.3g}" if math.isfinite(c.p_value) else f"{'-':>10}"
            a = f"{c.adjusted_p_value:10.3g}" if math.isfinite(c.adjusted_p_value) else f"{'-':>10}"
            lines.append(f"{c.label:<{width}}{t}{c.estimate:16.8g}{c.stderr:11.3g}{c.exact:16.8g}{stat}{p}{a}  "
                         f"{c.status}")
            if c.status == NOT_TESTABLE or c.method.startswith("exact comparison"):
                lines.append(f"{'':<{width}}  ({c.note})")
        return lines

    def to_dict(self) -> dict:
        """Plain values: the family's settings, verdict and every check."""
        return {"alpha": self.alpha, "correction": self.correction, "verdict": self.verdict,
                "consistent": self.consistent, "tested": len(self.tested), "not_testable": len(self.not_testable),
                "rejected": len(self.rejected), "family_p_value": self.family_p_value,
                "checks": [c.to_dict() for c in self.checks]}


#: (``DEFAULT_ALPHA``, the family-wise level of every joint test unless given, lives in
#: :mod:`beamswarm.defaults` so that the command line can show it without loading numpy.)

class JointVerdict:
    """The verdict of a result that carries its joint test as ``self.joint`` (a
    :class:`JointTest`): a comparison, a link report. Adds no fields."""

    __slots__ = ()

    @property
    def checks(self) -> tuple:
        """The checks, with their status in the joint test (:class:`Check`)."""
        return self.joint.checks

    @property
    def alpha(self) -> float:
        """Family-wise level of the joint test."""
        return self.joint.alpha

    @property
    def consistent(self) -> bool:
        """No testable check is rejected by Holm at family level ``alpha`` (not-testable checks count
        neither way; :attr:`verdict` says how many there are)."""
        return self.joint.consistent

    @property
    def verdict(self) -> str:
        """``"CONSISTENT"``, ``"INCONSISTENT"`` or ``"NOT TESTABLE"``."""
        return self.joint.verdict

    def check(self, quantity: str, component: str = "", time=None) -> Check:
        """The check of ``quantity[component]`` (:meth:`JointTest.check`)."""
        return self.joint.check(quantity, component, time)


__all__ = ["Check", "JointTest", "JointVerdict", "UnitLaw", "mean_check", "statistic_check", "rounding_tolerance",
           "holm", "holm_adjusted", "family_level", "check_level", "DEFAULT_ALPHA", "CORRECTION", "PASS", "REJECT",
           "NOT_TESTABLE", "STATUSES", "CONSISTENT", "INCONSISTENT", "UNTESTED", "UNIT_ROUNDOFF"]
