"""Acceptance tests of time-varying coefficients: closed form, four methods, recorded constants (derived tolerance),
Monte Carlo against the exact Euler expectation.

Closed form (scalar, Q = Qbar = 0). With ``G = B^2/R`` every Riccati equation of the problem is a
Bernoulli equation ``-p' = c(t) p - G(t) p^2``, so ``u = 1/p`` solves the linear ODE
``u' = c u - G`` and ``u(t) = e^{C(t)} [e^{-C(T)} u_T + int_t^T e^{-C(s)} G(s) ds]``, ``C' = c``:

* ``phi``: ``c = 2A``, ``phi_T = Q_T + Qbar_T``;
* ``Pi = phi + K`` (MFG): ``c = 2A + Gamma``, ``Pi_T = Q_T + Qbar_T(1 - S_T)``;
* ``Pi`` (MFC): ``c = 2(A + Gamma)``, ``Pi_T = Q_T + Qbar_T(1 - S_T)^2``;
* the mean ``eta' = (A + Gamma - G Pi) eta = (-a + u'/u) eta`` (``a = A`` MFG, ``A + Gamma`` MFC),
  so ``eta = x0 (u/u_0) e^{-int_0^t a}``, no further quadrature.

Then ``J_MFG = 1/2 x0^2 (2 Pi_0 - phi_0) + zeta_0 + 1/2 phi_0 Sigma0 + int rho phi`` with
``zeta_0 = 1/2 S_T^2 Qbar_T eta_T^2 + int (Gamma K - G K^2/2) eta^2`` and
``J_MFC = 1/2 x0^2 Pi_0 + 1/2 phi_0 Sigma0 + int rho phi``, ``rho = D^2/2`` (scipy quad).
"""

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad

from beamswarm.comparison import compare
from beamswarm.errors import ModelError, ScenarioError
from beamswarm.meanfield import METHODS, solve
from beamswarm.meanfield.decoupling import RTOL
from beamswarm.model import LQModel, TimeVaryingLQModel, load_scenario
from beamswarm.model.scenario import scenario_from_data

X0, SIG0, QT, QBT, ST, GAM = 1.0, 0.04, 1.0, 0.5, 0.8, 0.3
A_TAB = {"t": [0.0, 0.5, 1.0], "values": [0.5, 2.0, 0.5]}
B_TAB = {"t": [0.0, 0.6], "values": [1.0, 1.5], "interpolation": "previous"}
R_TAB = {"t": [0.0, 1.0], "values": [1.0, 2.0]}
D_TAB = {"t": [0.0, 1.0], "values": [0.3, 0.6]}
POINTS = [0.5, 0.6]


def closed_form_model(**tables):
    base = LQModel(A=[[0.5]], B=[[1.0]], Gamma=[[GAM]], D=[[0.3]], D0=np.zeros((1, 0)), Q=[[0.0]], Qbar=[[0.0]],
                   Q_T=[[QT]], Qbar_T=[[QBT]], R=[[1.0]], S=[[1.0]], S_T=[[ST]], x0=[X0], Sigma0=[[SIG0]], T=1.0,
                   C=[[1.0]])
    return TimeVaryingLQModel(base, {"A": A_TAB, "B": B_TAB, "R": R_TAB, "D": D_TAB, **tables})


def lin(tab, t):
    return float(np.interp(t, tab["t"], tab["values"]))


def B(t):
    return 1.0 if t < 0.6 else 1.5


def G(t):
    return B(t) ** 2 / lin(R_TAB, t)


def int_A(t):
    """Exact ``int_0^t A`` of the piecewise-linear A."""
    ts = np.array(A_TAB["t"])
    knots = np.append(ts[ts < t], t)
    vals = np.interp(knots, A_TAB["t"], A_TAB["values"])
    return float(np.sum(0.5 * (vals[1:] + vals[:-1]) * np.diff(knots)))


class Bernoulli:
    """``u = 1/p`` for ``-p' = c p - G p^2`` with ``c = alpha A + beta``."""

    def __init__(self, alpha, beta, pT):
        self.C = lambda t: alpha * int_A(t) + beta * t
        self.uT = 1.0 / pT

    def u(self, t):
        tail, _ = quad(lambda s: math.exp(-self.C(s)) * G(s), t, 1.0, points=[p for p in POINTS if t < p],
                       epsabs=0.0, epsrel=1e-13, limit=200)
        return math.exp(self.C(t)) * (math.exp(-self.C(1.0)) * self.uT + tail)

    def p(self, t):
        return 1.0 / self.u(t)


PHI = Bernoulli(2.0, 0.0, QT + QBT)
PI_MFG = Bernoulli(2.0, GAM, QT + QBT * (1 - ST))
PI_MFC = Bernoulli(2.0, 2 * GAM, QT + QBT * (1 - ST) ** 2)


def integral(f):
    return quad(f, 0.0, 1.0, points=POINTS, epsabs=0.0, epsrel=1e-12, limit=200)[0]


def closed_form_J():
    phi0 = PHI.p(0.0)
    noise = 0.5 * phi0 * SIG0 + integral(lambda t: 0.5 * lin(D_TAB, t) ** 2 * PHI.p(t))
    u0 = PI_MFG.u(0.0)

    def eta(t):
        return X0 * PI_MFG.u(t) / u0 * math.exp(-int_A(t))

    def zeta_rate(t):
        K = PI_MFG.p(t) - PHI.p(t)
        return (GAM * K - 0.5 * G(t) * K * K) * eta(t) ** 2

    zeta0 = 0.5 * ST ** 2 * QBT * eta(1.0) ** 2 + integral(zeta_rate)
    J_mfg = 0.5 * X0 ** 2 * (2 * PI_MFG.p(0.0) - phi0) + zeta0 + noise
    J_mfc = 0.5 * X0 ** 2 * PI_MFC.p(0.0) + noise
    return J_mfg, J_mfc


def test_closed_form_phi_and_payoffs_to_1e_8():
    model = closed_form_model()
    J_mfg, J_mfc = closed_form_J()
    mfg = solve(model, concept="mfg", method="decoupling", steps=200)
    mfc = solve(model, concept="mfc", method="decoupling", steps=200)
    for i in (0, 50, 100, 119, 120, 121, 150, 199):
        t = mfg.times[i]
        assert mfg.phi[i, 0, 0] == pytest.approx(PHI.p(t), rel=1e-8), t
        assert (mfg.phi[i, 0, 0] + mfg.chi[i, 0] / mfg.eta[i, 0]) == pytest.approx(PI_MFG.p(t), rel=1e-8), t
    assert mfg.J == pytest.approx(J_mfg, rel=1e-8)
    assert mfc.J == pytest.approx(J_mfc, rel=1e-8)
    assert mfg.J != pytest.approx(mfc.J, rel=1e-3)    # the coupling matters


def load_scenario_text_model():
    """The closed-form model with more schedules, all continuous (linear), so that Crank-Nicolson keeps
    its order 2 (a ``"previous"`` jump between grid points would cost it one order)."""
    return closed_form_model(B={"t": [0.0, 0.6, 1.0], "values": [1.0, 1.5, 1.2]}, Q={"t": [0.0, 1.0],
                                                                                        "values": [0.5, 2.0]},
                             Qbar={"t": [0.0, 0.4, 1.0], "values": [0.0, 1.0, 0.2]})


@pytest.mark.parametrize("concept", ["mfg", "mfc"])
def test_four_methods_agree_within_their_discretisation_error(concept):
    """Grid methods at K and 2K: Richardson's estimate ``|J_K - J_2K| / 3`` (order 2) bounds the
    error of ``J_2K``; the decoupling reference (rtol 1e-11) must lie within 3x that plus 1e-9 |J|."""
    model = load_scenario_text_model()
    ref = solve(model, concept=concept, method="decoupling", steps=400)
    assert ref.residual < 1e-7
    for method in METHODS[1:]:
        coarse = solve(model, concept=concept, method=method, steps=200)
        fine = solve(model, concept=concept, method=method, steps=400)
        assert fine.success and coarse.success
        est = abs(coarse.J - fine.J) / 3.0
        err = abs(fine.J - ref.J)
        assert err <= 3.0 * est + 1e-9 * abs(ref.J), (method, err, est)
        # the mean path too, against its own Richardson estimate on the common grid points
        est_eta = np.max(np.abs(coarse.eta - fine.eta[::2])) / 3.0
        err_eta = np.max(np.abs(fine.eta - ref.eta))
        assert err_eta <= 3.0 * est_eta + 1e-9 * (1.0 + np.max(np.abs(ref.eta))), (method, err_eta, est_eta)


def test_scenario_tables_and_validation():
    data = {"name": "tv", "T": 1.0,
            "model": {"A": {"t": [0.0, 0.5, 1.0], "values": [0.5, 2.0, 0.5], "interpolation": "linear"},
                      "B": 1.0, "Gamma": 0.3, "C": 1.0, "D": {"t": [0.0, 0.5], "values": [[[0.3]], [[0.5]]],
                                                             "interpolation": "previous"}, "divergence": 10.0},
            "cost": {"Q": 0.0, "Qbar": 0.0, "Q_T": 1.0, "Qbar_T": 0.5, "S_T": 0.8, "R": R_TAB},
            "initial": {"x0": [1.0]}}
    model = scenario_from_data(data).model
    np.testing.assert_allclose(model.coefficient("A", [0.25, 0.75]).ravel(), [1.25, 1.25])
    np.testing.assert_array_equal(model.coefficient("D", [0.49, 0.5]).ravel(), [0.3, 0.5])
    assert model.coefficient("R", 0.5)[0, 0] == 1.5
    bad = json.loads(json.dumps(data))
    bad["cost"]["R"] = {"t": [0.0, 0.5], "values": [1.0, -1.0]}
    with pytest.raises(ModelError, match=r"'R'.*positive definite.*t = 0.5"):
        scenario_from_data(bad)
    bad = json.loads(json.dumps(data))
    bad["model"]["rho"] = {"t": [0.0], "values": [0.1]}
    del bad["model"]["D"]
    with pytest.raises(ScenarioError, match="cannot vary"):
        scenario_from_data(bad)
    maneuver = load_scenario("scenarios/maneuver.toml").model
    assert set(maneuver.schedules) == {"A", "R"} and maneuver.shared == (False, True)


#: Tolerance of a number recorded in a file (tests/data/constant_baseline.json, recorded on another
#: CPU: an AVX-512 machine whose OpenBLAS ran its SkylakeX kernels), relative to the size of the
#: terms that formed it (:func:`_recorded_scale`). Every number here comes out of, or is driven by
#: gains from, an adaptive DOP853 integration at ``rtol = RTOL = 1e-11``: another BLAS kernel
#: rounds the right-hand side differently, the step controller may then accept another sequence
#: of steps, and two sequences that both meet the local tolerance differ by up to their global
#: errors, a small multiple of ``rtol`` on these stable (backward Riccati) problems. Measured on
#: this machine (AMD EPYC) with ``OPENBLAS_CORETYPE`` = Haswell, Sandybridge, Nehalem, Prescott
#: and SkylakeX, 1 and 2 threads: the paper's J spreads 1.5e-15 relative (no step flips), the
#: shared-LoS decoupling J 2.7e-12 (a flipped step: 0.27 rtol); the Monte Carlo numbers, from
#: the engine's own numba arithmetic, are bitwise equal, except where the gains enter. Ten times
#: ``rtol`` covers the global error; a regression (another dt convention, a lost term) moves
#: these numbers by 1e-6 or more.
RECORDED_RTOL = 10 * RTOL
_SKIP = ("wall_time_s", "agent_steps_per_s", "threads", "checks")


def _recorded_scale(key: str, record: dict) -> float:
    """The size of the terms a recorded number is formed from (its rounding is relative to that).

    Costs, their standard errors, the pathwise gap and the exploitability (differences of costs)
    are sums of stage costs of the size of the cost; squared tracking errors and the chaos distance
    are formed from states of the size of the mean, squared; the power factor ``h = exp(-a q)`` moves
    by ``a h dq <= a dq``."""
    mean_sq = float(np.sum(np.square(record["mean_T"])))
    if key.startswith(("cost", "exploitability")):
        return abs(record["cost_exact_discrete"])
    if key in ("theta_sq_T", "chaos_T"):
        return mean_sq
    if key == "power_T":
        return 2.0 / 10.0 ** 2 * mean_sq      # a = 2/div^2, div = 10 in both scenarios
    return None


def _assert_recorded(got, want, where, scale=None):
    """``got`` is the recorded ``want``: numbers within :data:`RECORDED_RTOL` of ``scale`` (default
    their own size), lists elementwise, everything else (ints, flags, names) exactly."""
    if isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want)):
            _assert_recorded(g, w, f"{where}[{i}]", scale)
    elif isinstance(want, float) and not isinstance(want, bool):
        size = abs(want) if scale is None else max(abs(want), scale)
        assert abs(got - want) <= RECORDED_RTOL * size, \
            f"{where}: {got!r} is not the recorded {want!r} (tolerance {RECORDED_RTOL:g} x {size:.3g})"
    else:
        assert got == want, where


def test_constant_scenarios_match_their_recorded_numbers(root):
    """The numbers recorded before time-varying coefficients existed (tests/data/constant_baseline.json),
    on another machine: each within :data:`RECORDED_RTOL` of the size of its terms; counts, seeds and
    verdicts exactly."""
    from beamswarm.cli._common import dump_json
    from beamswarm.meanfield import price_of_anarchy
    from beamswarm.policy import default_policy

    base = json.loads((root / "tests" / "data" / "constant_baseline.json").read_text())
    for key, name, method in (("solve_paper", "paper", "decoupling"), ("solve_shared_newton", "shared_los", "newton")):
        sc = load_scenario(root / "scenarios" / f"{name}.toml")
        poa = price_of_anarchy(sc.model, method=method, steps=sc.solver.get("steps"))
        for what, got in (("J_mfg", poa.mfg.J), ("J_mfc", poa.mfc.J), ("poa", poa.poa)):
            _assert_recorded(got, base[key][what], f"{key}.{what}")
    for key, name in (("sim_paper", "paper"), ("sim_shared", "shared_los")):
        sc = load_scenario(root / "scenarios" / f"{name}.toml")
        # the sampler the numbers were recorded with (the default sampler draws other numbers)
        cmp = compare(sc.model, default_policy(sc.model), n_agents=20, replicates=50, steps=50, rng=3, coupling=True,
                      threads=1, sampler="sfc64")
        got = json.loads(dump_json(cmp.to_dict()))
        want = base[key]
        common = sorted((set(want) & set(got)) - set(_SKIP))
        assert {"cost_mean", "cost_exact_discrete", "mean_T", "power_T", "cost_gap_mean", "normals"} <= set(common)
        for k in common:
            _assert_recorded(got[k], want[k], f"{key}.{k}", _recorded_scale(k, want))


def test_recorded_tolerance_can_fail():
    """The comparison rejects a number off by more than the tolerance, and a changed count."""
    record = {"cost_exact_discrete": 5.5e5, "mean_T": [143.0, 148.0], "cost_mean": 5.5e5, "normals": 10}
    _assert_recorded(5.5e5 * (1 + 0.5 * RECORDED_RTOL), 5.5e5, "cost_mean", _recorded_scale("cost_mean", record))
    with pytest.raises(AssertionError, match="not the recorded"):
        _assert_recorded(5.5e5 * (1 + 3 * RECORDED_RTOL), 5.5e5, "cost_mean", _recorded_scale("cost_mean", record))
    with pytest.raises(AssertionError):
        _assert_recorded(11, 10, "normals")


def test_monte_carlo_matches_exact_euler_on_the_maneuver(root):
    """One joint test, Bonferroni at family level 0.01 over the cost, agent 0's cost, the mean at T
    (per state) and the tracking error E|theta_T|^2 of the maneuver scenario."""
    seed, alpha = 20240611, 0.01
    sc = load_scenario(root / "scenarios" / "maneuver.toml")
    cmp = compare(sc.model, "mfg-feedback", n_agents=10, replicates=400, steps=40, rng=seed, threads=1)
    checks = [c for c in cmp.checks if c.quantity in ("cost", "cost_agent0", "mean_T", "theta_sq_T")]
    assert len(checks) >= 4
    level = alpha / len(checks)
    bad = [(c.quantity, c.component, c.z) for c in checks if not c.p_value > level]
    assert not bad, f"seed {seed}: Monte Carlo off its exact Euler value at level {level:.3g}: {bad}"
