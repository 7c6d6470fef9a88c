"""Several policies on one scenario, on the same random numbers: Monte Carlo beside exact values.

For each policy: the expected cost per agent and the link quantities (:data:`LINK_QUANTITIES`)
by Monte Carlo, by the exact expectation of the same Euler estimator (no dt bias) and in
continuous time; optionally the exact exploitability. All runs use the same seed, so with a
shared line of sight they see the same LoS noise and pairs of policies are compared pathwise
(:class:`Estimate` differences, where the common noise cancels). Every row, levels and
differences, is a :class:`beamswarm.checks.Check` of one joint test (:meth:`LinkStudy.joint_test`,
Holm); the exact values come from :func:`beamswarm.exact.exact_reference`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..checks import DEFAULT_ALPHA, JointTest, family_level, mean_check
from ..errors import SimulationError
from ..exact import check_exploitability, exact_reference, run_rounding
from ..exact import exploitability as exact_exploitability
from ..policy import POLICIES
from ..seeding import resolve_seed
from ._estimate import Estimate, PathEstimate, mean_estimate
from ._metrics import outage_threshold, time_average
from ._moments import replicate_law
from ._montecarlo import (LINK_QUANTITIES, exact_link_paths, exact_link_values, monte_carlo_link_paths,
                          monte_carlo_link_values)

if TYPE_CHECKING:
    import pandas as pd

#: The quantities of a study: the cost, then the link quantities.
STUDY_QUANTITIES = ("cost",) + LINK_QUANTITIES
#: (deterministic-offset policy, measured-mean policy) pairs compared pathwise.
POLICY_PAIRS = (("mfg", "mfg-feedback"), ("mfc", "mfc-feedback"))
#: For each quantity, +1 if a larger value is worse (cost, error, outage), -1 if better (power).
WORSE_IF_LARGER = {"cost": 1, "rms_T": 1, "rms_avg": 1, "power_T": -1, "power_avg": -1, "outage_T": 1}


@dataclass(frozen=True)
class PairVerdict:
    """Policy ``a`` against ``b`` on one quantity: the exact difference and what Monte Carlo says.

    Attributes
    ----------
    quantity : str
    exact : float
        ``exact_a - exact_b`` (Euler, ``K``).
    mc : Estimate
        The pathwise Monte Carlo difference.
    worse : bool or None
        Whether ``a`` is worse than ``b`` (:data:`WORSE_IF_LARGER`); None when the exact
        difference is zero.
    resolved : bool
        Whether Monte Carlo resolves the sign: ``|mc| > 2 s.e.`` with the sign of ``exact``.
    """

    quantity: str
    exact: float
    mc: Estimate
    worse: bool | None
    resolved: bool


@dataclass(frozen=True)
class LinkStudy:
    """Monte Carlo and exact values of several policies on one model (:func:`link_study`).

    Attributes
    ----------
    model : LQModel
    policies : tuple of str
    n_agents, replicates, steps, seed : int
        ``N``, ``R``, Euler steps ``K`` and the seed of every policy's run.
    tau, threshold : float
        Outage threshold on the power factor and ``c = -div^2 ln(tau)/2`` on ``|theta_T|^2``.
    runs : dict of SimulationResult
    exact, exact_continuous : dict of ExactCost
        Exact moments at the Euler grid of ``K`` steps, and in continuous time on that grid.
    mc : dict of dict of Estimate
        ``mc[policy][quantity]`` for :data:`STUDY_QUANTITIES`.
    exact_values, continuous_values : dict of dict of float
        The exact (Euler, ``K``) and continuous-time values of the same quantities.
    eps_N, eps_inf : dict of float
        Exact exploitability at ``N`` and at ``N = inf`` (empty without exploitability).
    outage_abserr : float
        Largest error bound of the exact outage probabilities.
    common_numbers : bool
        Whether the shared states at ``T`` are bitwise identical in every run.
    wall_time : float
        Seconds the study took.
    """

    model: object = field(repr=False)
    policies: tuple
    n_agents: int
    replicates: int
    steps: int
    seed: int
    tau: float
    threshold: float
    runs: dict = field(repr=False)
    exact: dict = field(repr=False)
    exact_continuous: dict = field(repr=False)
    mc: dict = field(repr=False)
    exact_values: dict = field(repr=False)
    continuous_values: dict = field(repr=False)
    eps_N: dict = field(repr=False)
    eps_inf: dict = field(repr=False)
    outage_abserr: float
    common_numbers: bool
    wall_time: float

    def pairs(self) -> list:
        """The :data:`POLICY_PAIRS` whose two policies are both in the study."""
        return [(a, b) for a, b in POLICY_PAIRS if a in self.policies and b in self.policies]

    def _levels(self, policy, level):
        """Per-replicate values and exact laws of the checked level rows of ``policy``:
        ``{quantity: (mean_check keywords, estimate, exact)}`` (rms rows are tested on the mean square)."""
        run, ex, R = self.runs[policy], self.exact[policy], self.replicates
        t = run.save_times
        msq_T, msq_avg = run.theta_sq_paths[:, -1], time_average(t, run.theta_sq_paths)
        laws = {m: [replicate_law(self.model, ex, m, index=i, tau=self.tau) for i in range(t.size)]
                for m in ("theta_sq", "power")}
        out_law = replicate_law(self.model, ex, "outage", index=-1, tau=self.tau)
        from ._report import _average_law, _trapezoid_weights

        w = _trapezoid_weights(t)

        def exact_row(metric, values, exact):
            law = laws[metric][-1]
            return dict(values=values, exact=exact, variance=None if law.deterministic else law.variance,
                        law=law.unit)

        return {
            "cost": dict(values=run.cost, exact=self.exact_values[policy]["cost"]),
            "rms_T": exact_row("theta_sq", msq_T, float(ex.theta_msq[-1])),
            "rms_avg": dict(values=msq_avg, exact=float(time_average(ex.times, ex.theta_msq)),
                            law=_average_law(laws["theta_sq"], run.theta_sq_paths, w, msq_avg)),
            "power_T": exact_row("power", run.power_paths[:, -1], self.exact_values[policy]["power_T"]),
            "power_avg": dict(values=time_average(t, run.power_paths), exact=self.exact_values[policy]["power_avg"],
                              law=_average_law(laws["power"], run.power_paths, w, time_average(t, run.power_paths))),
            "outage_T": dict(values=_outage_values(self.model, run, self.tau),
                             exact=self.exact_values[policy]["outage_T"],
                             exact_error=self.outage_abserr, variance=out_law.variance, law=out_law.unit),
        }

    def checks(self, alpha: float = DEFAULT_ALPHA) -> list:
        """One :class:`~beamswarm.checks.Check` per row of :meth:`table` (policy or pair, quantity):
        levels with the exact variance where the law gives it, pathwise differences with the sample
        variance; ``component`` names the policy or the pair. The rms rows test the mean square
        (the same hypothesis) and report the root."""
        level = family_level(alpha, (len(self.policies) + len(self.pairs())) * len(STUDY_QUANTITIES))
        rounding = run_rounding(self.model, list(self.policies), steps=self.steps)
        out, rows = [], {}
        for pol in self.policies:
            rows[pol] = self._levels(pol, level)
            for q in STUDY_QUANTITIES:
                out.append(self._row(q, pol, rows[pol][q], self.mc[pol][q], self.exact_values[pol][q], level,
                                     rounding))
        for a, b in self.pairs():
            for q in STUDY_QUANTITIES:
                ka, kb = rows[a][q], rows[b][q]
                kw = dict(values=ka["values"] - kb["values"], exact=ka["exact"] - kb["exact"],
                          exact_error=ka.get("exact_error", 0.0) + kb.get("exact_error", 0.0))
                out.append(self._row(q, f"{a} - {b}", kw, self.mc[a][q] - self.mc[b][q],
                                     self.exact_values[a][q] - self.exact_values[b][q], level, rounding))
        return out

    def _row(self, quantity, label, kw, estimate, exact, level, rounding):
        tol = None
        if rounding is not None:
            tol = rounding(max(abs(kw["exact"]), abs(float(np.mean(kw["values"])))))
        c = mean_check(quantity, component=label, level=level, rounding=tol, **kw)
        if quantity.startswith("rms"):   # the test of the mean square, reported as the root
            from dataclasses import replace

            c = replace(c, estimate=estimate.value, stderr=estimate.stderr, exact=float(exact),
                        method=c.method + " (of the mean square)")
        return c

    def joint_test(self, alpha: float = DEFAULT_ALPHA) -> JointTest:
        """Every row of :meth:`table` judged together: Holm at family level ``alpha``."""
        return JointTest.of(self.checks(alpha), alpha)

    def pair_verdicts(self, a, b) -> list:
        """A :class:`PairVerdict` of ``a - b`` for each of :data:`STUDY_QUANTITIES`."""
        out = []
        for q in STUDY_QUANTITIES:
            e, ex = self.mc[a][q] - self.mc[b][q], self.exact_values[a][q] - self.exact_values[b][q]
            resolved = bool(e.stderr > 0 and abs(e.value) > 2.0 * e.stderr and np.sign(e.value) == np.sign(ex))
            out.append(PairVerdict(q, ex, e, None if ex == 0.0 else bool(WORSE_IF_LARGER[q] * ex > 0), resolved))
        return out

    def paths(self, kind) -> tuple[np.ndarray, dict, dict]:
        """Over time: ``(times, levels, differences)`` of ``kind`` (``"power"`` or ``"rms"``).

        ``levels[policy] = (mean, stderr, exact)`` and ``differences[(a, b)]`` the same for
        the pathwise difference ``a - b`` of each pair, as 1-D arrays on the save grid.
        """
        mc = {p: monte_carlo_link_paths(self.runs[p])[kind] for p in self.policies}
        ex = {p: exact_link_paths(self.exact[p])[kind] for p in self.policies}

        def triple(e: PathEstimate, exact):
            return e.value, e.stderr, exact

        levels = {p: triple(mc[p], ex[p]) for p in self.policies}
        differences = {(a, b): triple(mc[a] - mc[b], ex[a] - ex[b]) for a, b in self.pairs()}
        return self.runs[self.policies[0]].save_times, levels, differences

    def table(self, alpha: float = DEFAULT_ALPHA) -> pd.DataFrame:
        """One row per (policy or pair ``"a - b"``, quantity): ``mc``, ``mc_stderr``, ``exact``
        (Euler, ``K``), ``statistic``, ``p_value``, ``status`` (pass, reject or not-testable in the
        joint test at ``alpha``), ``note``, ``exact_continuous``, then the study's ``n_agents``,
        ``replicates``, ``steps``, ``seed`` and ``tau``. The exploitability rows carry their exact
        continuous-time value only."""
        import pandas as pd

        joint = self.joint_test(alpha)
        by_row = {(c.component, c.quantity): c for c in joint.checks}
        rows = []
        labels = [(p, p, p) for p in self.policies] + [(f"{a} - {b}", a, b) for a, b in self.pairs()]
        for label, a, b in labels:
            for q in STUDY_QUANTITIES:
                c = by_row[(label, q)]
                cont = self.continuous_values[a][q] - (0.0 if a == b else self.continuous_values[b][q])
                rows.append({"policy": label, "quantity": q, "mc": c.estimate, "mc_stderr": c.stderr,
                             "exact": c.exact, "statistic": c.statistic, "p_value": c.p_value, "status": c.status,
                             "note": c.note, "exact_continuous": cont})
            if a == b and a in self.eps_N:
                for q, v in (("exploitability_N", self.eps_N[a]), ("exploitability_inf", self.eps_inf[a])):
                    rows.append({"policy": a, "quantity": q, "mc": np.nan, "mc_stderr": np.nan, "exact": np.nan,
                                 "statistic": np.nan, "p_value": np.nan, "status": "", "note": "exact, no Monte Carlo",
                                 "exact_continuous": v})
        df = pd.DataFrame(rows)
        for name in ("n_agents", "replicates", "steps", "seed", "tau"):
            df[name] = getattr(self, name)
        df.attrs["verdict"] = joint.verdict_line
        return df


def _outage_values(model, run, tau):
    from ._montecarlo import outage_fraction

    return outage_fraction(model, run.final_states, tau=tau)


def link_study(model, policies=POLICIES, *, n_agents, replicates, steps, rng, tau, threads=None,
               exploitability="continuous") -> LinkStudy:
    """Monte Carlo and exact values of every policy on one model, all runs with the same seed.

    Parameters
    ----------
    model : LQModel
    policies : sequence of str
        Some of :data:`beamswarm.POLICIES`.
    n_agents, replicates, steps : int
        ``N``, ``R`` and the Euler steps ``K`` (every step is saved).
    rng : int or numpy.random.SeedSequence
        The seed of every run (common random numbers; :func:`beamswarm.seeding.resolve_seed`, a
        Generator is refused: every run needs the same seed). Kept as ``seed``.
    tau : float
        Outage threshold on the power factor, ``0 < tau < 1``.
    threads : int
        Engine threads (the results do not depend on it).
    exploitability : str
        ``"continuous"`` (default): also the exact ``eps_N`` and ``eps_inf`` of every policy in
        continuous time; ``"none"``: not (the values of :func:`beamswarm.exact.exact_reference`'s
        ``exploitability``; ``"both"``, at ``dt`` too, is not offered here).

    Raises
    ------
    ValueError
        For a threshold outside ``(0, 1)`` or an unknown policy.
    """
    if not 0.0 < tau < 1.0:
        raise ValueError(f"threshold: expected 0 < tau < 1, got {tau!r}")
    unknown = [p for p in policies if p not in POLICIES]
    if unknown:
        raise ValueError(f"policies: unknown {unknown}; expected some of {', '.join(POLICIES)}")
    from ..engine import simulate

    if check_exploitability(exploitability) == "both":
        raise ValueError("exploitability: expected 'continuous' or 'none' (a link study gives eps_N and eps_inf in "
                         "continuous time), got 'both'")
    seed = resolve_seed(rng, keyed=True, error=ValueError)
    t0 = time.perf_counter()
    runs, exact, exact_c, mc, exv, exc, eN, einf = {}, {}, {}, {}, {}, {}, {}, {}
    abserr = 0.0
    for pol in policies:
        runs[pol] = simulate(model, pol, n_agents=n_agents, replicates=replicates, steps=steps, rng=seed,
                             threads=threads, save_every=1, return_final_states=True)
        ref = exact_reference(model, pol, n_agents=n_agents, steps=steps, exploitability="none",
                              continuous_times="euler")
        exact[pol], exact_c[pol] = ref.discrete, ref.continuous
        if not np.allclose(runs[pol].save_times, exact[pol].times, rtol=0, atol=1e-12 * model.T):
            raise SimulationError("save grid and Euler grid differ")
        mc[pol] = {"cost": mean_estimate(runs[pol].cost), **monte_carlo_link_values(model, runs[pol], tau=tau)}
        for ex, values in ((exact[pol], exv), (exact_c[pol], exc)):
            link_values, outage = exact_link_values(model, ex, tau=tau)
            values[pol] = {"cost": ex.J_population, **link_values}
            abserr = max(abserr, outage.abserr)
        if exploitability == "continuous":
            eN[pol] = exact_exploitability(model, pol, n_agents=n_agents)
            einf[pol] = exact_exploitability(model, pol, n_agents=math.inf)
    shared = np.flatnonzero(np.array(model.shared, dtype=bool))
    finals = [runs[p].final_states[..., shared] for p in policies]
    common = bool(shared.size) and all(np.array_equal(finals[0], f) for f in finals[1:])
    return LinkStudy(model=model, policies=tuple(policies), n_agents=n_agents, replicates=replicates, steps=steps,
                     seed=seed, tau=tau, threshold=outage_threshold(model.divergence, tau), runs=runs, exact=exact,
                     exact_continuous=exact_c, mc=mc, exact_values=exv, continuous_values=exc, eps_N=eN,
                     eps_inf=einf, outage_abserr=abserr, common_numbers=common, wall_time=time.perf_counter() - t0)


__all__ = ["STUDY_QUANTITIES", "POLICY_PAIRS", "WORSE_IF_LARGER", "PairVerdict", "LinkStudy", "link_study"]
