"""Several policies on one scenario, on the same random numbers: Monte Carlo beside exact values.

For each policy: the expected cost per agent and the link quantities (:data:`LINK_QUANTITIES`)
by Monte Carlo, by the exact expectation of the same Euler estimator (no dt bias) and in
continuous time; optionally the exact exploitability. All runs use the same seed, so with a
shared line of sight they see the same LoS noise and pairs of policies are compared pathwise
(:class:`Estimate` differences, where the common noise cancels).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import special

from ..errors import SimulationError
from ..exact import exact_cost
from ..exact import exploitability as exact_exploitability
from ..policy import POLICIES
from ._estimate import Estimate, PathEstimate, mean_estimate, z_score
from ._metrics import outage_threshold
from ._montecarlo import (LINK_QUANTITIES, exact_link_paths, exact_link_values, monte_carlo_link_paths,
                          monte_carlo_link_values)

if TYPE_CHECKING:
    import pandas as pd

#: The quantities of a study: the cost, then the link quantities.
STUDY_QUANTITIES = ("cost",) + LINK_QUANTITIES
#: (deterministic-offset policy, measured-mean policy) pairs compared pathwise.
POLICY_PAIRS = (("mfg", "mfg-feedback"), ("mfc", "mfc-feedback"))
#: Expected "events" (agent samples times the smaller of p and 1 - p) below which the mean of a
#: [0, 1]-valued quantity is a rare-event estimate whose error bar is not trustworthy.
MIN_EVENTS = 10.0
#: For each quantity, +1 if a larger value is worse (cost, error, outage), -1 if better (power).
WORSE_IF_LARGER = {"cost": 1, "rms_T": 1, "rms_avg": 1, "power_T": -1, "power_avg": -1, "outage_T": 1}


@dataclass(frozen=True)
class JointCheck:
    """Monte Carlo against exact (Euler) values of every tested row, Bonferroni at ``alpha``.

    Attributes
    ----------
    alpha : float
    tested : int
        Rows with a finite z that pass :meth:`LinkStudy.clt_credible`.
    untested : int
        Rows of :data:`STUDY_QUANTITIES` left out (zero standard error, or too few events).
    max_abs_z, z_crit : float
        ``max |z|`` over the tested rows (NaN if none) and ``Phi^{-1}(1 - alpha / (2 tested))``.
    passed : bool
        ``max_abs_z <= z_crit``.
    """

    alpha: float
    tested: int
    untested: int
    max_abs_z: float
    z_crit: float
    passed: bool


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

    def clt_credible(self, policy, quantity) -> bool:
        """Whether the normal approximation of the Monte Carlo error is credible for this row.

        The power factor and the outage indicator take values in [0, 1]; when their exact mean
        ``p`` is so close to 0 or 1 that ``min(p, 1-p) N R < MIN_EVENTS``, the sample mean is
        driven by a handful of samples (e.g. a power factor of 1e-23 far off the beam) and its
        z-score is meaningless, so such rows are kept out of a joint test.
        """
        if quantity in ("cost", "rms_T", "rms_avg"):
            return True
        p = self.exact_values[policy][quantity]
        return min(p, 1.0 - p) * self.n_agents * self.replicates >= MIN_EVENTS

    def joint_check(self, alpha) -> JointCheck:
        """The joint z-test of all rows of :meth:`table` that :meth:`clt_credible` admits."""
        df = self.table()
        ok = np.isfinite(df["z"]) & df["tested"]
        z = df.loc[ok, "z"]
        z_crit = float(special.ndtri(1.0 - alpha / (2 * max(1, len(z)))))
        max_z = float(np.max(np.abs(z))) if len(z) else float("nan")
        untested = int(np.sum(df["quantity"].isin(STUDY_QUANTITIES) & ~ok))
        return JointCheck(alpha=alpha, tested=int(len(z)), untested=untested, max_abs_z=max_z, z_crit=z_crit,
                          passed=bool(max_z <= z_crit))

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

    def table(self) -> pd.DataFrame:
        """One row per (policy or pair ``"a - b"``, quantity): ``mc``, ``mc_stderr``, ``exact``
        (Euler, ``K``), ``z``, ``exact_continuous``, ``tested`` (:meth:`clt_credible`), then the
        study's ``n_agents``, ``replicates``, ``steps``, ``seed`` and ``tau``. The exploitability
        rows carry their exact continuous-time value only."""
        import pandas as pd

        rows = []

        def row(label, quantity, e: Estimate, exact, continuous, tested):
            rows.append({"policy": label, "quantity": quantity, "mc": e.value, "mc_stderr": e.stderr,
                         "exact": exact, "z": z_score(e, exact), "exact_continuous": continuous, "tested": tested})

        for pol in self.policies:
            for q in STUDY_QUANTITIES:
                row(pol, q, self.mc[pol][q], self.exact_values[pol][q], self.continuous_values[pol][q],
                    self.clt_credible(pol, q))
            if pol in self.eps_N:
                for q, v in (("exploitability_N", self.eps_N[pol]), ("exploitability_inf", self.eps_inf[pol])):
                    rows.append({"policy": pol, "quantity": q, "mc": np.nan, "mc_stderr": np.nan, "exact": np.nan,
                                 "z": np.nan, "exact_continuous": v, "tested": False})
        for a, b in self.pairs():
            for q in STUDY_QUANTITIES:
                row(f"{a} - {b}", q, self.mc[a][q] - self.mc[b][q],
                    self.exact_values[a][q] - self.exact_values[b][q],
                    self.continuous_values[a][q] - self.continuous_values[b][q],
                    self.clt_credible(a, q) and self.clt_credible(b, q))
        df = pd.DataFrame(rows)
        for name in ("n_agents", "replicates", "steps", "seed", "tau"):
            df[name] = getattr(self, name)
        return df


def link_study(model, policies=POLICIES, *, n_agents, replicates, steps, seed, tau, threads=1,
               exploitability=True) -> LinkStudy:
    """Monte Carlo and exact values of every policy on one model, all runs with the same seed.

    Parameters
    ----------
    model : LQModel
    policies : sequence of str
        Some of :data:`beamswarm.POLICIES`.
    n_agents, replicates, steps : int
        ``N``, ``R`` and the Euler steps ``K`` (every step is saved).
    seed : int
        The seed of every run (common random numbers).
    tau : float
        Outage threshold on the power factor, ``0 < tau < 1``.
    threads : int
        Engine threads (the results do not depend on it).
    exploitability : bool
        Also compute the exact ``eps_N`` and ``eps_inf`` of every policy.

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

    t0 = time.perf_counter()
    runs, exact, exact_c, mc, exv, exc, eN, einf = {}, {}, {}, {}, {}, {}, {}, {}
    abserr = 0.0
    for pol in policies:
        runs[pol] = simulate(model, pol, n_agents=n_agents, replicates=replicates, steps=steps, rng=seed,
                             threads=threads, save_every=1, return_final_states=True)
        exact[pol] = exact_cost(model, pol, n_agents=n_agents, steps=steps)
        if not np.allclose(runs[pol].save_times, exact[pol].times, rtol=0, atol=1e-12 * model.T):
            raise SimulationError("save grid and Euler grid differ")
        exact_c[pol] = exact_cost(model, pol, n_agents=n_agents, times=exact[pol].times)
        mc[pol] = {"cost": mean_estimate(runs[pol].cost), **monte_carlo_link_values(model, runs[pol], tau=tau)}
        for ex, values in ((exact[pol], exv), (exact_c[pol], exc)):
            link_values, outage = exact_link_values(model, ex, tau=tau)
            values[pol] = {"cost": ex.J_population, **link_values}
            abserr = max(abserr, outage.abserr)
        if exploitability:
            eN[pol] = exact_exploitability(model, pol, n_agents=n_agents)
            einf[pol] = exact_exploitability(model, pol, n_agents=math.inf)
    shared = np.flatnonzero(np.array(model.shared, dtype=bool))
    finals = [runs[p].final_states[..., shared] for p in policies]
    common = bool(shared.size) and all(np.array_equal(finals[0], f) for f in finals[1:])
    return LinkStudy(model=model, policies=tuple(policies), n_agents=n_agents, replicates=replicates, steps=steps,
                     seed=seed, tau=tau, threshold=outage_threshold(model.divergence, tau), runs=runs, exact=exact,
                     exact_continuous=exact_c, mc=mc, exact_values=exv, continuous_values=exc, eps_N=eN,
                     eps_inf=einf, outage_abserr=abserr, common_numbers=common, wall_time=time.perf_counter() - t0)


__all__ = ["STUDY_QUANTITIES", "POLICY_PAIRS", "MIN_EVENTS", "WORSE_IF_LARGER", "JointCheck", "PairVerdict",
           "LinkStudy", "link_study"]
