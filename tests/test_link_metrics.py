"""Bit-error rate, capacity, two-way link-up probability and the link report.

Exact values are checked against independent numerical integrations (to 1e-8) and against
N-agent Monte Carlo (a joint Bonferroni z-test at a stated level, fixed seeds).
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import integrate, special, stats

from beamswarm import compare, exact_cost
from beamswarm.errors import ModelError
from beamswarm.link import (LINK_METRICS, bit_error_rate, deviation_pair_cov, ergodic_capacity, exact_link_metric_paths,
                            link_metrics, link_report, link_up, link_up_probability, monte_carlo_states, ook_bit_error_rate,
                            outage_probability, outage_threshold, pair_law, pair_power_factor, received_power_factors,
                            save_steps_of, shannon_capacity, snr_from_db, theta_law, transmission_metrics)
from conftest import ROOT, scenario_model

SNR = 10.0
TOL = 1e-8


def g_ber(h):
    return special.ndtr(-h * math.sqrt(SNR))


def g_cap(h):
    return np.log2(1.0 + SNR * h * h)


def density_expectation_p1(g, m, s2, div):
    """``E g(h)`` for scalar ``theta ~ N(m, s2)``: quadrature over the normal density (independent of P(h < s))."""
    s, a = math.sqrt(s2), 2.0 / div ** 2
    f = lambda x: g(math.exp(-a * x * x)) * math.exp(-0.5 * ((x - m) / s) ** 2) / (s * math.sqrt(2 * math.pi))
    return integrate.quad(f, m - 40 * s, m + 40 * s, points=[m, 0.0] if abs(m) < 40 * s else [m], epsabs=1e-14,
                          epsrel=1e-13, limit=400)[0]


def density_expectation_p2(g, m, S, div):
    """``E g(h)`` for ``theta ~ N(m, S)`` in R^2: 2-D adaptive quadrature of the density over m +- 12 sd."""
    mv = stats.multivariate_normal(m, S)
    a = 2.0 / div ** 2
    s = np.sqrt(np.diag(S))
    return integrate.dblquad(lambda y, x: mv.pdf([x, y]) * g(math.exp(-a * (x * x + y * y))),
                             m[0] - 12 * s[0], m[0] + 12 * s[0], m[1] - 12 * s[1], m[1] + 12 * s[1],
                             epsabs=1e-13, epsrel=1e-12)[0]


# ----------------------------------------------------------------------------------- samples
def test_sample_functions_and_conventions():
    assert snr_from_db(10.0) == pytest.approx(10.0, rel=1e-15) and snr_from_db(0.0) == 1.0
    assert ook_bit_error_rate(1.0, 10.0) == pytest.approx(stats.norm.sf(math.sqrt(10.0)), rel=1e-14)
    assert ook_bit_error_rate(0.0, 10.0) == 0.5
    assert shannon_capacity(1.0, 3.0) == pytest.approx(2.0, rel=1e-15)
    with pytest.raises(ModelError, match="snr"):
        ook_bit_error_rate(1.0, -1.0)
    with pytest.raises(ModelError, match="snr_db"):
        snr_from_db(float("nan"))


def test_received_power_follows_the_opposite_pointing_error():
    """Eq. 2a: transceiver k's received power is attenuated by j's pointing error."""
    tk, tj = np.array([0.0, 0.0]), np.array([1.0, 2.0])
    at_k, at_j = received_power_factors(tk, tj, 10.0)
    assert at_k == pytest.approx(math.exp(-2 * 5 / 100)) and at_j == 1.0
    c = outage_threshold(10.0, 0.5)
    up = link_up(np.array([[0.0], [math.sqrt(c) * 1.01]]), np.array([[math.sqrt(c) * 0.99], [0.0]]),
                 divergence=10.0, tau=0.5)
    assert up.tolist() == [True, False]


# ----------------------------------------------------------------------------------- BER and capacity
@pytest.mark.parametrize("m, s2, div", [(-5.6, 3.05, 10.0), (13.8, 0.1, 10.0), (0.3, 1.0, 10.0), (0.0, 0.02, 1.0),
                                        (2.0, 50.0, 10.0)])
def test_ber_and_capacity_p1_match_the_density_integral(m, s2, div):
    ber, cap = transmission_metrics([m], [[s2]], divergence=div, snr=SNR)
    for got, g in ((ber, g_ber), (cap, g_cap)):
        ref = density_expectation_p1(g, m, s2, div)
        assert got.success and got.method == "normal"
        assert abs(got.value - ref) <= TOL * max(1.0, abs(ref)), (m, s2, got, ref)
        assert got.abserr < 1e-9
    assert bit_error_rate([m], [[s2]], divergence=div, snr=SNR).value == ber.value
    assert ergodic_capacity([m], [[s2]], divergence=div, snr=SNR).value == cap.value


@pytest.mark.parametrize("m, S, div", [
    ([0.03, -0.08], [[0.05, 0.001], [0.001, 0.066]], 1.0),
    ([0.5, -0.3], [[0.2, -0.05], [-0.05, 0.08]], 1.0),
])
def test_ber_and_capacity_p2_match_a_2d_density_integral(m, S, div):
    """Imhof's CDF inside the 1-D formula against a direct 2-D quadrature over the Gaussian density
    (the mass beyond 12 sd, below 1e-30, is left out). A tensor Gauss-Hermite rule is no reference
    here: it converges only algebraically for this g (1e-9 at 120 points per axis)."""
    m, S = np.array(m), np.array(S)
    ber, cap = transmission_metrics(m, S, divergence=div, snr=SNR)
    for got, g in ((ber, g_ber), (cap, g_cap)):
        ref = density_expectation_p2(g, m, S, div)
        assert got.success and got.method == "imhof"
        assert abs(got.value - ref) <= TOL * max(1.0, abs(ref)), (got, ref)
        assert got.abserr < 1e-9


def test_deterministic_theta_gives_g_of_h():
    ber, cap = transmission_metrics([3.0, 4.0], np.zeros((2, 2)), divergence=10.0, snr=SNR)
    h = math.exp(-2 * 25 / 100)
    assert ber.method == "deterministic" and ber.value == pytest.approx(float(g_ber(h)), rel=1e-15)
    assert cap.value == pytest.approx(float(g_cap(h)), rel=1e-15) and cap.abserr == 0.0


# ----------------------------------------------------------------------------------- link-up
def square_probability(m, S, c):
    """``P(|X| <= r, |Y| <= r)`` by a 2-D adaptive quadrature of the bivariate density."""
    r = math.sqrt(c)
    mv = stats.multivariate_normal(m, S)
    return integrate.dblquad(lambda y, x: mv.pdf([x, y]), -r, r, -r, r, epsabs=1e-12, epsrel=1e-11)[0]


@pytest.mark.parametrize("m, S", [
    ([-5.6, -5.0], [[3.05, 2.5], [2.5, 3.0]]),
    ([1.0, -2.0], [[4.0, -1.5], [-1.5, 2.0]]),
    ([0.0, 0.0], [[30.0, 0.0], [0.0, 10.0]]),
])
def test_link_up_p1_matches_a_2d_quadrature(m, S):
    got = link_up_probability(m, S, divergence=10.0, tau=0.5)
    ref = square_probability(np.array(m), np.array(S), outage_threshold(10.0, 0.5))
    assert got.success and got.method == "quad"
    assert abs(got.probability - ref) <= TOL, (got, ref)


def test_link_up_p2_independent_pair_is_a_product_of_outages():
    m = np.array([0.03, -0.08, 0.1, 0.05])
    Sk, Sj = np.array([[0.05, 0.001], [0.001, 0.066]]), np.array([[0.07, 0.01], [0.01, 0.04]])
    S = np.block([[Sk, np.zeros((2, 2))], [np.zeros((2, 2)), Sj]])
    got = link_up_probability(m, S, divergence=1.0, tau=0.5)
    pk = 1 - outage_probability(m[:2], Sk, divergence=1.0, tau=0.5).probability
    pj = 1 - outage_probability(m[2:], Sj, divergence=1.0, tau=0.5).probability
    assert got.success and got.method == "gauss-legendre"
    assert abs(got.probability - pk * pj) <= TOL


def correlated_pair():
    m = np.array([0.1, -0.1, 0.15, 0.0])
    S = np.array([[0.10, 0.01, 0.06, 0.00], [0.01, 0.08, 0.00, 0.04],
                  [0.06, 0.00, 0.09, 0.01], [0.00, 0.04, 0.01, 0.07]])
    return m, S


def test_link_up_p2_is_invariant_under_rotation_and_swap():
    """|R theta| = |theta|: rotating both errors, or swapping k and j, moves every quadrature node
    (another last coordinate is done in closed form) but not the probability."""
    m, S = correlated_pair()
    base = link_up_probability(m, S, divergence=1.0, tau=0.5)
    a = 0.7
    Rot = np.kron(np.eye(2), np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]))
    swap = np.kron(np.array([[0, 1], [1, 0]]), np.eye(2))
    for M in (Rot, swap, Rot @ swap):
        other = link_up_probability(M @ m, M @ S @ M.T, divergence=1.0, tau=0.5)
        assert abs(other.probability - base.probability) <= TOL, (other, base)


@pytest.mark.slow
def test_link_up_p2_correlated_matches_a_cartesian_3d_quadrature():
    """Independent of the sine coordinates: nested adaptive quadrature with sqrt limits (the
    integrand on plain floats: it is called some 10^6 times)."""
    m, S = correlated_pair()
    c = outage_threshold(1.0, 0.5)
    r = math.sqrt(c)
    got = link_up_probability(m, S, divergence=1.0, tau=0.5)
    mw, Sw = m[:3], S[:3, :3]
    beta = np.linalg.solve(Sw, S[3, :3])
    sd = math.sqrt(S[3, 3] - S[3, :3] @ beta)
    # the trivariate normal density of (a1, a2, b1) and the conditional law of b2 given them
    P = np.linalg.inv(Sw).tolist()
    norm = 1.0 / math.sqrt((2.0 * math.pi) ** 3 * np.linalg.det(Sw))
    (m1, m2, m3), (g1, g2, g3) = mw.tolist(), beta.tolist()
    m4, root2 = float(m[3]), math.sqrt(2.0)

    def f(b1, a2, a1):
        d = (a1 - m1, a2 - m2, b1 - m3)
        q = sum(d[i] * P[i][j] * d[j] for i in range(3) for j in range(3))
        mc = m4 + g1 * d[0] + g2 * d[1] + g3 * d[2]
        ell = math.sqrt(max(c - b1 * b1, 0.0))
        mass = 0.5 * (math.erfc(-(ell - mc) / (sd * root2)) - math.erfc(-(-ell - mc) / (sd * root2)))
        return norm * math.exp(-0.5 * q) * mass

    ref = integrate.tplquad(f, -r, r, lambda a1: -math.sqrt(max(c - a1 * a1, 0)),
                            lambda a1: math.sqrt(max(c - a1 * a1, 0)), -r, r, epsabs=1e-11, epsrel=1e-10)[0]
    assert got.success
    assert abs(got.probability - ref) <= TOL, (got, ref)


def test_link_up_degenerate_and_refused_cases():
    det = link_up_probability([1.0, 2.0], np.zeros((2, 2)), divergence=10.0, tau=0.5)
    assert det.method == "deterministic" and det.probability == 1.0
    sing = link_up_probability([0.0, 0.0], np.ones((2, 2)), divergence=10.0, tau=0.5)
    assert not sing.success and "singular" in sing.message
    with pytest.raises(ModelError):
        link_up_probability([0.0, 0.0, 0.0], np.eye(3), divergence=1.0, tau=0.5)


def test_pair_power_factor_is_the_gaussian_integral_of_the_product():
    m = np.array([-1.0, 0.5])
    S = np.array([[3.0, 1.2], [1.2, 2.0]])
    mv = stats.multivariate_normal(m, S)
    ref = integrate.dblquad(lambda y, x: mv.pdf([x, y]) * math.exp(-2 * (x * x + y * y) / 100.0),
                            -30, 30, -30, 30, epsabs=1e-13)[0]
    assert pair_power_factor(m, S, 10.0) == pytest.approx(ref, abs=1e-10)


# ----------------------------------------------------------------------------------- pair law
@pytest.mark.parametrize("name", ["paper", "shared_los", "azel"])
@pytest.mark.parametrize("euler", [False, True])
def test_pairs_with_and_without_agent0_agree_without_a_deviator(name, euler):
    """Exchangeability checks Cov(y^i, y^j) = -Y/(N-2): Cov(x^0, x^i) = P_01 must equal
    Cov(x^i, x^j) = P_11 - Y/(N-2), two different pieces of the exact theory."""
    model = scenario_model(name)
    pol = "mfg-feedback" if model.has_common_noise else "mfg"
    ex = exact_cost(model, pol, n_agents=7, steps=50) if euler else exact_cost(model, pol, n_agents=7,
                                                                                times=np.linspace(0, model.T, 11))
    a, b = pair_law(model, ex, (0, 3)), pair_law(model, ex, (2, 5))
    scale = np.max(np.abs(a.cov))
    assert np.max(np.abs(a.cov - b.cov)) <= (1e-12 if euler else 1e-8) * scale
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12, atol=1e-12 * np.max(np.abs(a.mean)))
    law = theta_law(model, ex)
    p = model.C.shape[0]
    np.testing.assert_allclose(a.cov[:, :p, :p], law.cov_agent0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.cov[:, p:, p:], law.cov_others, rtol=1e-12, atol=1e-14)


def test_deviation_pair_cov_and_agent_indices():
    model = scenario_model("paper")
    ex = exact_cost(model, "mfg", n_agents=5, steps=10)
    np.testing.assert_array_equal(deviation_pair_cov(ex), -ex.deviation_cov / 3)
    assert np.all(deviation_pair_cov(exact_cost(model, "mfg", n_agents=math.inf, steps=10)) == 0.0)
    with pytest.raises(ModelError, match="N >= 3"):
        deviation_pair_cov(exact_cost(model, "mfg", n_agents=2, steps=10))
    for bad in ((1, 1), (0, 5), (-1, 2)):
        with pytest.raises(ModelError, match="distinct"):
            pair_law(model, ex, bad)


def test_pair_law_with_a_deviator_differs_by_pair():
    model = scenario_model("shared_los")
    ex = exact_cost(model, "mfg-feedback", deviator="mfc-feedback", n_agents=6, steps=40)
    a, b = pair_law(model, ex, (0, 1)), pair_law(model, ex, (1, 2))
    assert not np.allclose(a.mean[-1], b.mean[-1]) and a.deviator == "mfc-feedback"


# ----------------------------------------------------------------------------------- exact paths
def test_exact_paths_reuse_the_outage_and_mean_power():
    model = scenario_model("paper")
    ex = exact_cost(model, "mfg", n_agents=10, steps=40)
    idx = save_steps_of(40, 5)
    vals, errs, methods = exact_link_metric_paths(model, ex, index=idx, tau=0.5, snr=SNR)
    lm = link_metrics(model, ex, tau=0.5)
    np.testing.assert_array_equal(vals["outage"], lm.outage[idx])
    np.testing.assert_array_equal(vals["power"], ex.attenuation[idx])
    assert methods["link_up"] == "quad" and set(vals) == set(LINK_METRICS)
    assert idx.tolist() == [0, 10, 20, 30, 40]


def test_monte_carlo_states_do_not_depend_on_batching_and_start_at_x0():
    model = scenario_model("azel")
    t, X5, seed = monte_carlo_states(model, "mfg", n_agents=4, replicates=5, steps=20, save_steps=[0, 10, 20], rng=3)
    _, X3, _ = monte_carlo_states(model, "mfg", n_agents=4, replicates=3, steps=20, save_steps=[0, 10, 20], rng=3)
    np.testing.assert_array_equal(X5[:3], X3)
    assert seed == 3 and t.tolist() == [0.0, 0.5, 1.0]
    np.testing.assert_array_equal(X5[:, 0, :, 2:], np.broadcast_to(model.x0[2:], (5, 4, 2)))  # shared LoS at x0


# ----------------------------------------------------------------------------------- Monte Carlo
ALPHA = 0.01
MC_CASES = [("paper", 11, 11), ("shared_los", 12, 11), ("azel", 13, 5)]


@pytest.fixture(scope="module")
def reports():
    out = {}
    for name, seed, points in MC_CASES:
        out[name] = link_report(scenario_model(name), n_agents=20, replicates=100, steps=100, tau=0.5, snr_db=10.0,
                                time_points=points, rng=seed, alpha=ALPHA)
    return out


def test_link_report_matches_monte_carlo_jointly(reports):
    """All testable checks of the three scenarios (outage, BER, capacity, link-up, power, round trip; at
    T and averaged) against Monte Carlo: one Holm test at family level ALPHA = 0.01 over them."""
    from beamswarm.checks import JointTest

    rows = [c for r in reports.values() for c in r.checks if c.testable]
    assert len(rows) >= 20    # of 36: the others are not testable at R = 100 (their notes say which R)
    joint = JointTest.of(rows, ALPHA)
    assert joint.consistent, f"seeds {[r.seed for r in reports.values()]}: {joint.summary()}"
    for name, r in reports.items():
        assert all(c.exact_error < 1e-8 for c in r.checks), name
        assert all(c.status == "not-testable" or c.method.startswith(("z", "t")) for c in r.checks), name
        assert r.check("power_T").method == "z, exact variance" and r.check("outage_T").method == "z, exact variance"


def test_link_report_methods_and_shared_los_correlation(reports):
    assert reports["azel"].methods["link_up"] == "gauss-legendre" and reports["azel"].methods["ber"] == "imhof"
    assert reports["paper"].methods["outage"] == "normal"
    # the shared LoS correlates the two directions: E h^k h^j > E h^k E h^j at T
    r = reports["shared_los"]
    assert r.exact["pair_power"][-1] > r.exact["power"][-1] ** 2


def test_link_report_exports(reports, tmp_path):
    r = reports["paper"]
    d = r.to_dict()
    json.dumps(d)
    assert {c["quantity"] for c in d["checks"]} == {f"{m}_{s}" for m in LINK_METRICS for s in ("T", "avg")}
    df = r.to_pandas()
    assert list(df.columns) == ["quantity", "component", "time", "replicate", "value"]
    assert set(df.loc[df.time.isna(), "quantity"]) >= {"outage_T", "outage_T_statistic", "ber_avg_exact"}
    assert (df.quantity == "capacity_exact").sum() == r.times.size
    fig = r.plot()
    fig.savefig(tmp_path / "link.png")
    assert "CONSISTENT" in r.summary() and d["verdict"] in ("CONSISTENT", "INCONSISTENT", "NOT TESTABLE")
    assert {c["status"] for c in d["checks"]} <= {"pass", "reject", "not-testable"}


def test_link_report_refuses_bad_settings():
    model = scenario_model("paper")
    for kw, what in (({"tau": 1.5}, "tau"), ({"replicates": 1}, "replicates"), ({"time_points": 1}, "time_points")):
        args = dict(n_agents=3, replicates=2, steps=4, tau=0.5, snr_db=10.0, rng=0)
        args.update(kw)
        with pytest.raises(ModelError, match=what):
            link_report(model, **args)


# ----------------------------------------------------------------------------------- CLI
def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "beamswarm", "link", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_cli_link_json_and_plot(tmp_path):
    out = run_cli("scenarios/shared_los.toml", "--snr-db", "10", "--threshold", "0.5", "--agents", "5",
                  "--replicates", "4", "--steps", "20", "--time-points", "3", "--seed", "5", "--json",
                  "--plot", str(tmp_path / "fig"))
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["policy"] == "mfg-feedback" and d["seed"] == 5 and d["snr"] == pytest.approx(10.0)
    assert d["plot"].endswith("fig.png") and (tmp_path / "fig.png").exists()
    text = run_cli("scenarios/paper.toml", "--snr-db", "10", "--threshold", "0.5", "--agents", "5",
                   "--replicates", "4", "--steps", "20", "--time-points", "3", "--seed", "5", "--policy", "mfc")
    assert text.returncode == 0 and "link_up_avg" in text.stdout and "policy mfc" in text.stdout
    assert "status" in text.stdout and "Monte Carlo vs exact:" in text.stdout and "Holm" in text.stdout


def test_cli_link_errors_are_one_line():
    out = run_cli("scenarios/paper.toml", "--snr-db", "10", "--threshold", "2", "--agents", "5", "--replicates", "4",
                  "--steps", "20")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "tau" in out.stderr


# ----------------------------------------------------------------------------------- one engine run
def test_state_snapshots_are_the_states_of_the_run():
    """``simulate(state_steps=...)`` keeps every agent's state at those steps of the run itself: the run's
    numbers are bitwise those without snapshots, the last snapshot is ``final_states``, and the mean over
    agents of each snapshot is the engine's own empirical mean at that save time (to the rounding of
    a different summation order) -- batch driver, chunk-parallel driver (N > one chunk), injected noise."""
    from beamswarm.engine import simulate
    from beamswarm.errors import SimulationError
    from beamswarm.network import NetworkSpec

    for model, policy, N, R, threads in ((scenario_model("shared_los"), "mfg-feedback", 6, 40, 1),
                                          (scenario_model("paper"), "mfg", 20_000, 1, 2)):
        kw = dict(n_agents=N, replicates=R, steps=40, rng=3, save_every=5, return_final_states=True, threads=threads)
        plain = simulate(model, policy, **kw)
        snap = simulate(model, policy, state_steps=[0, 5, 17, 40], **kw)
        np.testing.assert_array_equal(snap.cost, plain.cost)
        np.testing.assert_array_equal(snap.mean_paths, plain.mean_paths)
        np.testing.assert_array_equal(snap.states[:, -1], plain.final_states)
        assert snap.states.shape == (R, 4, N, model.n)
        np.testing.assert_array_equal(snap.state_times, np.array([0, 5, 17, 40]) * snap.dt)     # steps x dt
        for j, step in ((0, 0), (1, 5), (3, 40)):
            got, want = snap.states[:, j].mean(axis=1), plain.mean_paths[:, step // 5]
            assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want)) * max(1, N / 1000), (N, step)
    model = scenario_model("paper")
    rng = np.random.default_rng(0)
    noise = {"dW": rng.standard_normal((3, 10, 4, model.q)) * 0.3}
    inj = simulate(model, "mfg", n_agents=4, replicates=3, steps=10, noise=noise, state_steps=[10],
                   return_final_states=True)
    np.testing.assert_array_equal(inj.states[:, 0], inj.final_states)
    with pytest.raises(SimulationError, match="state_steps"):
        simulate(model, "mfg", n_agents=4, replicates=2, steps=10, state_steps=[11])
    with pytest.raises(SimulationError, match="complete graph"):
        simulate(model, "mfg", n_agents=6, replicates=2, steps=10, state_steps=[5],
                 network=NetworkSpec(kind="ring", degree=2))


@pytest.mark.parametrize("name", ["paper", "shared_los"])
def test_the_link_report_is_compares_engine_run(name):
    """``rng=1`` gives the link report the numbers of ``compare(rng=1)``: its checks at T are those of
    compare's outage and bit-error rate, estimate for estimate (one engine run, one home of the link
    checks), and its exact values come from the same exact reference."""
    model = scenario_model(name)
    kw = dict(n_agents=5, replicates=30, steps=20, rng=1)
    cmp = compare(model, **kw, tau=0.5, snr_db=10.0, exploitability="none")
    rep = link_report(model, **kw, tau=0.5, snr_db=10.0, time_points=3)
    for q in ("outage_T", "ber_T"):
        a, b = cmp.check(q), rep.check(q)
        assert (a.estimate, a.exact, a.stderr, a.method) == (b.estimate, b.exact, b.stderr, b.method), q
