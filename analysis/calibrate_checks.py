"""False-positive rates of beamswarm's Monte Carlo-vs-exact checks on the hard cases, over many seeds.

    python analysis/calibrate_checks.py [--seeds 200] [--alpha 0.05] [--cases NAME,...] [--out FILE.md]

Every case is a correct model (engine and exact theory agree by construction), so each rejection
of its joint test is a false positive. For each seed ``0 .. S-1`` the Monte Carlo run is repeated
(the exact reference, which does not depend on the seed, is computed once) and judged as
:func:`beamswarm.compare` (or :func:`beamswarm.link.link_report`) judges it: one
:class:`beamswarm.checks.Check` per quantity, Holm at family level ``alpha``. A case passes when
its rejection rate is at most ``alpha`` within its binomial interval: the exact (Clopper-Pearson)
two-sided 95% interval of the rate reaches down to ``alpha`` or below.

The cases are those that rejected correct models before the checks were made valid for their
quantities (issue 19): the paper under mfc at N = 3 (a power factor of 4e-32 at T), the paper's
two-state model with divergence 8 (mfc: a power factor of 1e-40; mfg: a milder tail), the
manoeuvre's link report (rare events at T, both policies) and the paper at R = 10 replicates with
the scenario's N = 100, K = 1000. Prints a markdown table (docs/testing.md holds the one made with
the defaults) with the commands' sizes, the mean number of checks tested and not testable, the
rejections, the rate and its interval.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from beamswarm import load_scenario, simulate
from beamswarm.checks import JointTest, family_level
from beamswarm.comparison import make_checks
from beamswarm.exact import exact_reference
from beamswarm.link import LINK_METRICS, exact_link_metric_paths, link_metric_checks, metric_laws, save_steps_of
from beamswarm.policy import resolve_policy

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Case:
    """One hard case: a scenario (with changes), a policy, sizes, and whether it is a link report."""

    name: str
    scenario: str
    policy: str
    n_agents: int
    replicates: int
    steps: int
    changes: tuple = ()
    link: bool = False
    tau: float = 0.1
    snr_db: float = 10.0
    time_points: int = 11

    def command(self) -> str:
        if self.link:
            return (f"link_report(maneuver, {self.policy!r}, n_agents={self.n_agents}, replicates={self.replicates}, "
                    f"steps={self.steps}, tau={self.tau:g}, snr_db={self.snr_db:g})")
        extra = "".join(f", {k} = {v:g}" for k, v in self.changes)
        return (f"simulate {self.scenario}{extra} --policy {self.policy} --agents {self.n_agents} --replicates "
                f"{self.replicates} --steps {self.steps}")


CASES = (
    Case("paper mfc, N = 3", "paper", "mfc", 3, 1000, 10),
    Case("divergence 8, mfc", "paper", "mfc", 3, 100, 10, changes=(("divergence", 8.0),)),
    Case("divergence 8, mfg", "paper", "mfg", 3, 100, 10, changes=(("divergence", 8.0),)),
    Case("maneuver link, mfg-feedback", "maneuver", "mfg-feedback", 10, 100, 50, link=True),
    Case("maneuver link, mfc-feedback", "maneuver", "mfc-feedback", 10, 100, 50, link=True),
    Case("paper, R = 10", "paper", "mfg", 100, 10, 1000),
)


@dataclass(frozen=True)
class Rate:
    """The calibration of one case."""

    case: Case
    seeds: int
    alpha: float
    rejections: int
    rejecting: tuple
    tested: float
    not_testable: float
    seconds: float

    @property
    def rate(self) -> float:
        return self.rejections / self.seeds

    @property
    def interval(self) -> tuple:
        ci = stats.binomtest(self.rejections, self.seeds).proportion_ci(confidence_level=0.95, method="exact")
        return float(ci.low), float(ci.high)

    @property
    def ok(self) -> bool:
        """At most alpha within the exact 95% interval."""
        return self.interval[0] <= self.alpha


def _model(case):
    model = load_scenario(ROOT / "scenarios" / f"{case.scenario}.toml").model
    return model.replace(**dict(case.changes)) if case.changes else model


def calibrate(case: Case, *, seeds: int, alpha: float, first_seed: int = 0) -> Rate:
    """Rejection count of ``case``'s joint test at ``alpha`` over ``seeds`` seeds."""
    t0 = time.perf_counter()
    model = _model(case)
    pol = resolve_policy(model, case.policy)
    ref = exact_reference(model, pol, n_agents=case.n_agents, steps=case.steps, exploitability="none")
    rejecting, tested, untested = [], [], []
    if case.link:
        save = save_steps_of(case.steps, case.time_points)
        laws = metric_laws(model, ref.discrete, index=save, tau=case.tau, snr_db=case.snr_db)
        exact = exact_link_metric_paths(model, ref.discrete, index=save, tau=case.tau,
                                        snr=10.0 ** (case.snr_db / 10.0))[:2]
        level = family_level(alpha, 2 * len(LINK_METRICS))
    for seed in range(first_seed, first_seed + seeds):
        if case.link:
            res = simulate(model, pol, n_agents=case.n_agents, replicates=case.replicates, steps=case.steps, rng=seed,
                           state_steps=save)
            joint = JointTest.of(link_metric_checks(model, ref.discrete, res.states, index=save, times=res.state_times,
                                                    tau=case.tau, snr_db=case.snr_db, level=level, averages=True,
                                                    laws=laws, exact_values=exact), alpha)
        else:
            res = simulate(model, pol, n_agents=case.n_agents, replicates=case.replicates, steps=case.steps, rng=seed)
            joint = make_checks(model, res, ref, alpha=alpha, policies=[pol])
        if not joint.consistent:
            rejecting.append(seed)
        tested.append(len(joint.tested))
        untested.append(len(joint.not_testable))
    return Rate(case=case, seeds=seeds, alpha=alpha, rejections=len(rejecting), rejecting=tuple(rejecting),
                tested=float(np.mean(tested)), not_testable=float(np.mean(untested)),
                seconds=time.perf_counter() - t0)


def table(rates) -> str:
    """The markdown table of docs/testing.md."""
    lines = ["| case | run | checks tested / not testable (mean) | rejections | rate | exact 95% interval | "
             "at most alpha |", "|---|---|---|---|---|---|---|"]
    for r in rates:
        lo, hi = r.interval
        lines.append(f"| {r.case.name} | `{r.case.command()}` | {r.tested:.2f} / {r.not_testable:.2f} | "
                     f"{r.rejections}/{r.seeds} | {r.rate:.3f} | [{lo:.3f}, {hi:.3f}] | "
                     f"{'yes' if r.ok else 'NO'} (alpha {r.alpha:g}) |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--alpha", type=float, default=0.05, help="family level of each joint test (default 0.05)")
    ap.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    ap.add_argument("--out", default=None, help="also write the table to this file")
    args = ap.parse_args(argv)
    cases = CASES if args.cases is None else [c for c in CASES if c.name in args.cases.split(",")]
    if not cases:
        ap.error(f"--cases: expected some of {', '.join(c.name for c in CASES)}")
    rates = []
    for case in cases:
        rates.append(calibrate(case, seeds=args.seeds, alpha=args.alpha))
        r = rates[-1]
        print(f"{case.name}: {r.rejections}/{r.seeds} rejected in {r.seconds:.1f} s; rejecting seeds "
              f"{list(r.rejecting)}", flush=True)
    text = table(rates)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    return 0 if all(r.ok for r in rates) else 1


if __name__ == "__main__":
    raise SystemExit(main())
