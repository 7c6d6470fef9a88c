"""beamswarm.checks: one Check and one JointTest, valid for every statistic; and the regression cases
of the statistical tests that used to reject correct models (issue 19, items 4 and 5).

The validity rule is tested against an exact law (the mean of exponentials is a Gamma variable);
Holm is tested against Bonferroni; every regression case is a fixed seed whose verdict used to be
INCONSISTENT on a correct model and must not be, with the check that caused it now either tested
with its exact variance or reported as not testable with the R it needs.
"""

import json
import math

import numpy as np
import pytest
from scipy import stats

from beamswarm import compare, load_scenario
from beamswarm.checks import (DEFAULT_ALPHA, JointTest, UnitLaw, holm, mean_check, rounding_tolerance,
                              statistic_check)
from beamswarm.stats import TAIL_TOLERANCE, normal_approximation_samples
from beamswarm.testing import assert_consistent, mean_tests
from conftest import ROOT, paper_model


# --------------------------------------------------------------------------- the validity rule
def _gamma_tail(n, c):
    """Exact ``P(|Z_n| > c)`` for the standardized mean of ``n`` unit exponentials (a Gamma(n) sum)."""
    return float(stats.gamma.sf(n + c * math.sqrt(n), n) + stats.gamma.cdf(n - c * math.sqrt(n), n))


@pytest.mark.parametrize("level", [0.01, 0.002])
def test_the_edgeworth_rule_against_an_exact_law(level):
    """The exponential law (skewness 2, excess kurtosis 6): at the n the rule asks for, the exact tail of
    the standardized mean is within (1 +- TAIL_TOLERANCE) level (the rule's promise, up to its o(1/n));
    at a tenth of it the tail is off by more than the tolerance (the rule is not idle)."""
    n_min = normal_approximation_samples(2.0, 6.0, level=level, studentized=False)
    c = stats.norm.isf(level / 2)
    at = _gamma_tail(int(math.ceil(n_min)), c)
    assert abs(at / level - 1) <= TAIL_TOLERANCE * 1.2, (n_min, at / level)
    below = _gamma_tail(max(2, int(n_min / 10)), c)
    assert abs(below / level - 1) > TAIL_TOLERANCE, (n_min, below / level)
    assert normal_approximation_samples(0.0, 0.0, level=level, studentized=True) == 0.0     # Gaussian: any n
    assert normal_approximation_samples(math.inf, 0.0, level=level, studentized=False) == math.inf


def test_a_bernoulli_needs_its_events():
    """For a rare indicator (p small: skewness^2 ~ excess kurtosis ~ 1/p) the rule is an expected-events
    rule: n_min p stays bounded as p -> 0 (the old MIN_EVENTS rule, derived)."""
    events = []
    for p in (1e-2, 1e-4, 1e-6):
        law = UnitLaw.from_central_moments(p * (1 - p), p * (1 - p) * (1 - 2 * p), p * (1 - p) * (1 - 3 * p * (1 - p)))
        events.append(p * normal_approximation_samples(law.skewness, law.excess_kurtosis, level=0.01,
                                                       studentized=False))
    assert max(events) / min(events) < 1.1 and 5 < events[-1] < 100, events


def test_unit_law_of_tiny_variances_does_not_underflow():
    law = UnitLaw.from_central_moments(2.6e-269, 2.6e-269, 2.6e-269)
    assert law.skewness > 1e130 and math.isfinite(law.skewness) and law.excess_kurtosis > 1e260


# --------------------------------------------------------------------------- one check
def test_mean_check_methods_and_statuses():
    rng = np.random.default_rng(3)
    v = rng.normal(5.0, 2.0, size=400)
    exact_var = mean_check("x", values=v, exact=5.0, variance=4.0, law=UnitLaw.gaussian(4.0))
    assert exact_var.method == "z, exact variance" and exact_var.stderr == pytest.approx(0.1)
    sample = mean_check("x", values=v, exact=5.0)
    assert sample.method == "t, 399 dof, sample variance"
    assert sample.p_value == pytest.approx(2 * stats.t.sf(abs(sample.statistic), 399), rel=1e-12)
    assert mean_check("x", values=v, exact=6.0).status == "reject"          # 5 standard errors off
    # a skewed law at a small R: not testable, with the R it needs (and a larger R is testable)
    law = UnitLaw(variance=1.0, skewness=8.0, excess_kurtosis=100.0)
    c = mean_check("h", values=v[:20], exact=5.0, law=law, level=0.002)
    assert c.status == "not-testable" and math.isnan(c.p_value) and c.replicates_needed > 20
    assert f"needs R >= {c.replicates_needed}" in c.note and "skewness 8" in c.note
    big = rng.normal(5.0, 2.0, size=c.replicates_needed)
    assert mean_check("h", values=big, exact=5.0, law=law, level=0.002).testable
    # an exact value's own error bound widens the acceptance, never narrows it
    near = mean_check("x", values=v, exact=5.5, exact_error=0.5)
    assert abs(near.statistic) <= abs(sample.statistic) + 1e-12


def test_a_deterministic_estimator_is_compared_to_rounding():
    """Zero variance: no z (it would be +-inf or NaN); the two are equal within the rounding bound."""
    x = 1.0 / 3.0
    tol = rounding_tolerance(x, operations=100)
    assert tol == pytest.approx(100 * 2.0 ** -53 / (1 - 100 * 2.0 ** -53) * x)
    ok = mean_check("c", values=np.full(5, x + 2e-16), exact=x, rounding=tol)
    assert ok.status == "pass" and ok.method == "exact comparison (deterministic)" and ok.p_value == 1.0
    bad = mean_check("c", values=np.full(5, x * (1 + 1e-9)), exact=x, rounding=tol)
    assert bad.status == "reject" and bad.p_value == 0.0 and abs(bad.statistic) > 1


def test_statistic_check_without_a_p_value_is_not_testable():
    c = statistic_check("gap", statistic=float("nan"), p_value=float("nan"), method="t", note="no standard error")
    assert c.status == "not-testable" and c.note == "no standard error"
    with pytest.raises(ValueError, match="status"):
        type(c)(**{**c.__dict__, "status": "consistent"})


# --------------------------------------------------------------------------- one family
def test_joint_test_is_holm_over_the_testable_checks():
    p = [0.001, 0.03, 0.04, float("nan")]     # Holm over 3: adjusted 0.003, max(0.06, 0.04) = 0.06, 0.06
    checks = [statistic_check(f"q{i}", statistic=1.0, p_value=v, method="z") for i, v in enumerate(p)]
    j = JointTest.of(checks, 0.05)
    assert [c.status for c in j.checks] == ["reject", "pass", "pass", "not-testable"]
    assert j.checks[0].adjusted_p_value == pytest.approx(0.003) and j.checks[2].adjusted_p_value == pytest.approx(0.06)
    assert j.verdict == "INCONSISTENT" and j.verdict_line == "INCONSISTENT, 1 not testable"
    assert "not testable: q3" in j.summary() and "rejected: q0" in j.summary()
    none = JointTest.of(checks[3:], 0.05)
    assert none.verdict == "NOT TESTABLE" and none.consistent and not none.tested
    assert JointTest.of(checks[1:], 0.05).verdict_line == "CONSISTENT, 1 not testable"
    assert JointTest.of([], 0.05).verdict == "NOT TESTABLE"
    with pytest.raises(ValueError, match="alpha"):
        JointTest.of(checks, 5)
    assert DEFAULT_ALPHA == JointTest.of(checks).alpha == 0.01


def test_holm_rejects_whatever_bonferroni_rejects():
    """Over 2000 random families (m = 1..12, p-values with a point mass near 0): Holm at family level alpha
    rejects every hypothesis Bonferroni rejects at the same level, and its 'any rejection' verdict is
    Bonferroni's."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        m = int(rng.integers(1, 13))
        p = np.where(rng.uniform(size=m) < 0.3, rng.uniform(0, 0.01, size=m), rng.uniform(size=m))
        alpha = float(rng.choice([0.01, 0.05, 0.1]))
        h, b = holm(p, alpha), p < alpha / m
        assert np.all(h[b]) and h.any() == b.any()


# --------------------------------------------------------------------------- regression cases (issue 19)
def _simulate_json(capsys, *args):
    from beamswarm.cli import main

    assert main(["simulate", str(ROOT / "scenarios" / "paper.toml"), *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_paper_mfc_at_three_agents_is_not_rejected_on_a_heavy_tailed_power_factor(capsys):
    """``simulate scenarios/paper.toml --policy mfc --agents 3 --replicates 1000 --steps 10 --seed 1`` gave
    power_T z = -13.2, INCONSISTENT: the power factor at T is about 4e-32, carried by rare agents near the
    beam (per-agent skewness 1e8). Now that check is not testable (it needs R >= 1e20), the others pass."""
    out = _simulate_json(capsys, "--policy", "mfc", "--agents", 3, "--replicates", 1000, "--steps", 10, "--seed", 1)
    checks = {c["quantity"]: c for c in out["checks"]}
    power = checks["power_T"]
    assert power["status"] == "not-testable" and power["replicates_needed"] > 1e15 and power["p_value"] is None
    assert out["verdict"] == "CONSISTENT" and out["consistent"] and out["not_testable"] == 1
    assert checks["theta_sq_T"]["method"] == "z, exact variance" and checks["theta_sq_T"]["status"] == "pass"


def test_replicates_10_on_the_paper_is_not_rejected(capsys):
    """``--replicates 10`` at the scenario's other defaults (N = 100, K = 1000) rejected on power_T (a
    sample standard error from 10 replicates against the normal law). Now the power factor has its
    exact variance, the cost is a t-test with 9 dof, and nothing is rejected."""
    out = _simulate_json(capsys, "--replicates", 10, "--seed", 20240601)
    checks = {c["quantity"]: c for c in out["checks"]}
    assert checks["power_T"]["method"] == "z, exact variance"
    assert checks["cost"]["method"].startswith("t, 9 dof") or checks["cost"]["status"] == "not-testable"
    assert out["verdict"] != "INCONSISTENT", [(c["quantity"], c["status"], c["statistic"]) for c in out["checks"]]


@pytest.mark.parametrize("seed", range(5))
def test_the_divergence_8_model_passes_assert_consistent(seed):
    """The paper's two-state model with divergence 8 under mfc (N = 3, R = 100, K = 10) failed
    assert_consistent at 5 of 5 seeds (power_T z from -150 to -87000: a power factor of 1e-40 at T).
    Each seed now passes; the power factor is not testable at this R."""
    md = paper_model().replace(divergence=8.0)
    c = compare(md, "mfc", n_agents=3, replicates=100, steps=10, rng=seed)
    joint = assert_consistent(c, alpha=0.01)
    assert c.check("power_T").status == "not-testable" and len(joint.tested) == 4, joint.summary()


def test_large_r_keeps_the_theta_and_power_checks():
    """At R S (2n + 3) > 2**22 the engine drops its per-replicate save-grid paths, and the tracking-error
    and power checks used to vanish (5 checks became 3). They stay: the replicate averages at T are always
    kept and their exact variances do not need the paths; on a graph they use the per-replicate values at
    T, which the engine now keeps whatever R."""
    md = paper_model()
    c = compare(md, "mfg", n_agents=2, replicates=12_000, steps=50, rng=5, exploitability="none")
    assert c.simulation.theta_sq_paths is None                       # the paths were dropped
    assert [ch.quantity for ch in c.checks] == ["cost", "mean_T", "mean_T", "theta_sq_T", "power_T"]
    assert all(ch.testable for ch in c.checks) and c.consistent, c.joint.summary()
    from beamswarm.network import NetworkSpec

    g = compare(md, "mfg", n_agents=4, replicates=12_000, steps=50, rng=5, network=NetworkSpec(kind="ring", degree=2),
                exploitability="none")
    assert g.simulation.theta_sq_paths is None and g.simulation.theta_sq_T_replicates.shape == (12_000,)
    assert {"theta_sq_T", "power_T"} <= {ch.quantity for ch in g.checks}


def test_a_deterministic_model_is_compared_to_rounding(capsys):
    """D = 0, Sigma0 = 0: every per-replicate value is one number; estimate and exact differ by ulps and
    the standard error is 0 (z = +-9 and INCONSISTENT before). Now every check is an exact comparison
    within the forward rounding bound of the Euler recursion, and passes; an exact value off by 1e-9 is
    rejected (the comparison can fail)."""
    import dataclasses

    md = paper_model().replace(D=np.zeros((2, 2)))
    c = compare(md, "mfg", n_agents=4, replicates=3, steps=20, rng=1)
    assert all(ch.method == "exact comparison (deterministic)" for ch in c.checks), c.joint.summary()
    assert c.verdict == "CONSISTENT" and all(ch.status == "pass" for ch in c.checks)
    assert all(m.status == "pass" for m in mean_tests(c).checks)
    cost = c.check("cost")
    wrong = mean_check("cost", values=c.simulation.cost, exact=cost.exact * (1 + 1e-9),
                       rounding=c.rounding(abs(cost.exact)))
    assert wrong.status == "reject"
    assert c.rounding(1.0) < 1e-10                                   # a bound of rounding, not a tolerance
    with pytest.raises(AssertionError):
        assert_consistent(dataclasses.replace(c, joint=JointTest.of((wrong,) + c.checks[1:], 0.01)), alpha=0.01)


def test_the_maneuver_link_report_is_not_rejected_on_rare_events():
    """The maneuver study reported INCONSISTENT for both policies (power_T z = -8e5, capacity_T z =
    -4e60: an exact capacity of 4e-16 against a Monte Carlo 1e-70) at N = 10, R = 100, K = 50. Now the
    far-off-beam metrics at T are not testable, with the R they need, and neither verdict rejects."""
    from beamswarm.link import link_report

    model = load_scenario(ROOT / "scenarios" / "maneuver.toml").model
    for policy in ("mfg-feedback", "mfc-feedback"):
        r = link_report(model, policy, n_agents=10, replicates=100, steps=50, tau=0.1, snr_db=10.0, rng=20240601)
        assert r.verdict != "INCONSISTENT", r.summary()
    power = r.check("power_T")
    assert power.status == "not-testable" and power.replicates_needed > 1e10, power.note
