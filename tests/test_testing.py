"""beamswarm.testing: the p-value functions against hand computations and scipy, the assertions'
messages and commands (the printed command is run and must reproduce the numbers), and the
calibration of assert_consistent / assert_mean_tracks_eta over many seeds, with their power.
"""

import dataclasses
import io
import json
from contextlib import redirect_stdout

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import beamswarm
from beamswarm import compare
from beamswarm.checks import JointTest, mean_check
from beamswarm.comparison import make_checks
from beamswarm.stats import fit_power_law, z_quantile
from beamswarm.sweeps import SweepPlan, SweepResult
from beamswarm.testing import (assert_consistent, assert_exploitability_below, assert_gap_rate,
                               assert_mean_tracks_eta, binomial_count_interval, chi2_mean_test, consistency_p_values,
                               family_p_value, gap_rate_p_value, holm, holm_adjusted, mean_tests, power_two_sided_z,
                               rejection_rate, reproduce_command, z_test, z_test_known_variance)
from conftest import ROOT, paper_model, scenario_model

RUN = dict(n_agents=4, replicates=100, steps=20)
CASES = {"paper": (paper_model(), "mfg"), "paper-shared": (paper_model(shared=True), "mfg-feedback")}


@pytest.fixture(scope="module")
def comparisons():
    return {name: compare(md, pol, rng=11, **RUN) for name, (md, pol) in CASES.items()}


def rerun(base, seed):
    """``compare(..., rng=seed)`` for the model and settings of ``base``, reusing its exact reference
    (the exact theory does not depend on the seed; only the engine runs again)."""
    from beamswarm import simulate

    res = base.simulation
    sim = simulate(CASES_BY_LABEL[base.label], base.label, n_agents=res.n_agents, replicates=res.replicates,
                   steps=res.steps, rng=seed)
    return dataclasses.replace(base, simulation=sim, joint=make_checks(CASES_BY_LABEL[base.label], sim, base.reference,
                                                                      alpha=base.alpha))


CASES_BY_LABEL = {pol: md for md, pol in CASES.values()}


# --------------------------------------------------------------------------- multiple testing
def test_holm_by_hand():
    p = [0.01, 0.04, 0.03, 0.005, np.nan]
    # m = 4 finite: sorted 0.005, 0.01, 0.03, 0.04 -> 4*0.005, 3*0.01, 2*0.03, 1*0.04 = .02, .03, .06, .04 -> max-acc
    np.testing.assert_allclose(holm_adjusted(p), [0.03, 0.06, 0.06, 0.02, np.nan])
    assert holm(p, 0.05).tolist() == [True, False, False, True, False]
    # Bonferroni at 0.05/4 = 0.0125 rejects only 0.005 and 0.01 too; at 0.035 Holm rejects 0.005, 0.01 (.03 < .035)
    # while Bonferroni (0.035/4 = 0.00875) rejects 0.005 alone: Holm rejects a superset
    assert holm(p, 0.035).tolist() == [True, False, False, True, False]
    assert (np.array(p[:4]) < 0.035 / 4).tolist() == [False, False, False, True]
    assert family_p_value(p) == pytest.approx(0.02)
    assert np.isnan(family_p_value([np.nan]))
    with pytest.raises(ValueError, match="alpha"):
        holm(p, 1.5)


def test_holm_controls_the_family_wise_error_under_dependence():
    """10 equicorrelated (rho = 0.5) null z-tests, 4000 draws: the rate of any Holm rejection at
    0.05 is below 0.05 by the one-sided exact binomial test at level 0.001."""
    rng = np.random.default_rng(5)
    z = np.sqrt(0.5) * rng.standard_normal((4000, 1)) + np.sqrt(0.5) * rng.standard_normal((4000, 10))
    p = 2 * stats.norm.sf(np.abs(z))
    rejected = sum(bool(holm(row, 0.05).any()) for row in p)
    r = rejection_rate(rejected, 4000, 0.05, level=0.001)
    assert not r.exceeds_alpha, f"seed 5: Holm rejected {rejected}/4000 = {r.rate:.4f}, binomial p = {r.p_value:.3g}"
    assert rejected > 0


def test_rejection_rate_matches_scipy_and_clopper_pearson():
    r = rejection_rate(9, 100, 0.05, level=0.01)
    assert r.p_value == pytest.approx(stats.binom.sf(8, 100, 0.05))
    assert r.exceeds_alpha == (r.lower_bound > 0.05)
    # the one-sided Clopper-Pearson lower bound solves P(Bin(100, lo) >= 9) = level
    assert stats.binom.sf(8, 100, r.lower_bound) == pytest.approx(0.01, rel=1e-6)
    assert rejection_rate(12, 100, 0.05).exceeds_alpha and not rejection_rate(3, 100, 0.05).exceeds_alpha
    assert binomial_count_interval(200, 0.05, 0.998) == tuple(int(v) for v in stats.binom.ppf([0.001, 0.999], 200, .05))


def test_z_tests_and_chi2_agree_with_their_definitions(comparisons):
    c = comparisons["paper"]
    z, p = z_test(c.simulation.cost, c.check("cost").exact)
    assert (z, p) == (c.check("cost").z, c.check("cost").p_value)      # one home: the same numbers as a Check
    x = np.random.default_rng(3).normal(1.0, 2.0, size=400)
    z, p = z_test_known_variance(x, 1.2, 4.0)
    assert z == pytest.approx((x.mean() - 1.2) / 0.1) and p == pytest.approx(2 * stats.norm.sf(abs(z)))
    Sigma = np.array([[2.0, 0.0], [0.0, 0.0]])                        # singular: the second direction is dropped
    rows = np.column_stack([x[:200], np.full(200, 5.0)])
    chi, p = chi2_mean_test(rows, [1.0, 5.0], Sigma)
    assert chi == pytest.approx(200 * (x[:200].mean() - 1.0) ** 2 / 2.0)
    assert p == pytest.approx(stats.chi2.sf(chi, 1))


# --------------------------------------------------------------------------- assertions: pass, fail, message, command
def biased(c, quantity, factor):
    """``c`` with the exact value of ``quantity`` multiplied by ``factor`` (a deliberately wrong theory)."""
    checks = []
    for ch in c.checks:
        if ch.quantity == quantity:
            ch = mean_check(ch.quantity, values=_replicates(c, ch), exact=ch.exact * factor, component=ch.component,
                            level=ch.level)
        checks.append(ch)
    return dataclasses.replace(c, joint=JointTest.of(checks, c.alpha))


def _replicates(c, ch):
    res = c.simulation
    return {"cost": res.cost, "cost_agent0": res.cost_agent0, "theta_sq_T": res.theta_sq_paths[:, -1] if
            res.theta_sq_paths is not None else None}[ch.quantity]


def test_assert_consistent_passes_and_its_failure_gives_statistic_p_seed_and_cli_command(comparisons, capsys):
    c = comparisons["paper"]
    got = []
    assert_consistent(c, alpha=0.01, record=lambda p, name, alpha: got.append((name, p, alpha)))
    assert got == [("consistency", pytest.approx(min(1.0, 5 * min(consistency_p_values(c).values()))), 0.01)]
    bad = biased(c, "cost", 1.01)
    with pytest.raises(AssertionError) as info:
        assert_consistent(bad, alpha=0.01, scenario=ROOT / "scenarios" / "paper.toml")
    msg = str(info.value)
    z = bad.check("cost").z
    assert f"{z:9.3f}" in msg and "reject" in msg and "Holm over 5 checks" in msg and "INCONSISTENT" in msg
    assert f"seed {c.simulation.seed}" in msg
    command = msg.split("reproduce: ")[1].strip()
    assert command.startswith("beamswarm simulate ") and f"--seed {c.simulation.seed}" in command


def test_the_printed_cli_command_reproduces_the_run():
    """Run the command of a failure message through the CLI: same seed, same numbers."""
    from beamswarm.cli import main

    sc = beamswarm.load_scenario(ROOT / "scenarios" / "paper.toml")
    c = compare(sc.model, "mfg", n_agents=3, replicates=20, steps=10, rng=np.random.default_rng(8))
    command = reproduce_command(c, scenario=sc, alpha=0.01)
    words = command.split()
    assert words[:2] == ["beamswarm", "simulate"]
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(words[1:] + ["--json", "--threads", "1"]) == 0
    got = json.loads(out.getvalue())
    assert got["seed"] == c.simulation.seed
    assert got["cost_mean"] == pytest.approx(c.simulation.cost_mean, rel=1e-12)
    assert [ch["status"] for ch in got["checks"]] == [ch.status for ch in c.checks]
    assert [ch["p_value"] for ch in got["checks"] if ch["p_value"] is not None] == pytest.approx(
        [ch.p_value for ch in c.checks if ch.testable], rel=1e-9)   # NaN (not testable) is null in JSON


def test_the_printed_python_command_reproduces_the_run(comparisons):
    md, pol = CASES["paper-shared"]
    c = comparisons["paper-shared"]
    command = reproduce_command(c, alpha=0.01)
    assert command.startswith("beamswarm.compare(model, 'mfg-feedback', n_agents=4")
    again = eval(command.split("  #")[0], {"beamswarm": beamswarm, "model": md})
    assert again.simulation.seed == c.simulation.seed
    np.testing.assert_array_equal(again.simulation.cost, c.simulation.cost)
    dev = compare(md, "mfg", n_agents=3, replicates=5, steps=10, rng=4, deviator="best-response", coupling=True)
    assert "deviator='best-response', coupling=True" in reproduce_command(dev)


def test_assert_mean_tracks_eta_passes_and_rejects_a_shifted_mean_with_stated_power(comparisons):
    """Shift the per-replicate means at T by 1.2 of their exact standard deviations in the first
    component: the noncentral chi-square power at T alone, Holm over the S save times, is >= 0.99."""
    alpha = 0.01
    c = comparisons["paper"]
    assert_mean_tracks_eta(c, alpha=alpha)
    t = mean_tests(c)
    assert len(t.checks) == c.simulation.save_times.size and t.correction == "holm"
    assert t.checks[0].method == "exact comparison (deterministic)" and t.checks[0].status == "pass"   # x0 at t = 0
    assert all(ch.method == "chi-square, 2 dof, exact covariance" for ch in t.checks[1:])
    idx = c.save_indices
    np.testing.assert_allclose(c.reference.discrete.mean[idx], c.reference.limit_discrete.eta[idx],
                               rtol=1e-10)      # no deviator: E xbar_t = eta_t
    res = c.simulation
    Sig = c.reference.discrete.mean_cov[-1]
    delta = np.array([1.2 * np.sqrt(Sig[0, 0]), 0.0])
    nc = res.replicates * float(delta @ np.linalg.pinv(Sig) @ delta)
    crit = stats.chi2.isf(alpha / len(t.checks), 2)
    power = stats.ncx2.sf(crit, 2, nc)
    assert power >= 0.99, f"design: power {power:.4f}"
    paths = res.mean_paths.copy()
    paths[:, -1, :] += delta
    shifted = dataclasses.replace(c, simulation=dataclasses.replace(res, mean_paths=paths))
    with pytest.raises(AssertionError) as info:
        assert_mean_tracks_eta(shifted, alpha=alpha)
    msg = str(info.value)
    assert "t = 1:" in msg and "chi-square, 2 dof" in msg and f"seed {res.seed}" in msg and "beamswarm.compare(" in msg


def test_assert_exploitability_below_is_exact():
    md = paper_model()
    eps = beamswarm.exploitability(md, "mfg", n_agents=5)
    assert_exploitability_below(md, "mfg", 5, eps * (1 + 1e-9))
    with pytest.raises(AssertionError) as info:
        assert_exploitability_below(md, "mfg", [5], eps * 0.99)
    msg = str(info.value)
    assert f"eps_N = {eps:.6g}" in msg and "no seed" in msg and "beamswarm.exploitability(model, 'mfg', n_agents=5)" in msg
    with pytest.raises(ValueError, match="eps"):
        assert_exploitability_below(md, "mfg", 5, -1.0)


def synthetic_sweep(slope, *, noise=0.0, seed=0):
    """A sweep table whose gap is exactly ``N^slope`` times a log-normal noise of sd ``noise``."""
    N = np.array([2.0, 4.0, 8.0, 16.0, 32.0])
    rng = np.random.default_rng(seed)
    gap = 3.0 * N ** slope * np.exp(noise * rng.standard_normal(N.size))
    table = pd.DataFrame({"N": N.astype(int), "gap_mean": gap, "gap_stderr": np.maximum(noise, 1e-3) * gap})
    plan = SweepPlan.make(agents=N.astype(int), replicates=50, steps=20, rng=seed, policy="mfg", batch_size=50)
    return SweepResult(table=table, plan=plan, state_names=("x1", "x2"))


def test_gap_rate_p_value_agrees_with_the_fits_own_interval():
    """At alpha = 1 - level, 'p >= alpha' must be 'the fit's slope_ci covers the order' (a second method)."""
    for seed in range(30):
        s = synthetic_sweep(-1.0, noise=0.05, seed=seed)
        fit = s.gap_fit
        for order in (-1.0, -0.97, -1.05):
            covers = fit.slope_ci[0] <= order <= fit.slope_ci[1]
            assert (gap_rate_p_value(s, order) >= 1 - fit.level) == covers, f"seed {seed}, order {order}"
    ols = fit_power_law([2, 4, 8, 16], [1.0, 0.52, 0.24, 0.13])   # unweighted: Student t, 2 dof
    t = (ols.slope + 1) / ols.slope_stderr
    assert gap_rate_p_value(ols, -1) == pytest.approx(2 * stats.t.sf(abs(t), 2))


def test_assert_gap_rate_passes_fails_and_names_the_command():
    assert_gap_rate(synthetic_sweep(-1.0, noise=0.05, seed=1), order=-1, alpha=0.01)
    with pytest.raises(AssertionError) as info:
        assert_gap_rate(synthetic_sweep(-0.5, noise=0.05, seed=1), order=-1, alpha=0.01, scenario="scenarios/paper.toml")
    msg = str(info.value)
    assert "misses order -1" in msg and "seed 1" in msg
    assert "beamswarm sweep scenarios/paper.toml --agents 2,4,8,16,32 --replicates 50 --steps 20 --seed 1" in msg
    flat = synthetic_sweep(-1.0, noise=0.05, seed=1)
    flat = dataclasses.replace(flat, table=flat.table.assign(gap_stderr=flat.table["gap_mean"]))  # unresolved
    with pytest.raises(AssertionError, match="untestable"):
        assert_gap_rate(flat, alpha=0.01)


def test_assert_gap_rate_on_a_real_sweep():
    """A small real N-sweep of the paper model: the gap falls like 1/N (the sweep resolves it)."""
    s = beamswarm.sweep(paper_model(), "mfg", n_agents=[5, 10, 20, 40], replicates=60, steps=20, rng=3)
    assert_gap_rate(s, order=-1, alpha=0.01)


# --------------------------------------------------------------------------- calibration and power
SEEDS = 200
CAL_ALPHA = 0.05
#: Rates are judged by the one-sided exact binomial test of "rate <= alpha" at this level, and
#: per-check rates by the central 99.8% interval of Binomial(SEEDS, CAL_ALPHA).
CAL_LEVEL = 0.001


@pytest.mark.parametrize("name", list(CASES))
def test_assert_consistent_rejects_at_most_alpha_over_200_seeds(comparisons, name):
    """Over 200 seeds (N = 4, R = 100, K = 20): the family rejection rate of assert_consistent
    (Holm at 0.05, via consistency_p_values) and of assert_mean_tracks_eta (Holm over the 21 save
    times) is not significantly above 0.05 (one-sided exact binomial test at 0.001; Holm is
    conservative under dependence, so no lower bound); each check's own z-test rejects at 0.05
    at a rate in the central 99.8% binomial interval [lo, hi] (calibrated both ways)."""
    base = comparisons[name]
    labels = list(consistency_p_values(base))
    family, mean_family, single = [], [], {k: [] for k in labels}
    for seed in range(1000, 1000 + SEEDS):
        c = rerun(base, seed)
        p = np.array(list(consistency_p_values(c).values()))
        if holm(p, CAL_ALPHA).any():
            family.append(seed)
        if holm([ch.p_value for ch in mean_tests(c).checks], CAL_ALPHA).any():
            mean_family.append(seed)
        for k, pk in zip(labels, p):
            if pk < CAL_ALPHA:
                single[k].append(seed)
    for what, seeds in (("assert_consistent", family), ("assert_mean_tracks_eta", mean_family)):
        r = rejection_rate(len(seeds), SEEDS, CAL_ALPHA, level=CAL_LEVEL)
        assert not r.exceeds_alpha, (f"{name} {what}: {len(seeds)}/{SEEDS} rejected at {CAL_ALPHA}, binomial "
                                     f"p = {r.p_value:.3g}; rejecting seeds {seeds}")
    lo, hi = binomial_count_interval(SEEDS, CAL_ALPHA, 1 - 2 * CAL_LEVEL)
    for k, seeds in single.items():
        assert lo <= len(seeds) <= hi, f"{name} {k}: {len(seeds)}/{SEEDS} at {CAL_ALPHA}, expected [{lo}, {hi}]: {seeds}"


def test_rerun_is_compare_with_that_seed(comparisons):
    """The calibration's shortcut (exact reference reused) gives compare()'s own checks."""
    md, pol = CASES["paper"]
    assert rerun(comparisons["paper"], 1234).checks == compare(md, pol, rng=1234, **RUN).checks


def test_a_one_percent_cost_bias_at_N20_is_rejected_with_power_099():
    """Exact cost off by 1% at N = 20 (R = 400, K = 20; at R = 50 the cost's skewness, about 1, makes
    its t-test not testable at alpha/m): the cost check alone rejects at Holm's first threshold
    alpha/m when |Z + bias/se| > z_{1 - alpha/(2m)}, so power >= P(|Z + bias/se| > z_crit) (t with
    399 dof is within 1% of normal here), asserted >= 0.99 from the run's standard error before the
    test is made."""
    alpha = 0.01
    c = compare(paper_model(), "mfg", n_agents=20, replicates=400, steps=20, rng=77)
    m = len(c.checks)
    cost = c.check("cost")
    assert cost.testable, cost.note
    shift = 0.01 * abs(cost.exact) / cost.stderr
    power = power_two_sided_z(shift, alpha / m)
    assert power >= 0.99, f"seed 77: design power {power:.4f} (bias = {shift:.2f} s.e.)"
    assert_consistent(c, alpha=alpha)
    with pytest.raises(AssertionError, match=r"cost .* reject"):
        assert_consistent(biased(c, "cost", 1.01), alpha=alpha)
    z_crit = z_quantile(1 - alpha / m)
    assert abs(biased(c, "cost", 1.01).check("cost").z) > z_crit


def test_scenario_argument_is_checked_against_the_result(comparisons):
    sc = beamswarm.load_scenario(ROOT / "scenarios" / "paper.toml")
    assert scenario_model("paper").state_names != comparisons["paper"].state_names
    with pytest.raises(ValueError, match="states"):
        reproduce_command(comparisons["paper"], scenario=sc)
