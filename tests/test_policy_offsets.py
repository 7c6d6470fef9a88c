"""The offset error of the deterministic-offset policies, checked against Monte Carlo, against
the continuous-time moments (first order in dt) and in the case without common noise."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from beamswarm import build_policy, simulate
from beamswarm.errors import ModelError
from beamswarm.exact import exact_cost, offset_error
from conftest import paper_model, scenario_model


@pytest.mark.parametrize("policy", ["mfg", "mfc"])
def test_terminal_mean_square_matches_monte_carlo(policy):
    """``E|L_T (xbar^{-0}_T - eta_T)|^2`` against the engine's final states, a z-test at alpha.

    Per replicate the value is the average over agents k of ``|L_T (xbar^{-k}_T - eta_T)|^2``
    (exchangeable, so each has the expectation of agent 0's); agents of one replicate share the
    LoS, so the standard error comes from replicates only. The Euler moments at the same K
    are the exact expectation of the Monte Carlo estimator (no dt bias). azel has no terminal
    herding cost, so ``K_T = 0``; a terminal ``Qbar_T`` on the pointing makes ``L_T`` nonzero.
    """
    alpha, seed, N, R, K = 1e-3, 20240917, 4, 2000, 20
    model = dataclasses.replace(scenario_model("azel"), Qbar_T=np.diag([2.0, 2.0, 0.0, 0.0]))
    ex = exact_cost(model, policy, n_agents=N, steps=K)
    err = offset_error(model, ex)
    assert err.policy == policy and err.measured == f"{policy}-feedback"
    res = simulate(model, policy, n_agents=N, replicates=R, steps=K, rng=seed, return_final_states=True)
    x = res.final_states                                          # (R, N, n)
    others = (x.sum(axis=1, keepdims=True) - x) / (N - 1)         # xbar^{-k}_T
    _, L, _ = build_policy(model, f"{policy}-feedback").sample([model.T])
    e = (others - ex.eta[-1]) @ L[0].T                            # (R, N, m)
    v = np.mean(np.sum(e ** 2, axis=-1), axis=1)
    mc, se = v.mean(), v.std(ddof=1) / math.sqrt(R)
    z = (mc - err.mean_square[-1]) / se
    z_crit = stats.norm.ppf(1.0 - alpha / 2)
    assert abs(z) <= z_crit, (f"{policy}: MC {mc:.5g} +- {se:.2g} vs exact {err.mean_square[-1]:.5g}, z = {z:.2f} "
                              f"> {z_crit:.2f} (alpha {alpha}, seed {seed}, N={N}, R={R}, K={K})")
    assert err.mean_square[-1] > 10 * se   # the check has power: the error is far from zero


def test_euler_rms_converges_to_continuous_at_first_order():
    model = scenario_model("azel")
    cont = offset_error(model, exact_cost(model, "mfg", n_agents=6, times=np.linspace(0.0, model.T, 401))).rms
    errs = [abs(offset_error(model, exact_cost(model, "mfg", n_agents=6, steps=k)).rms - cont) for k in (50, 100, 200)]
    rates = [errs[i] / errs[i + 1] for i in range(2)]
    assert all(1.6 < r < 2.4 for r in rates), (errs, rates)


def test_mean_square_is_the_gaussian_moment_formula():
    # E|L(xbar - eta)|^2 = |L d|^2 + tr(L S L') by Monte Carlo over the Gaussian law at one time
    model = scenario_model("azel")
    ex = exact_cost(model, "mfg", n_agents=5, steps=10)
    err = offset_error(model, ex)
    n, k = model.n, 6
    _, L, _ = build_policy(model, "mfg-feedback").sample(ex.times[k:k + 1])
    rng = np.random.default_rng(7)
    xbar = rng.multivariate_normal(ex.xi_mean[k, n:], ex.xi_cov[k, n:, n:], size=400_000)
    msq = np.mean(np.sum(((xbar - ex.eta[k]) @ L[0].T) ** 2, axis=1))
    assert msq == pytest.approx(err.mean_square[k], rel=2e-2)
    assert err.rms == pytest.approx(math.sqrt(np.trapezoid(err.mean_square, ex.times) / model.T), rel=1e-14)
    K, _, _ = build_policy(model, "mfg").sample(ex.times)
    assert err.state_gain == pytest.approx(np.mean([np.linalg.svd(a, compute_uv=False)[0] for a in K]), rel=1e-12)


def test_without_common_noise_the_error_vanishes_at_infinite_n():
    own = offset_error(paper_model(), exact_cost(paper_model(), "mfg", n_agents=math.inf, steps=50))
    shared = offset_error(scenario_model("azel"), exact_cost(scenario_model("azel"), "mfg", n_agents=math.inf,
                                                             steps=50))
    assert own.rms < 1e-9 * own.mean_gain * 40.0      # x0 ~ 40: the error is zero up to rounding
    assert shared.rms > 1e-3


def test_refuses_measured_mean_policies_and_deviators():
    model = scenario_model("azel")
    with pytest.raises(ModelError, match="offset_error"):
        offset_error(model, exact_cost(model, "mfg-feedback", n_agents=3, steps=5))
    with pytest.raises(ModelError, match="deviator"):
        offset_error(model, exact_cost(model, "mfg", n_agents=3, steps=5, deviator="mfc"))
