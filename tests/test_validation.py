"""Statistical validation of the Monte Carlo engine against the exact finite-N theory.

Every check compares :func:`beamswarm.engine.simulate` at ``K`` Euler steps with the exact
expectation of the *same* Euler-Maruyama estimator at the same ``K``
(:func:`beamswarm.exact.exact_cost` with ``steps=K``; the best response of the Euler scheme,
:func:`beamswarm.exact.best_response` with ``steps=K``). There is no discretization bias, so
under a correct engine every statistic below has its stated null distribution exactly
(chi-square) or up to the central limit theorem over ``R`` independent replicates (z).

Cases: the paper model under ``mfg`` and its shared-LoS variant (``D = [[sqrt .5], [0]]``,
``D0 = [[0], [sqrt .5]]``, ``shared = (False, True)``, common noise) under ``mfg-feedback``,
each at ``N`` in {2, 5, 20}, ``K = 50`` steps. Per case, nine hypotheses:

1. per-agent average cost: z-test of the replicate mean against ``J_population``;
2. agent 0's cost: z-test against ``J_agent0``;
3. ``E xbar_T``: ``R (m - mu)' Sigma^+ (m - mu) ~ chi2(rank Sigma)`` with the exact mean and
   covariance of the Gaussian empirical mean (an exact test);
4. ``N E|xbar_T - eta_T|^2``: z-test of the replicate mean of ``V = |xbar_T - eta_T|^2`` with
   its exact variance ``2 tr(Sigma^2) + 4 b'Sigma b`` (``b = E xbar_T - eta_T``);
5. ``E |theta_T|^2`` (agent average) and 6. the attenuation factor at ``T``: z-tests with the
   sample standard deviation;
7. the deviator's gain: agent 0 switches to the exact Euler best response with the same seed
   (common random numbers); the paired z-test of the gain against ``eps_N`` (Euler);
8. agent 0's cost under the best response against ``J_best``, and 9. the population cost
   with agent 0 deviating, z-tests.

Family-wise error: ``FAMILY_ALPHA = 0.01`` over all ``N_HYPOTHESES = 54`` p-values of the
default run, controlled by Bonferroni: a p-value is rejected below
``FAMILY_ALPHA / N_HYPOTHESES`` (about 1.9e-4, |z| > 3.74). So a correct engine fails this
module with probability at most 1% (for the fixed seeds: deterministically passes or not).
The ``slow`` test checks the calibration itself: over many seeds the rejection rate of the
single-test level ``ALPHA_SINGLE = 0.05`` is within a binomial bound of 0.05.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from beamswarm.engine import simulate
from beamswarm.exact import best_response, exact_cost
from beamswarm.testing import binomial_count_interval, chi2_mean_test, z_test, z_test_known_variance
from conftest import paper_model

FAMILY_ALPHA = 0.01
N_HYPOTHESES = 54
ALPHA = FAMILY_ALPHA / N_HYPOTHESES
STEPS = 50
REPLICATES = 1000
CASES = [  # (model, policy, N, seed)
    ("paper", "mfg", 2, 101), ("paper", "mfg", 5, 102), ("paper", "mfg", 20, 103),
    ("paper-shared", "mfg-feedback", 2, 201), ("paper-shared", "mfg-feedback", 5, 202),
    ("paper-shared", "mfg-feedback", 20, 203),
]
IDS = [f"{m}-{p}-N{N}" for m, p, N, _ in CASES]

MODELS = {"paper": paper_model(), "paper-shared": paper_model(shared=True)}


# --------------------------------------------------------------------------- tests of a null
# z_test (sample standard error), z_test_known_variance and the exact chi2_mean_test are the
# public ones of beamswarm.testing.


def _msg(case, what, stat, p, extra=""):
    name, pol, N, seed = case
    return (f"{what}: {name}/{pol} N={N} K={STEPS} R={REPLICATES} seed={seed}: statistic {stat:.4g}, "
            f"p = {p:.3g} < alpha = {ALPHA:.3g} (family {FAMILY_ALPHA}, Bonferroni over {N_HYPOTHESES}) {extra}")


# --------------------------------------------------------------------------- runs (cached)
@lru_cache(maxsize=None)
def _conform(case):
    name, pol, N, seed = case
    md = MODELS[name]
    res = simulate(md, pol, n_agents=N, replicates=REPLICATES, steps=STEPS, rng=seed, save_every=STEPS)
    return res, exact_cost(md, pol, n_agents=N, steps=STEPS)


@lru_cache(maxsize=None)
def _deviate(case):
    name, pol, N, seed = case
    md = MODELS[name]
    br = best_response(md, pol, n_agents=N, steps=STEPS)
    res = simulate(md, pol, n_agents=N, replicates=REPLICATES, steps=STEPS, rng=seed, save_every=STEPS,
                   deviator=br.policy)
    return res, br, exact_cost(md, pol, n_agents=N, steps=STEPS, deviator=br.policy)


# --------------------------------------------------------------------------- the hypotheses
#: The hypotheses tested per case, grouped by the test that asserts them.
GROUPS = {
    "costs": ("per-agent cost", "agent-0 cost"),
    "mean": ("E xbar_T (chi-square)", "N E|xbar_T - eta_T|^2"),
    "tracking": ("E|theta_T|^2", "attenuation at T"),
    "deviation": ("deviation gain vs eps_N", "best-response cost", "per-agent cost with a deviator"),
}


@lru_cache(maxsize=None)
def pvalues(case):
    """Every p-value of one case: ``{hypothesis: (statistic, p, detail)}``."""
    res, ex = _conform(case)
    dev, br, ex_dev = _deviate(case)
    N = case[2]
    out = {}
    z, p = z_test(res.cost, ex.J_population)
    out["per-agent cost"] = (z, p, f"MC {res.cost_mean:.6g} vs exact {ex.J_population:.6g}")
    z, p = z_test(res.cost_agent0, ex.J_agent0)
    out["agent-0 cost"] = (z, p, f"MC {res.cost_agent0_mean:.6g} vs exact {ex.J_agent0:.6g}")
    chi, p = chi2_mean_test(res.mean_T, ex.mean[-1], ex.mean_cov[-1])
    out["E xbar_T (chi-square)"] = (chi, p, "")
    b = ex.mean[-1] - ex.eta[-1]
    Sig = ex.mean_cov[-1]
    V = np.sum((res.mean_T - ex.eta[-1]) ** 2, axis=1)
    var_V = 2.0 * np.sum(Sig * Sig) + 4.0 * b @ Sig @ b
    z, p = z_test_known_variance(V, ex.mean_error[-1], var_V)
    out["N E|xbar_T - eta_T|^2"] = (z, p, f"MC {N * V.mean():.5g} vs exact {N * ex.mean_error[-1]:.5g}")
    z, p = z_test(res.theta_sq_paths[:, -1], ex.theta_msq[-1])
    out["E|theta_T|^2"] = (z, p, "")
    z, p = z_test(res.power_paths[:, -1], ex.attenuation[-1])
    out["attenuation at T"] = (z, p, "")
    gain = res.cost_agent0 - dev.cost_agent0  # same seed: common random numbers
    z, p = z_test(gain, br.epsilon)
    out["deviation gain vs eps_N"] = (z, p, f"MC {gain.mean():.5g} vs exact {br.epsilon:.5g}")
    z, p = z_test(dev.cost_agent0, br.J_best)
    out["best-response cost"] = (z, p, "")
    z, p = z_test(dev.cost, ex_dev.J_population)
    out["per-agent cost with a deviator"] = (z, p, "")
    return out


def assert_group(case, group):
    got = pvalues(case)
    for what in GROUPS[group]:
        stat, p, detail = got[what]
        assert p >= ALPHA, _msg(case, what, stat, p, detail)


# --------------------------------------------------------------------------- the suite
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_costs_match_exact_euler_expectation(case):
    assert_group(case, "costs")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_empirical_mean_matches_exact_law(case):
    assert_group(case, "mean")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_tracking_error_and_power_match_exact(case):
    res, ex = _conform(case)
    assert res.save_times[-1] == pytest.approx(ex.times[-1]), f"seed={case[3]}: saved at {res.save_times[-1]}"
    assert_group(case, "tracking")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_deviation_gain_matches_exact_exploitability(case):
    assert_group(case, "deviation")


def test_bonferroni_count_is_the_number_of_pvalues_computed():
    """Bonferroni is only as good as its count: N_HYPOTHESES must be the p-values actually
    computed over all cases, and every one of them must be asserted by some test."""
    computed = [what for case in CASES for what in pvalues(case)]
    assert len(computed) == N_HYPOTHESES, f"{len(computed)} p-values computed, Bonferroni divides by {N_HYPOTHESES}"
    asserted = [what for names in GROUPS.values() for what in names]
    assert len(asserted) == len(set(asserted)), f"a hypothesis is asserted twice: {asserted}"
    for case in CASES:
        assert set(pvalues(case)) == set(asserted), f"case {case}: computed {sorted(pvalues(case))}, asserted {asserted}"


def test_the_suite_has_power_against_a_discretization_bias():
    """The same z-statistic against the continuous-time cost (biased by O(dt)) must reject."""
    case = CASES[1]
    res, _ = _conform(case)
    md = MODELS[case[0]]
    cont = exact_cost(md, case[1], n_agents=case[2]).J_population
    z, p = z_test(res.cost, cont)
    assert p < 1e-12, f"seed={case[3]}: z = {z:.3g} against the continuous cost should be far out"


# --------------------------------------------------------------------------- calibration
@pytest.mark.slow
def test_rejection_rate_is_alpha_over_many_seeds():
    """Over ``SEEDS`` independent seeds, the single-test level ``ALPHA_SINGLE`` tests reject at
    a rate whose count lies in the central 99.8% binomial interval (for each of the two tests:
    the exact chi-square of ``E xbar_T``, and the z-test of the per-agent cost)."""
    ALPHA_SINGLE, SEEDS = 0.05, 400
    md = MODELS["paper-shared"]
    N, K, R = 5, 20, 400
    ex = exact_cost(md, "mfg-feedback", n_agents=N, steps=K)
    rejections = {"mean": [], "cost": []}
    for seed in range(10_000, 10_000 + SEEDS):
        res = simulate(md, "mfg-feedback", n_agents=N, replicates=R, steps=K, rng=seed, save_every=K)
        if chi2_mean_test(res.mean_T, ex.mean[-1], ex.mean_cov[-1])[1] < ALPHA_SINGLE:
            rejections["mean"].append(seed)
        if z_test(res.cost, ex.J_population)[1] < ALPHA_SINGLE:
            rejections["cost"].append(seed)
    lo, hi = binomial_count_interval(SEEDS, ALPHA_SINGLE, 0.998)
    for what, seeds in rejections.items():
        assert lo <= len(seeds) <= hi, (
            f"{what}: {len(seeds)} of {SEEDS} seeds rejected at alpha={ALPHA_SINGLE}, "
            f"expected in [{lo}, {hi}]; rejecting seeds {seeds}"
        )
