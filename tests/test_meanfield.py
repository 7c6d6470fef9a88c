"""Mean field solvers: closed forms, residuals, four methods agreeing, MFC optimality."""

import json

import numpy as np
import pytest
from scipy.integrate import quad

from beamswarm.cli import main
from beamswarm.errors import SolverError
from beamswarm.meanfield import METHODS, price_of_anarchy, solve, state_blocks
from beamswarm.meanfield import _equations as eq
from beamswarm.meanfield._continuous import RTOL, solve_dense
from beamswarm.meanfield.policy_cost import limit_cost
from beamswarm.model import LQModel
from beamswarm.policy import build_policy
from conftest import SCENARIOS, scenario_model

SCENARIO_NAMES = [p.stem for p in SCENARIOS]


# ----------------------------------------------------------------- closed form
def riccati_scalar(alpha, g, beta, yT, tau):
    """Solution of dy/dtau = alpha y - g y^2 + beta, y(0) = yT, and its integral over [0, tau].

    With roots r1 > r2 of -g y^2 + alpha y + beta and D = sqrt(alpha^2 + 4 g beta):
    (y - r1)/(y - r2) = c exp(-D tau), and int_0^tau y = r1 tau + ln((1 - c e^{-D tau})/(1 - c)) / g.
    """
    D = np.sqrt(alpha**2 + 4 * g * beta)
    r1, r2 = (alpha + D) / (2 * g), (alpha - D) / (2 * g)
    c = (yT - r1) / (yT - r2)
    e = c * np.exp(-D * tau)
    return (r1 - r2 * e) / (1 - e), r1 * tau + np.log((1 - e) / (1 - c)) / g


def stationary_scalar_model():
    """Scalar model whose phi is constant: phi_T is the stationary root of its Riccati."""
    a, b, r, q, qb, gam, s, d, x0, s0, T = 0.5, 1.0, 1.0, 1.0, 0.5, 0.3, 1.0, 0.4, 1.0, 0.25, 1.0
    g = b * b / r
    phi_star = (a + np.sqrt(a * a + g * (q + qb))) / g   # root of 2a p - g p^2 + q + qb = 0
    qbT = 0.3
    return LQModel(A=[[a]], B=[[b]], Gamma=[[gam]], D=[[d]], D0=np.zeros((1, 0)), Q=[[q]], Qbar=[[qb]],
                   Q_T=[[phi_star - qbT]], Qbar_T=[[qbT]], R=[[r]], S=[[s]], S_T=[[s]], x0=[x0],
                   Sigma0=[[s0]], T=T, C=[[1.0]]), phi_star


@pytest.mark.parametrize("concept", ["mfg", "mfc"])
def test_scalar_closed_form(concept):
    """phi, K, eta and J against formulas derived by hand for a stationary-phi scalar model."""
    model, p = stationary_scalar_model()
    a, g, gam, s, qb = model.A[0, 0], model.G[0, 0], model.Gamma[0, 0], model.S[0, 0], model.Qbar[0, 0]
    q, r, d = model.Q[0, 0], model.R[0, 0], model.D[0, 0]
    x0, s0, T = model.x0[0], model.Sigma0[0, 0], model.T
    qbT, sT = model.Qbar_T[0, 0], model.S_T[0, 0]
    if concept == "mfg":   # -K' = K(a + gam - g p) + (a - g p) K - g K^2 + p gam - qb s
        alpha, M, MT = 2 * (a - g * p) + gam, p * gam - qb * s, -qbT * sT
    else:                  # b gains gam; M = 2 gam p + qb (s^2 - 2 s)
        alpha, M, MT = 2 * (a - g * p + gam), 2 * gam * p + qb * (s * s - 2 * s), qbT * (sT * sT - 2 * sT)
    t = np.linspace(0, T, 11)
    K, IK = riccati_scalar(alpha, g, M, MT, T - t)
    IK_T = riccati_scalar(alpha, g, M, MT, T)[1]
    # eta(t) = x0 exp(int_0^t (a + gam - g p - g K)),  int_0^t K(T-s) ds = IK(T) - IK(T-t)
    eta = x0 * np.exp((a + gam - g * p) * t - g * (IK_T - IK))
    sol = solve_dense(model, concept)
    tol = 50 * RTOL
    np.testing.assert_allclose(sol.phi(t)[:, 0, 0], p, rtol=tol)
    np.testing.assert_allclose(sol.K(t)[:, 0, 0], K, rtol=tol, atol=tol * abs(MT))
    np.testing.assert_allclose(sol.eta(t)[:, 0], eta, rtol=tol)

    # J by direct quadrature of the expected running cost along the closed-form solution:
    # x = m + y with Var y = P(t), P' = 2(a - g p) P + d^2; u = -(p x + K eta)/r * b
    lam = a - g * p
    P = lambda t: s0 * np.exp(2 * lam * t) + d * d * (np.exp(2 * lam * t) - 1) / (2 * lam)
    Kt = lambda t: riccati_scalar(alpha, g, M, MT, T - t)[0]
    et = lambda t: x0 * np.exp((a + gam - g * p) * t - g * (IK_T - riccati_scalar(alpha, g, M, MT, T - t)[1]))
    bb = model.B[0, 0]

    def running(t):
        e, k, v = et(t), Kt(t), P(t)
        u_mean = -bb / r * (p + k) * e
        return 0.5 * (q * (e * e + v) + r * (u_mean**2 + (bb * p / r) ** 2 * v) + qb * ((1 - s) ** 2 * e * e + v))

    eT = et(T)
    terminal = 0.5 * (model.Q_T[0, 0] * (eT * eT + P(T)) + qbT * ((1 - sT) ** 2 * eT * eT + P(T)))
    J = quad(running, 0, T, epsabs=0, epsrel=1e-13, limit=200)[0] + terminal
    assert sol.J == pytest.approx(J, rel=tol)


def test_scalar_riccati_closed_form_time_varying():
    """phi of the scalar scenario (not stationary) against the closed-form Riccati solution."""
    model = scenario_model("scalar")
    a, g = model.A[0, 0], model.G[0, 0]
    t = np.linspace(0, model.T, 21)
    phi, _ = riccati_scalar(2 * a, g, model.Q[0, 0] + model.Qbar[0, 0], model.Q_T[0, 0] + model.Qbar_T[0, 0], model.T - t)
    np.testing.assert_allclose(solve_dense(model, "mfg").phi(t)[:, 0, 0], phi, rtol=50 * RTOL)


# ------------------------------------------------------------ four methods
@pytest.fixture(scope="module")
def all_solutions():
    """Every scenario, concept and method on the scenario's default grid ([solver] steps)."""
    from beamswarm.model import load_scenario

    out = {}
    for path in SCENARIOS:
        sc = load_scenario(path)
        steps = sc.solver.get("steps")
        for concept in ("mfg", "mfc"):
            for method in METHODS:
                out[path.stem, concept, method] = solve(sc.model, concept=concept, method=method, steps=steps)
    return out


@pytest.mark.parametrize("name", SCENARIO_NAMES)
@pytest.mark.parametrize("concept", ["mfg", "mfc"])
@pytest.mark.parametrize("method", [m for m in METHODS if m != "decoupling"])
def test_methods_agree(all_solutions, name, concept, method):
    """Grid methods match the adaptive decoupling reference to 1e-6 (CN error is O(h^2) ~ 1e-7 at K=2000)."""
    ref = all_solutions[name, concept, "decoupling"]
    sol = all_solutions[name, concept, method]
    assert sol.J == pytest.approx(ref.J, rel=1e-6)
    scale = np.max(np.abs(ref.eta))
    assert np.max(np.abs(sol.eta - ref.eta)) <= 1e-6 * scale


@pytest.mark.parametrize("name", SCENARIO_NAMES)
@pytest.mark.parametrize("concept", ["mfg", "mfc"])
@pytest.mark.parametrize("method", METHODS)
def test_residuals_small(all_solutions, name, concept, method):
    """Each solution satisfies its own equations: discrete ones to round-off, the ODEs to tolerance."""
    sol = all_solutions[name, concept, method]
    bound = 1e-9 if method != "decoupling" else 1e4 * RTOL   # decoupling: adaptive tolerance + Simpson O(h^5)
    assert sol.residual < bound


def test_grid_methods_second_order():
    """Halving h divides the CN error by 4 (the discrete methods converge at order 2)."""
    model = scenario_model("paper")
    ref = solve_dense(model, "mfg").J
    e1 = abs(solve(model, concept="mfg", method="direct", steps=200).J - ref)
    e2 = abs(solve(model, concept="mfg", method="direct", steps=400).J - ref)
    assert np.log2(e1 / e2) == pytest.approx(2.0, abs=0.1)


def test_newton_converges_quadratically(all_solutions):
    d = all_solutions["paper", "mfg", "newton"].differences
    # quadratic convergence: log d_{j+1} ~ 2 log d_j once in the basin (checked on the middle steps)
    assert len(d) <= 8
    assert d[2] < d[1] ** 1.5


def test_decoupling_mfc_matches_mean_riccati():
    """MFC: phi + K equals Pi of the mean Riccati equation solved on its own (second derivation)."""
    from scipy.integrate import solve_ivp

    for name in SCENARIO_NAMES:
        model = scenario_model(name)
        n = model.n
        sol = solve_dense(model, "mfc")
        r = solve_ivp(lambda t, y: -eq.mean_riccati_rhs(model, y.reshape(n, n)).ravel(), (model.T, 0),
                      eq.mean_riccati_terminal(model).ravel(), method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
        t = np.linspace(0, model.T, 7)
        Pi = np.moveaxis(r.sol(t), -1, 0).reshape(-1, n, n)
        np.testing.assert_allclose(sol.phi(t) + sol.K(t), Pi, rtol=1e-8, atol=1e-8 * np.max(np.abs(Pi)))


# ------------------------------------------------------- payoff, optimality
@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_payoff_equals_moment_cost(name):
    """Closed-form payoffs equal the policy cost from the moment equations (independent route)."""
    model = scenario_model(name)
    for policy, concept in (("mfg-feedback", "mfg"), ("mfc-feedback", "mfc")):
        J_moment = limit_cost(model, build_policy(model, policy))
        assert J_moment == pytest.approx(solve_dense(model, concept).J, rel=1e3 * RTOL)
    if not model.has_common_noise:   # then the deterministic-offset policies are the same policies
        assert limit_cost(model, build_policy(model, "mfg")) == pytest.approx(solve_dense(model, "mfg").J, rel=1e3 * RTOL)


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_mfc_is_optimal_against_perturbed_feedbacks(name):
    """The MFC feedback's social cost is below that of perturbed affine feedbacks (exact costs)."""
    model = scenario_model(name)
    base = build_policy(model, "mfc-feedback")
    J0 = limit_cost(model, base)
    rng = np.random.default_rng(12345)
    K0, L0, k0 = base.sample(np.linspace(0, model.T, 5))
    scale_K = max(1e-3, np.max(np.abs(K0)))
    scale_k = max(1e-3, np.max(np.abs(k0)), scale_K * np.max(np.abs(model.x0)))
    for trial in range(6):
        eps = 0.05 if trial % 2 else 0.01
        dK = eps * scale_K * rng.standard_normal((model.m, model.n))
        dL = eps * scale_K * rng.standard_normal((model.m, model.n))
        dk = eps * scale_k * rng.standard_normal(model.m)
        J1 = limit_cost(model, base.shifted(dK, dL, dk))
        # the gain is second order in eps; far above the ODE tolerance 1e3 * RTOL * J0
        assert J1 > J0 * (1 + 1e3 * RTOL), f"trial {trial}: perturbed cost {J1} <= optimum {J0}"
    # and the MFG equilibrium is not better than the social optimum
    assert limit_cost(model, build_policy(model, "mfg-feedback")) >= J0


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_poa_at_least_one(name):
    p = price_of_anarchy(scenario_model(name))
    assert p.poa >= 1.0
    for b in p.blocks:
        assert b["poa"] >= 1.0 - 1e3 * RTOL


def test_blocks_add_up_paper():
    """The paper model splits into the pointing and LoS blocks; their payoffs sum to the total."""
    model = scenario_model("paper")
    assert state_blocks(model) == [[0], [1]]
    p = price_of_anarchy(model)
    assert sum(b["J_mfg"] for b in p.blocks) == pytest.approx(p.J_mfg, rel=1e3 * RTOL)
    assert sum(b["J_mfc"] for b in p.blocks) == pytest.approx(p.J_mfc, rel=1e3 * RTOL)
    # the LoS is not controlled: the equilibrium and the optimum cost the same there
    assert p.blocks[1]["poa"] == pytest.approx(1.0, rel=1e3 * RTOL)


# --------------------------------------------------------------- failures
def test_riccati_blowup_is_an_error():
    """A strong coupling target S drives the MFG decoupling Riccati to -infinity before t=0."""
    model = LQModel(A=[[0.0]], B=[[1.0]], Gamma=[[0.0]], D=[[0.1]], D0=np.zeros((1, 0)), Q=[[0.0]], Qbar=[[10.0]],
                    Q_T=[[0.0]], Qbar_T=[[10.0]], R=[[0.1]], S=[[5.0]], S_T=[[5.0]], x0=[1.0], Sigma0=[[0.0]], T=5.0,
                    C=[[1.0]])
    with pytest.raises(SolverError, match="blew up"):
        solve(model, concept="mfg", method="decoupling")


def test_fixed_point_nonconvergence_is_an_error():
    with pytest.raises(SolverError, match="did not converge"):
        solve(scenario_model("paper"), concept="mfc", method="fixed-point", max_iter=3)


def test_bad_method_and_steps():
    model = scenario_model("scalar")
    with pytest.raises(SolverError, match="method"):
        solve(model, concept="mfg", method="magic")
    with pytest.raises(SolverError, match="steps"):
        solve(model, concept="mfg", steps=1)


# ---------------------------------------------------------------------- CLI
def test_cli_solve_json(root, capsys):
    assert main(["solve", str(root / "scenarios" / "paper.toml"), "--json", "--steps", "400"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("J_mfg", "J_mfc", "poa", "method", "steps"):
        assert key in out
    for concept in ("mfg", "mfc"):
        assert {"iterations", "residual"} <= set(out[concept])
    ref = solve_dense(scenario_model("paper"), "mfg").J
    assert out["J_mfg"] == pytest.approx(ref, rel=1e-12)
    assert out["poa"] == pytest.approx(out["J_mfg"] / out["J_mfc"])


@pytest.mark.parametrize("method", ["fixed-point", "newton", "direct"])
def test_cli_solve_methods_and_plot(root, tmp_path, capsys, method):
    png = tmp_path / "s.png"
    assert main(["solve", str(root / "scenarios" / "scalar.toml"), "--method", method, "--steps", "200",
                 "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "PoA" in text and png.stat().st_size > 10_000
