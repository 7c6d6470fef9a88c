"""The N-player game's exact Nash equilibria (beamswarm.nash, docs/nash.md).

Every number is checked by a second, independent computation:

* the symmetric reduction (one 2n x 2n Riccati equation) against the brute force over all N n
  states (N coupled Riccati equations of size N n), gains and costs, both information structures,
  every shipped scenario at N = 2, 3, 5, 8, with and without common noise, and the time-varying one;
* the cost from the backward pass (the equilibrium's cost-to-go) against the forward exact moments
  of the policy (beamswarm.exact.exact_cost), continuous and at dt (against the dense Euler recursion);
* the closed form of Carmona, Fouque and Sun (2015) on scenarios/systemic_risk.toml;
* the N = inf limit against the mean field game's own solution (mfg-feedback, J_MFG).

Tolerances: the Riccati integrations run at rtol = 1e-12 (beamswarm.nash.riccati.RTOL) with atol
scaled by the problem's weights, so gains and costs carry about 1e-10 relative error each; 1e-9
relative is the stated acceptance and holds with a margin of 15 (measured: worst 5.6e-11, azel N = 8).
"""

import math

import numpy as np
import pytest

from beamswarm.errors import ModelError, SolverError
from beamswarm.nash import nash_equilibrium
from beamswarm.nash import _dense
from beamswarm.nash.riccati import solve_reduced

from conftest import ROOT, scenario_model

#: The acceptance's relative tolerance (module docstring).
RTOL = 1e-9
AGENTS = (2, 3, 5, 8)
INFO = ("closed-loop", "open-loop")
#: Every shipped scenario on the complete graph (paper_ring below), as shipped ...
SHIPPED = ("scalar", "consensus", "paper", "shared_los", "azel", "maneuver", "systemic_risk")
#: ... and with its common noise toggled: added to the paper model, removed from the shared LoS and
#: from the time-varying manoeuvre.
TOGGLED = ("paper+common", "shared_los-common", "maneuver-common")


def _model(name):
    if name == "paper+common":
        m = scenario_model("paper")
        return m.replace(D0=[[0.3], [0.4]], name="paper+common")
    if name == "shared_los-common":
        m = scenario_model("shared_los")
        return m.replace(D0=np.zeros((2, 1)), name="shared_los-common")
    if name == "maneuver-common":
        m = scenario_model("maneuver")
        return m.replace(D0=np.zeros(np.shape(m.D0)), name="maneuver-common")
    return scenario_model(name)


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _dense_symmetric_gains(out, N, n):
    """(K_self, K_others) of the dense feedback, averaged over the players, and their spread."""
    K_full = out["K_full"]
    own = np.stack([K_full[:, k, :, k * n:(k + 1) * n] for k in range(N)], axis=1)
    others = np.stack([sum(K_full[:, k, :, j * n:(j + 1) * n] for j in range(N) if j != k) for k in range(N)], axis=1)
    return own, others


@pytest.mark.parametrize("information", INFO)
@pytest.mark.parametrize("N", AGENTS)
@pytest.mark.parametrize("name", SHIPPED + TOGGLED)
def test_reduction_equals_dense(name, N, information):
    """Gains at the grid points and each player's cost: the 2n x 2n reduction equals the N n brute force."""
    model = _model(name)
    n = model.n
    times = np.linspace(0.0, model.T, 11)
    red = solve_reduced(model, N, information=information)
    out = _dense.solve_dense(model, N, information=information, times=times)
    K, L, k = red.gains(times)
    own, others = _dense_symmetric_gains(out, N, n)
    scale = max(np.max(np.abs(K)), np.max(np.abs(L)))
    for p in range(N):     # every player, not only their average: the brute force has no symmetry built in
        assert np.max(np.abs(own[:, p] - K)) <= RTOL * np.max(np.abs(K)), (name, N, information, p)
        assert np.max(np.abs(others[:, p] - L)) <= RTOL * scale, (name, N, information, p)
        assert abs(out["J_agents"][p] - red.J_value) <= RTOL * abs(red.J_value), (name, N, information, p)
    assert np.all(k == 0.0)


@pytest.mark.parametrize("information", INFO)
def test_the_gain_on_the_others_mean_is_relative_to_its_own_size(information):
    """The L-check above is against max(|K|, |L|); on the paper model L is not small, and it holds
    against |L| itself too (a check that the scale does not hide an error)."""
    model = scenario_model("paper")
    times = np.linspace(0.0, 1.0, 11)
    red = solve_reduced(model, 5, information=information)
    out = _dense.solve_dense(model, 5, information=information, times=times)
    _, L, _ = red.gains(times)
    _, others = _dense_symmetric_gains(out, 5, model.n)
    assert _rel(others.mean(axis=1), L) <= RTOL


@pytest.mark.parametrize("N", [3, 5])
def test_dense_blocks_are_the_reduced_matrix(N):
    """Player 0's dense value matrix P_0 (closed loop) has the blocks (P_0)_00 = Pi_11, (P_0)_0j =
    eps Pi_12, and eps^2 Pi_22 for every other block, diagonal or not (docs/nash.md section 2)."""
    model = scenario_model("azel")
    n, eps = model.n, 1.0 / (N - 1)
    times = np.linspace(0.0, model.T, 6)
    red = solve_reduced(model, N, information="closed-loop")
    P0 = _dense.solve_dense(model, N, information="closed-loop", times=times)["P"][:, 0]
    Pi = red.Pi(times)
    scale = np.max(np.abs(Pi))
    blk = lambda i, j: P0[:, i * n:(i + 1) * n, j * n:(j + 1) * n]  # noqa: E731
    assert np.max(np.abs(blk(0, 0) - Pi[:, :n, :n])) <= RTOL * scale
    for j in range(1, N):
        assert np.max(np.abs(blk(0, j) - eps * Pi[:, :n, n:])) <= RTOL * scale
        for i in range(1, N):
            assert np.max(np.abs(blk(i, j) - eps ** 2 * Pi[:, n:, n:])) <= RTOL * scale, (i, j)


def test_ring_dense_only():
    """paper_ring: a ring of degree 2 is the complete graph at N = 3 (reduction = dense on the ring);
    at N = 5 the reduction is refused in one line and the dense method solves the ring."""
    from beamswarm.model import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "paper_ring.toml")
    net3 = sc.network.build(3)
    assert net3.all_to_all
    sym = nash_equilibrium(sc.model, 3, network=net3, times=np.linspace(0, 1, 11))
    den = nash_equilibrium(sc.model, 3, network=net3, method="dense", times=np.linspace(0, 1, 11))
    assert abs(den.J - sym.J) <= RTOL * sym.J
    assert _rel(den.K_others, sym.K_others) <= RTOL
    net5 = sc.network.build(5)
    with pytest.raises(ModelError, match="symmetric reduction needs exchangeable players") as exc:
        nash_equilibrium(sc.model, 5, network=net5)
    assert "\n" not in str(exc.value)
    ring = nash_equilibrium(sc.model, 5, network=net5, method="dense", times=np.linspace(0, 1, 11))
    assert ring.policy is None and ring.K_self is None and ring.gains_full.shape == (11, 5, 1, 10)
    # a ring is vertex-transitive: every player pays the same, and differs from the complete graph's
    assert np.ptp(ring.J_agents) <= RTOL * ring.J
    complete = nash_equilibrium(sc.model, 5, times=np.linspace(0, 1, 11))
    assert abs(ring.J - complete.J) > 1e-6 * complete.J


@pytest.mark.parametrize("method", ["symmetric", "dense"])
def test_residual_on_the_default_grid(method):
    """The integral-form residual (Simpson's rule on the output grid, O(h^5) per interval) of the
    returned solution, on the default grids (200 and 100 intervals): below 1e-9 of the scale."""
    eq = nash_equilibrium(scenario_model("paper"), 4, information="open-loop", method=method)
    assert eq.residual < 1e-9, eq.residual


# ---------------------------------------------------------------- costs: backward against forward
@pytest.mark.parametrize("information", INFO)
@pytest.mark.parametrize("name", ["paper", "shared_los", "maneuver", "azel"])
def test_value_equals_forward_cost(name, information):
    """J (forward exact moments of the policy, beamswarm.exact) = J_value (backward cost-to-go), and
    at dt: the reduced Euler moments of exact_cost = the dense Euler recursion over all N n states."""
    model = scenario_model(name)
    den = nash_equilibrium(model, 3, information=information, steps=40, method="dense")
    sym = nash_equilibrium(model, 3, information=information, steps=40, times=den.times)
    assert abs(sym.J - sym.J_value) <= RTOL * abs(sym.J)
    assert abs(den.J - sym.J) <= RTOL * abs(sym.J)
    assert abs(den.J_discrete - sym.J_discrete) <= RTOL * abs(sym.J_discrete)
    assert np.ptp(den.J_agents_discrete) <= RTOL * abs(sym.J_discrete)
    # the Euler bias is O(dt) and not negligible at 40 steps: the two numbers are different things
    assert abs(sym.J_discrete - sym.J) > 100 * RTOL * abs(sym.J)
    # the mean paths on the same grid (the Euler grid subdivided, h = T/200): reduced exact moments
    # (DOP853) vs the dense RK4 on (point, midpoint, point) triples, whose global error on
    # E xbar' = F E xbar, F = A + Gamma - B(K_self + K_others), is about T lam^5 h^4 / 120 (lam the
    # largest rate |eig F|); bounded here with a factor 10
    F = model_rates(model, sym)
    h = np.max(np.diff(den.times))
    bound = 10 * model.T * F ** 5 * h ** 4 / 120 + 1e-9
    assert _rel(den.mean, sym.mean) < bound, bound


def model_rates(model, eq):
    """The largest |eigenvalue| of the mean's closed loop A + Gamma - B(K_self + K_others) over the grid."""
    from beamswarm.model.timevar import frozen

    worst = 0.0
    for i, t in enumerate(eq.times):
        m = frozen(model, float(t))
        F = m.A + m.Gamma - m.B @ (eq.K_self[i] + eq.K_others[i])
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(F)))))
    return worst


# ---------------------------------------------------------------- Carmona, Fouque and Sun (2015)
@pytest.mark.parametrize("N", [2, 3, 5, 100])
def test_carmona_fouque_sun(N):
    """Their closed form (eta in closed form, mapped to the leave-one-out model): closed-loop gains and
    cost to 1e-9, open-loop gains to 1e-9 (docs/nash.md section 6)."""
    from beamswarm.nash import systemic_risk_equilibrium, systemic_risk_parameters

    model = scenario_model("systemic_risk")
    params = systemic_risk_parameters(model, N)
    assert params["rho"] == pytest.approx(0.6) and params["sigma"] == pytest.approx(1.0)
    for information in INFO:
        eq = nash_equilibrium(model, N, information=information)
        cf = systemic_risk_equilibrium(**params, information=information)
        K = cf.K(eq.times)
        assert _rel(eq.K_self[:, 0, 0], K) <= RTOL, (N, information)
        assert _rel(eq.K_others[:, 0, 0], cf.L(eq.times)) <= RTOL, (N, information)
        if information == "closed-loop":
            assert abs(eq.J - cf.J) <= RTOL * cf.J
            assert abs(eq.J_value - cf.J) <= RTOL * cf.J
    # the (1 - 1/N^2) factor is what separates them: at N = 2 the two information structures differ
    if N == 2:
        cl = systemic_risk_equilibrium(**params, information="closed-loop")
        ol = systemic_risk_equilibrium(**params, information="open-loop")
        assert abs(float(cl.eta(0.0)) - float(ol.eta(0.0))) > 1e-3


def test_carmona_fouque_sun_refuses_other_models():
    from beamswarm.nash import systemic_risk_parameters

    with pytest.raises(ModelError, match="Carmona-Fouque-Sun"):
        systemic_risk_parameters(scenario_model("scalar"), 3)


# ---------------------------------------------------------------- N -> inf
@pytest.mark.parametrize("name", ["paper", "shared_los"])
def test_infinite_n_is_the_mean_field_game(name):
    """At N = inf both information structures are the mean field feedback mfg-feedback, with J_MFG."""
    from beamswarm.meanfield import decoupling_solution

    model = scenario_model(name)
    J_mfg = decoupling_solution(model, "mfg").J
    for information in INFO:
        eq = nash_equilibrium(model, math.inf, information=information)
        assert _rel(eq.K_self, eq.K_self_limit) <= RTOL
        assert _rel(eq.K_others, eq.K_others_limit) <= RTOL
        assert abs(eq.J - J_mfg) <= RTOL * J_mfg


@pytest.mark.parametrize("information", INFO)
def test_nash_gap_is_order_one_over_n(information):
    """J^N_Nash - J_MFG ~ c/N: the log-log slope on N = 1e5 .. 1e7, weighted by the numerical error of
    each exact value (2e-11 J: the integrators' tolerance, twice), contains -1; and N = 1e9 is within
    c/1e9 of the limit (the reduced equation has no 1 - 1/N cancellation)."""
    from beamswarm.stats import fit_power_law

    model = scenario_model("paper")
    J_inf = nash_equilibrium(model, math.inf, information=information).J
    Ns = np.array([1e5, 3e5, 1e6, 3e6, 1e7])
    gap = np.array([nash_equilibrium(model, int(N), information=information).J - J_inf for N in Ns])
    se = np.full(Ns.size, 2e-11 * abs(J_inf))
    fit = fit_power_law(Ns, gap, se)
    lo, hi = fit.slope_ci
    assert lo <= -1.0 <= hi, (fit.slope, fit.slope_ci)
    assert hi - lo < 0.05                      # an interval that could have missed -1
    c = gap[-1] * Ns[-1]
    g9 = nash_equilibrium(model, 10 ** 9, information=information).J - J_inf
    assert abs(g9 - c / 1e9) <= 1e-2 * abs(c / 1e9) + 4e-11 * abs(J_inf)


# ---------------------------------------------------------------- exploitability
@pytest.mark.parametrize("name", ["paper", "shared_los"])
def test_exploitability(name):
    """The closed-loop Nash policy is its own best response: eps_N = 0 to 1e-9 of J (agent 0's exact
    best response to the others' feedback on x and on their mean, L != 0); the mean field policy and
    the open-loop equilibrium (not a feedback equilibrium) are exploitable."""
    from beamswarm.exact import best_response
    from beamswarm.policy import build_policy, default_policy

    model = scenario_model(name)
    for N in (2, 10):
        br = best_response(model, build_policy(model, "nash", n_agents=N), n_agents=N)
        assert abs(br.epsilon) <= RTOL * br.J_conform, (N, br.epsilon)     # a quadrature of ~0: +-1e-15
        assert abs(br.epsilon_difference) <= RTOL * br.J_conform, (N, br.epsilon_difference)
        mf = best_response(model, default_policy(model), n_agents=N)
        ol = best_response(model, "nash-open-loop", n_agents=N)
        assert mf.epsilon > 1e-6 * mf.J_conform and ol.epsilon > 1e-6 * ol.J_conform, (N, mf.epsilon, ol.epsilon)


# ---------------------------------------------------------------- Monte Carlo
def test_monte_carlo_of_the_nash_policy():
    """policy="nash" in the engine against its exact Euler value, N = 2, 10, 100 on the paper and the
    shared-LoS scenarios: every testable check of the six comparisons (cost, the mean at T per state,
    ...) in ONE joint test (Holm) at family level alpha = 0.01. Fixed seeds."""
    from beamswarm.checks import JointTest
    from beamswarm.comparison import compare

    alpha, steps, R = 0.01, 20, 64
    rows = []
    for name in ("paper", "shared_los"):
        model = scenario_model(name)
        for N in (2, 10, 100):
            seed = 1000 + N + (7 if name == "shared_los" else 0)
            cmp = compare(model, "nash", n_agents=N, replicates=R, steps=steps, rng=seed, exploitability="none")
            assert cmp.simulation.policy == "nash"
            # the exact value is the Nash equilibrium's own Euler expectation at this dt
            eq = nash_equilibrium(model, N, steps=steps)
            assert abs(cmp.reference.discrete.J_population - eq.J_discrete) <= 1e-12 * eq.J_discrete
            rows += [(name, N, seed, c) for c in cmp.checks]
    joint = JointTest.of([c for *_, c in rows], alpha)
    assert len(joint.tested) >= 6 * 3
    rejected = [(name, N, seed, c.label, round(c.statistic, 2))
                for (name, N, seed, _), c in zip(rows, joint.checks) if c.status == "reject"]
    assert joint.consistent, f"Holm at alpha = {alpha} over {len(joint.tested)} checks: rejected {rejected}"


# ---------------------------------------------------------------- bad input
def test_bad_input_is_one_line():
    model = scenario_model("paper")
    for call, kind, text in [
        (lambda: nash_equilibrium(model, 1), ModelError, "N >= 2"),
        (lambda: nash_equilibrium(model, 2.5), ModelError, "N >= 2"),
        (lambda: nash_equilibrium(model, 3, information="feedback"), ModelError, "information"),
        (lambda: nash_equilibrium(model, 3, method="brute"), ModelError, "method"),
        (lambda: nash_equilibrium(model, 61, method="dense"), ModelError, "dense method"),
        (lambda: nash_equilibrium(model, math.inf, method="dense"), ModelError, "finite"),
        (lambda: nash_equilibrium(model, 3, times=[0.0, 0.5]), ModelError, "times"),
        (lambda: _blowing_up(), SolverError, "no open-loop Nash equilibrium"),
    ]:
        with pytest.raises(kind, match=text) as exc:
            call()
        assert "\n" not in str(exc.value)
    from beamswarm.policy import build_policy

    with pytest.raises(ModelError, match="needs n_agents"):
        build_policy(model, "nash")


def _blowing_up():
    """A scalar game whose open-loop Riccati equation (N = 2) escapes 0.42 before T (the dense method
    escapes at the same time); its closed-loop equilibrium exists."""
    from beamswarm.model import LQModel

    m = LQModel(A=[[0.19]], B=[[1.0]], Gamma=[[0.107]], D=[[0.3]], D0=np.zeros((1, 0)), Q=[[0.0]], Qbar=[[1.52]],
                Q_T=[[0.0]], Qbar_T=[[2.67]], R=[[1.0]], S=[[1.78]], S_T=[[1.78]], x0=[1.0], Sigma0=[[0.0]], T=1.0)
    assert math.isfinite(nash_equilibrium(m, 2, information="closed-loop").J)
    return nash_equilibrium(m, 2, information="open-loop")


def test_to_pandas_and_plot():
    from beamswarm.tables import LONG_COLUMNS

    eq = nash_equilibrium(scenario_model("paper"), 4, steps=20)
    df = eq.to_pandas()
    assert tuple(df.columns) == LONG_COLUMNS
    assert set(df["quantity"]) >= {"J", "J_discrete", "K_self", "K_others", "K_self_limit", "mean", "offset"}
    assert df.attrs["n_agents"] == 4 and df.attrs["information"] == "closed-loop"
    J = df[(df.quantity == "J")]["value"].item()
    assert J == eq.J
    k = df[(df.quantity == "K_self") & (df.component == "u1:pointing")]["value"].to_numpy()
    np.testing.assert_array_equal(k, eq.K_self[:, 0, 0])
    fig = eq.plot()
    assert len(fig.axes) == 3


def test_finite_n_price_of_anarchy():
    """PoA_N = J^N_Nash / J^N_soc (continuous and at dt), beside the limit PoA it tends to."""
    from beamswarm.exact import social_optimum
    from beamswarm.meanfield import price_of_anarchy
    from beamswarm.nash import nash_price_of_anarchy

    model = scenario_model("paper")
    p = nash_price_of_anarchy(model, 10)
    assert p.poa == pytest.approx(nash_equilibrium(model, 10).J / social_optimum(model, n_agents=10).J, rel=1e-12)
    assert p.policy == "nash" and p.n_agents == 10 and p.steps is None
    d = nash_price_of_anarchy(model, 10, steps=30, information="open-loop")
    assert d.J_policy == nash_equilibrium(model, 10, steps=30, information="open-loop").J_discrete
    assert d.method == "euler"
    limit = price_of_anarchy(model).poa
    assert 1.0 < p.poa < limit and abs(nash_price_of_anarchy(model, 10 ** 6).poa - limit) < 1e-5 * limit
