"""The optical link metrics (beamswarm.link): exact Gaussian values and Monte Carlo estimates.

Every exact metric is checked against an independent method: closed forms (noncentral
chi-square, normal tails, exponential), numerical integration of the Gaussian density with
scipy.integrate (its own error estimate is part of the tolerance), and tensor Gauss-Hermite
quadrature (the tolerance is the change from n to 2n nodes). Monte Carlo from the engine is a
hypothesis test with a stated alpha (Bonferroni over the quantities tested) and a bound from
the per-replicate standard error; the seed is in every failure message.
"""

import math

import numpy as np
import pytest
from scipy import integrate, stats

from beamswarm import load_scenario
from beamswarm.engine import simulate
from beamswarm.errors import ModelError
from beamswarm.exact import exact_cost
from beamswarm.exact.quadratic_forms import gaussian_quadratic_tail
from beamswarm import link
from beamswarm.link import (LINK_PATHS, LINK_QUANTITIES, STUDY_QUANTITIES, Estimate, exact_link_paths,
                            exact_link_values, exact_outage, link_metrics, link_study, mean_estimate,
                            mean_path_estimate, mean_power_factor, monte_carlo_link_paths, monte_carlo_link_values,
                            outage_probability, outage_threshold, power_factor, quadratic_tail, rms_estimate,
                            rms_path_estimate, theta_law, time_average)
from beamswarm.stats import two_sided_test

from conftest import ROOT, paper_model

# ------------------------------------------------------------------ the Gaussian quadratic tail (Imhof)
# exact.quadratic_forms is the law behind the outage for p > 1; its closed-form anchors live here.
ROUND = 8 * np.finfo(float).eps


def _close(res, expected):
    assert res.success, res.message
    assert abs(res.probability - expected) <= res.abserr + ROUND, (
        f"P = {res.probability!r}, expected {expected!r}, |diff| = {abs(res.probability - expected):.3g}, "
        f"quad error estimate {res.abserr:.3g}"
    )


# ------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("s, c", [(1.0, 2.0), (0.3, 0.05), (2.0, 30.0), (1e-3, 1e-6), (5.0, 0.01)])
def test_central_isotropic_2d_is_exponential(s, c):
    # |theta|^2 / s^2 ~ chi^2_2, whose tail is exp(-x/2)
    _close(gaussian_quadratic_tail([0.0, 0.0], s * s * np.eye(2), c), np.exp(-c / (2.0 * s * s)))


@pytest.mark.parametrize("p", [1, 2, 3, 4])
@pytest.mark.parametrize("s, c, norm_mu", [(1.0, 2.0, 0.7), (0.3, 0.5, 0.4), (2.0, 30.0, 3.0), (1.0, 80.0, 10.0)])
def test_noncentral_isotropic_is_ncx2(p, s, c, norm_mu):
    rng = np.random.default_rng(7)
    direction = rng.standard_normal(p)
    mu = norm_mu * direction / np.linalg.norm(direction)
    expected = stats.ncx2.sf(c / s ** 2, df=p, nc=norm_mu ** 2 / s ** 2)
    _close(gaussian_quadratic_tail(mu, s * s * np.eye(p), c), expected)


def test_rotated_isotropic_covariance_is_ncx2():
    # a covariance s^2 I written in a rotated basis has the same law
    a = 0.6
    Rm = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    S = Rm @ (0.49 * np.eye(2)) @ Rm.T
    _close(gaussian_quadratic_tail([0.5, -0.9], S, 1.3), stats.ncx2.sf(1.3 / 0.49, 2, (0.25 + 0.81) / 0.49))


@pytest.mark.parametrize("mu, s, c", [(0.0, 1.0, 1.0), (0.8, 0.5, 0.3), (-2.0, 0.7, 6.0)])
def test_one_dimension_is_two_normal_tails(mu, s, c):
    r = np.sqrt(c)
    expected = stats.norm.sf((r - mu) / s) + stats.norm.cdf((-r - mu) / s)
    _close(gaussian_quadratic_tail([mu], [[s * s]], c), expected)


def test_singular_covariance_keeps_the_deterministic_part():
    # theta = (m1 + s z, m2): |theta|^2 > c  <=>  (m1 + s z)^2 > c - m2^2
    m1, m2, s, c = 0.3, 0.4, 0.5, 0.6
    r = np.sqrt(c - m2 ** 2)
    res = gaussian_quadratic_tail([m1, m2], [[s * s, 0.0], [0.0, 0.0]], c)
    _close(res, stats.norm.sf((r - m1) / s) + stats.norm.cdf((-r - m1) / s))
    assert res.offset == pytest.approx(m2 ** 2)


def test_degenerate_cases_are_exact():
    assert gaussian_quadratic_tail([1.0, 1.0], np.zeros((2, 2)), 1.5).probability == 1.0
    assert gaussian_quadratic_tail([1.0, 1.0], np.zeros((2, 2)), 2.5).probability == 0.0
    assert gaussian_quadratic_tail([0.0, 0.0], np.eye(2), 0.0).probability == 1.0
    assert gaussian_quadratic_tail([0.0, 0.0], np.eye(2), -1.0).probability == 1.0


@pytest.mark.parametrize("mu, S, c", [
    ([0.3, -0.2], [[0.05, 0.02], [0.02, 0.01]], 0.2),
    ([1.5, -1.0], [[0.25, 0.05], [0.05, 0.04]], 3.0),
])
def test_anisotropic_matches_integral_over_the_disc(mu, S, c):
    # second method: 1 - integral of the N(mu, S) density over |theta|^2 <= c, in polar coordinates
    mu, S = np.asarray(mu), np.asarray(S)
    Si = np.linalg.inv(S)
    norm = 2.0 * np.pi * np.sqrt(np.linalg.det(S))

    def density_r(r, t):
        d = np.array([r * np.cos(t), r * np.sin(t)]) - mu
        return r * np.exp(-0.5 * d @ Si @ d) / norm

    inside, err = integrate.dblquad(density_r, 0.0, 2.0 * np.pi, 0.0, np.sqrt(c), epsabs=1e-13, epsrel=1e-13)
    res = gaussian_quadratic_tail(mu, S, c)
    assert res.success, res.message
    assert abs(res.probability - (1.0 - inside)) <= res.abserr + err + ROUND


def test_bad_covariance_is_refused():
    with pytest.raises(ModelError, match="semidefinite"):
        gaussian_quadratic_tail([0.0, 0.0], [[1.0, 0.0], [0.0, -1.0]], 1.0)
    with pytest.raises(ModelError, match="shape"):
        gaussian_quadratic_tail([0.0, 0.0], np.eye(3), 1.0)
    with pytest.raises(ModelError, match="symmetric"):
        gaussian_quadratic_tail([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]], 1.0)




# ------------------------------------------------------------------ power factor
def test_power_factor_of_samples_and_threshold():
    th = np.array([[0.0, 0.0], [1.0, 0.5], [3.0, -4.0]])
    np.testing.assert_allclose(power_factor(th, 2.0), np.exp(-np.array([0.0, 1.25, 25.0]) / 2.0), rtol=ROUND, atol=0)
    for div, tau in ((1.0, 0.5), (2.5, 0.01), (0.1, 0.999)):
        c = outage_threshold(div, tau)
        assert math.exp(-2.0 * c / div ** 2) == pytest.approx(tau, rel=4 * ROUND)
    with pytest.raises(ModelError, match="divergence"):
        power_factor(th, 0.0)
    for bad in (0.0, 1.0, 1.5, -0.1):
        with pytest.raises(ModelError, match="tau"):
            outage_threshold(1.0, bad)


def _gauss_hermite(f, mu, S, nodes):
    """``E f(theta)`` for ``theta ~ N(mu, S)`` by tensor Gauss-Hermite quadrature in ``p`` dimensions."""
    mu, S = np.asarray(mu, float), np.asarray(S, float)
    p = mu.size
    x, w = np.polynomial.hermite_e.hermegauss(nodes)
    w = w / math.sqrt(2.0 * math.pi)
    Z = np.stack([g.ravel() for g in np.meshgrid(*([x] * p), indexing="ij")])
    W = np.prod(np.stack([g.ravel() for g in np.meshgrid(*([w] * p), indexing="ij")]), axis=0)
    return float(np.sum(W * f(mu[:, None] + np.linalg.cholesky(S) @ Z)))


@pytest.mark.parametrize("mu, S, div", [
    ([0.4], [[0.3]], 1.0),
    ([0.3, -0.2], [[0.05, 0.02], [0.02, 0.01]], 0.5),
    ([1.5, -1.0], [[0.25, 0.05], [0.05, 0.04]], 2.0),
    ([0.2, -0.4, 0.1], [[0.09, 0.01, 0.0], [0.01, 0.04, 0.005], [0.0, 0.005, 0.02]], 1.0),
])
def test_mean_power_factor_matches_gauss_hermite(mu, S, div):
    # second method: quadrature of exp(-2|theta|^2/div^2) against the density; error = change from n to 2n nodes
    f = lambda th: np.exp(-2.0 * np.sum(th ** 2, axis=0) / div ** 2)  # noqa: E731
    nodes = 40 if len(mu) < 3 else 30
    coarse, fine = _gauss_hermite(f, mu, S, nodes), _gauss_hermite(f, mu, S, 2 * nodes)
    got = mean_power_factor(mu, S, div)
    assert abs(got - fine) <= abs(fine - coarse) + 1e-13, (got, fine, coarse)


def test_mean_power_factor_matches_density_integral_and_stacks():
    mu, S, div = np.array([0.3, -0.2]), np.array([[0.05, 0.02], [0.02, 0.01]]), 0.5
    Si, norm = np.linalg.inv(S), 2.0 * np.pi * math.sqrt(np.linalg.det(S))

    def integrand(y, x):
        d = np.array([x, y]) - mu
        return math.exp(-2.0 * (x * x + y * y) / div ** 2 - 0.5 * d @ Si @ d) / norm

    ref, err = integrate.dblquad(integrand, -3.0, 3.0, -3.0, 3.0, epsabs=1e-12, epsrel=1e-12)
    # the box [-3, 3]^2 holds all but exp(-1/2 * 3.5^2 / 0.06) of the mass; that is far below 1e-12
    assert abs(mean_power_factor(mu, S, div) - ref) <= err + 1e-12
    stack = mean_power_factor(np.stack([mu, 2 * mu]), np.stack([S, 0.5 * S]), div)
    assert stack.shape == (2,)
    assert stack[1] == pytest.approx(mean_power_factor(2 * mu, 0.5 * S, div), rel=ROUND)
    with pytest.raises(ModelError, match="shape"):
        mean_power_factor(mu, np.eye(3), div)


# ------------------------------------------------------------------ outage probability
@pytest.mark.parametrize("m, s2, div, tau", [(0.3, 0.2, 1.0, 0.5), (-1.2, 0.05, 1.0, 0.2), (0.0, 4.0, 2.0, 0.9),
                                             (3.0, 0.5, 1.0, 0.01), (0.1, 1e-4, 1.0, 0.999)])
def test_outage_p1_closed_form_against_integral_and_imhof(m, s2, div, tau):
    res = outage_probability([m], [[s2]], divergence=div, tau=tau)
    assert res.method == "normal" and res.success
    c = outage_threshold(div, tau)
    r, s = math.sqrt(c), math.sqrt(s2)
    inside, err = integrate.quad(lambda x: stats.norm.pdf(x, m, s), -r, r, epsabs=1e-14, epsrel=1e-13,
                                 points=[m] if -r < m < r else None)
    assert abs(res.probability - (1.0 - inside)) <= err + res.abserr + ROUND, (res.probability, 1.0 - inside, err)
    im = gaussian_quadratic_tail([m], [[s2]], c)
    assert im.success, im.message
    assert abs(res.probability - im.probability) <= im.abserr + res.abserr + ROUND


def test_outage_p1_degenerate_variance_is_deterministic():
    assert outage_probability([0.9], [[0.0]], divergence=1.0, tau=0.5).probability == 1.0   # 0.81 > 0.347
    assert outage_probability([0.1], [[0.0]], divergence=1.0, tau=0.5).probability == 0.0
    with pytest.raises(ModelError, match="semidefinite"):
        outage_probability([0.1], [[-1.0]], divergence=1.0, tau=0.5)


def test_outage_p3_anisotropic_matches_conditional_integral():
    # second method: P(|theta|^2 <= c) = int_{|t|^2 <= c} f_12(t) P(theta_3^2 <= c - |t|^2 | t) dt over a disc,
    # with the conditional normal law of theta_3 given (theta_1, theta_2): no chi-square theory at all
    mu = np.array([0.2, -0.4, 0.1])
    S = np.array([[0.09, 0.01, 0.0], [0.01, 0.04, 0.005], [0.0, 0.005, 0.02]])
    div, tau = 1.0, 0.6
    c = outage_threshold(div, tau)
    S12, S22i = S[2, :2], np.linalg.inv(S[:2, :2])
    s3 = math.sqrt(S[2, 2] - S12 @ S22i @ S12)
    norm = 2.0 * np.pi * math.sqrt(np.linalg.det(S[:2, :2]))

    def integrand(r, phi):
        t = np.array([r * math.cos(phi), r * math.sin(phi)])
        d = t - mu[:2]
        m3 = mu[2] + S12 @ S22i @ d
        h = math.sqrt(max(c - r * r, 0.0))
        inner = stats.norm.cdf((h - m3) / s3) - stats.norm.cdf((-h - m3) / s3)
        return r * math.exp(-0.5 * d @ S22i @ d) / norm * inner

    inside, err = integrate.dblquad(integrand, 0.0, 2.0 * np.pi, 0.0, math.sqrt(c), epsabs=1e-11, epsrel=1e-11)
    res = outage_probability(mu, S, divergence=div, tau=tau)
    assert res.method == "imhof" and res.success, res.message
    assert abs(res.probability - (1.0 - inside)) <= res.abserr + err + 1e-12, (res.probability, 1.0 - inside, err)


def test_quadratic_tail_p2_isotropic_is_ncx2():
    res = quadratic_tail([0.5, -0.9], 0.49 * np.eye(2), 1.3)
    assert res.method == "imhof"
    _close(res, stats.ncx2.sf(1.3 / 0.49, 2, (0.25 + 0.81) / 0.49))


# ------------------------------------------------------------------ the law of theta from exact moments
def _azel():
    return load_scenario(ROOT / "scenarios" / "azel.toml").model


def test_theta_law_reproduces_exact_moments():
    # the Gaussian law gives back exact_cost's E|theta|^2 and (by an in-test formula) its attenuation
    model = _azel()
    ex = exact_cost(model, "mfg", n_agents=7, steps=15)
    law = theta_law(model, ex)
    assert law.weight_agent0 == pytest.approx(1 / 7) and law.p == 2 and law.exchangeable()
    np.testing.assert_allclose(law.msq, ex.theta_msq, rtol=1e-12, atol=0)
    np.testing.assert_allclose(law.mean, ex.theta_mean, rtol=1e-12, atol=1e-14)
    a = 2.0 / model.divergence ** 2
    att = np.zeros(ex.times.size)
    for k in range(ex.times.size):
        for w, mu, S in law.components(k):
            M = np.eye(mu.size) + 2.0 * a * S
            att[k] += w * np.linalg.det(M) ** -0.5 * np.exp(-a * mu @ np.linalg.solve(M, mu))
    np.testing.assert_allclose(att, ex.attenuation, rtol=1e-12, atol=0)


def test_theta_law_with_deviator_is_a_mixture():
    model = _azel()
    ex = exact_cost(model, "mfg", n_agents=4, deviator="mfc", steps=15)
    law = theta_law(model, ex)
    assert not law.exchangeable() and law.deviator is not None
    np.testing.assert_allclose(law.msq_agent0, ex.theta_msq_agent0, rtol=1e-12, atol=0)
    np.testing.assert_allclose(law.mean_agent0, ex.theta_mean_agent0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(mean_power_factor(law.mean_agent0, law.cov_agent0, model.divergence),
                               ex.attenuation_agent0, rtol=1e-12, atol=0)
    # the mixture's second moment: tr Cov + |E theta|^2 = E|theta|^2
    np.testing.assert_allclose(np.trace(law.cov, axis1=1, axis2=2) + np.sum(law.mean ** 2, axis=1), law.msq,
                               rtol=1e-12, atol=0)
    out = exact_outage(law, divergence=model.divergence, tau=0.7)
    (w0, m0, S0), (w1, m1, S1) = law.components(-1)
    p0 = outage_probability(m0, S0, divergence=model.divergence, tau=0.7)
    p1 = outage_probability(m1, S1, divergence=model.divergence, tau=0.7)
    assert out.success and out.probability_agent0 == p0.probability
    assert out.probability == pytest.approx(w0 * p0.probability + w1 * p1.probability, rel=ROUND)
    assert p0.probability != pytest.approx(p1.probability, rel=1e-6)


def test_theta_law_at_infinite_n_has_no_agent0_weight():
    model = _azel()
    law = theta_law(model, exact_cost(model, "mfg", n_agents=math.inf, steps=5))
    assert law.weight_agent0 == 0.0
    np.testing.assert_allclose(law.msq, law.msq_agent0, rtol=1e-12)


# ------------------------------------------------------------------ link metrics over time
def test_link_metrics_over_time_and_time_averages():
    model = load_scenario(ROOT / "scenarios" / "scalar.toml").model
    ex = exact_cost(model, "mfg", n_agents=6, steps=20)
    lm = link_metrics(model, ex, tau=0.5)
    assert lm.success and lm.outage_method == "normal"
    law = theta_law(model, ex)
    for i in (0, 7, 20):
        assert lm.outage[i] == exact_outage(law, divergence=model.divergence, tau=0.5, index=i).probability
    t = ex.times
    assert lm.time_average("outage") == pytest.approx(np.trapezoid(lm.outage, t) / model.T, rel=ROUND)
    assert lm.time_average("rms") == pytest.approx(math.sqrt(np.trapezoid(ex.theta_msq, t) / model.T), rel=ROUND)
    assert lm.time_average("power") == pytest.approx(np.trapezoid(ex.attenuation, t) / model.T, rel=ROUND)
    np.testing.assert_allclose(lm.rms, np.sqrt(ex.theta_msq), rtol=0, atol=0)
    # the trapezoid rule is exact for affine integrands
    assert time_average(t, 3.0 * t + 1.0) == pytest.approx(1.5 * model.T + 1.0, rel=4 * ROUND)
    values, out = exact_link_values(model, ex, tau=0.5)
    assert values["outage_T"] == lm.outage[-1] and values["power_avg"] == lm.time_average("power")
    assert values["rms_avg"] == lm.time_average("rms")
    df = lm.to_pandas()
    from beamswarm.tables import LONG_COLUMNS

    assert tuple(df.columns) == LONG_COLUMNS
    assert set(df["quantity"]) == {"theta_msq", "theta_msq_agent0", "power", "power_agent0", "outage",
                                   "outage_agent0"}
    with pytest.raises(ValueError, match="quantity"):
        lm.time_average("cost")


def test_link_metrics_imhof_path():
    model = _azel()
    lm = link_metrics(model, exact_cost(model, "mfg", n_agents=5, steps=4), tau=0.5)
    assert lm.success and lm.outage_method == "imhof" and np.all(lm.outage_abserr < 1e-10)
    assert np.all((lm.outage >= 0) & (lm.outage <= 1))


# ------------------------------------------------------------------ estimates with standard errors
def test_mean_estimate_and_difference():
    rng = np.random.default_rng(3)
    v = rng.normal(size=50)
    w = v + 0.1 * rng.normal(size=50)
    e, f = mean_estimate(v), mean_estimate(w)
    assert e.value == pytest.approx(np.mean(v)) and e.replicates == 50
    assert e.stderr == pytest.approx(np.std(v, ddof=1) / math.sqrt(50), rel=1e-12)
    d = e - f
    assert d.value == pytest.approx(np.mean(v - w), abs=1e-15)
    assert d.stderr == pytest.approx(np.std(v - w, ddof=1) / math.sqrt(50), rel=1e-12)
    assert d.stderr < 0.2 * e.stderr    # common noise cancels
    assert math.isnan(mean_estimate([1.0]).stderr)
    with pytest.raises(ValueError, match="replicates"):
        e - mean_estimate(v[:10])


def test_rms_estimate_is_the_delta_method():
    m = np.array([0.5, 1.5, 1.0, 2.0, 0.8])
    e = rms_estimate(m)
    assert e.value == pytest.approx(math.sqrt(m.mean()), rel=ROUND)
    assert e.stderr == pytest.approx(mean_estimate(m).stderr / (2.0 * math.sqrt(m.mean())), rel=1e-12)
    assert rms_estimate(np.zeros(4)).stderr == 0.0


def test_the_one_z_and_p_function():
    """beamswarm.stats.two_sided_test is the one z (or t) statistic and p-value of the project."""
    e = mean_estimate([1.0, 2.0, 3.0, 4.0])
    z, p = two_sided_test(e.value, e.stderr, 2.0)
    assert z == pytest.approx(0.5 / e.stderr, rel=ROUND) and p == pytest.approx(2 * stats.norm.sf(abs(z)), rel=1e-12)
    assert all(math.isnan(v) for v in two_sided_test(1.0, 0.0, 0.0))
    assert two_sided_test(0.0, 1.0, 0.0)[1] == 1.0
    assert two_sided_test(-1.959963984540054, 1.0, 0.0)[1] == pytest.approx(0.05, rel=1e-12)
    assert two_sided_test(2.0, 1.0, 0.0, dof=4)[1] == pytest.approx(2 * stats.t.sf(2.0, 4), rel=1e-12)
    assert isinstance(Estimate(1.0, np.zeros(3)).stderr, float)


# ------------------------------------------------------------------ Monte Carlo from the engine
@pytest.mark.parametrize("scenario, tau, method", [("azel", 0.85, "imhof"), ("scalar", 0.5, "normal")])
def test_monte_carlo_link_values_match_exact(scenario, tau, method):
    """Every link quantity within a Bonferroni z-bound of its exact Euler value.

    The outage probability is near 1/2 at these thresholds, where the per-replicate fractions
    are close to normal; the exact values are those of the same Euler scheme (no dt bias).
    """
    alpha, seed, N, R, K = 0.01, 20240611, 10, 200, 20
    model = load_scenario(ROOT / "scenarios" / f"{scenario}.toml").model
    res = simulate(model, "mfg", n_agents=N, replicates=R, steps=K, rng=seed, save_every=1,
                   return_final_states=True)
    values, outage = exact_link_values(model, exact_cost(model, "mfg", n_agents=N, steps=K), tau=tau)
    assert outage.method == method and 0.1 < values["outage_T"] < 0.9
    mc = monte_carlo_link_values(model, res, tau=tau)
    assert set(mc) == set(values) == set(LINK_QUANTITIES)
    z_crit = stats.norm.ppf(1.0 - alpha / (2 * len(LINK_QUANTITIES)))
    for q in LINK_QUANTITIES:
        z, _ = two_sided_test(mc[q].value, mc[q].stderr, values[q])
        assert abs(z) <= z_crit, (
            f"{scenario} {q}: MC {mc[q].value:.5g} +- {mc[q].stderr:.2g} vs exact {values[q]:.5g}, z = {z:.2f} > "
            f"{z_crit:.2f} (alpha {alpha} Bonferroni over {len(LINK_QUANTITIES)}, seed {seed}, N={N}, R={R}, K={K})")


def test_path_estimates_are_the_scalar_estimates_at_each_time():
    rng = np.random.default_rng(11)
    v = rng.gamma(2.0, size=(30, 5))
    w = v + 0.1 * rng.normal(size=(30, 5))
    for path, scalar in ((mean_path_estimate, mean_estimate), (rms_path_estimate, rms_estimate)):
        e, d = path(v), path(v) - path(w)
        for s in range(5):
            es, ds = scalar(v[:, s]), scalar(v[:, s]) - scalar(w[:, s])
            assert e.value[s] == pytest.approx(es.value, rel=1e-14)
            assert e.stderr[s] == pytest.approx(es.stderr, rel=1e-12)
            assert d.stderr[s] == pytest.approx(ds.stderr, rel=1e-12)
    assert np.all(rms_path_estimate(np.zeros((4, 3))).stderr == 0.0)
    assert np.all(np.isnan(mean_path_estimate(v[:1]).stderr))
    with pytest.raises(ValueError, match="replicates"):
        mean_path_estimate(v) - mean_path_estimate(v[:10])


def test_link_paths_end_at_the_terminal_values():
    model = _azel()
    res = simulate(model, "mfg", n_agents=4, replicates=12, steps=8, rng=5, save_every=1, return_final_states=True)
    paths, values = monte_carlo_link_paths(res), monte_carlo_link_values(model, res, tau=0.5)
    assert set(paths) == set(LINK_PATHS)
    for kind, q in (("power", "power_T"), ("rms", "rms_T")):
        assert paths[kind].value.shape == res.save_times.shape
        assert paths[kind].value[-1] == pytest.approx(values[q].value, rel=1e-14)
        assert paths[kind].stderr[-1] == pytest.approx(values[q].stderr, rel=1e-12)
    ex = exact_cost(model, "mfg", n_agents=4, steps=8)
    exact = exact_link_paths(ex)
    np.testing.assert_allclose(exact["rms"] ** 2, ex.theta_msq, rtol=1e-14)
    np.testing.assert_array_equal(exact["power"], ex.attenuation)


def test_link_study_pairs_joint_test_and_verdicts():
    """The pair rows are the differences of the policy rows, the common random numbers hold, every
    row is a Check of one Holm joint test at alpha (it passes at this seed; the table's status
    is the joint test's), verdicts follow the signs."""
    alpha, seed = 0.01, 8
    model = _azel()
    study = link_study(model, ("mfg", "mfg-feedback"), n_agents=4, replicates=30, steps=10, rng=seed, tau=0.8,
                       exploitability="none")
    assert study.pairs() == [("mfg", "mfg-feedback")] and study.common_numbers and not study.eps_N
    df = study.table(alpha)
    rows = df.set_index(["policy", "quantity"])
    for q in STUDY_QUANTITIES:
        d = rows.loc[("mfg - mfg-feedback", q)]
        assert d.exact == pytest.approx(rows.loc[("mfg", q)].exact - rows.loc[("mfg-feedback", q)].exact, abs=1e-15)
    joint = study.joint_test(alpha)
    assert len(joint.checks) == 3 * len(STUDY_QUANTITIES) and joint.correction == "holm"
    assert list(df["status"]) == [c.status for c in joint.checks]
    assert set(df["status"]) <= {"pass", "reject", "not-testable"}
    assert joint.consistent, joint.summary() + f" (alpha {alpha}, seed {seed})"
    methods = {(c.component, c.quantity): c.method for c in joint.checks}
    assert methods[("mfg", "power_T")] == "z, exact variance"
    assert methods[("mfg", "rms_T")] == "z, exact variance (of the mean square)"
    assert methods[("mfg - mfg-feedback", "cost")].startswith("t, 29 dof")
    for v in study.pair_verdicts("mfg", "mfg-feedback"):
        d = rows.loc[("mfg - mfg-feedback", v.quantity)]
        assert v.mc.value == pytest.approx(d.mc, rel=1e-12) and v.exact == d.exact
        if v.quantity in ("cost", "rms_T", "outage_T") and v.exact != 0.0:
            assert v.worse == (v.exact > 0)
    with pytest.raises(ValueError, match="threshold"):
        link_study(model, ("mfg",), n_agents=2, replicates=2, steps=2, rng=0, tau=1.5)
    with pytest.raises(ValueError, match="unknown"):
        link_study(model, ("nash",), n_agents=2, replicates=2, steps=2, rng=0, tau=0.5)


def test_monte_carlo_link_values_need_final_states():
    model = paper_model()
    res = simulate(model, "mfg", n_agents=3, replicates=4, steps=5, rng=0)
    from beamswarm.errors import SimulationError

    with pytest.raises(SimulationError, match="final states"):
        monte_carlo_link_values(model, res, tau=0.5)


def test_public_namespace():
    assert set(link.__all__) >= {"theta_law", "outage_probability", "mean_power_factor", "Estimate", "link_metrics"}
    for name in link.__all__:
        assert getattr(link, name).__doc__, name
