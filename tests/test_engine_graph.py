"""The Monte Carlo engine on an interaction graph (simulate(..., network=...)).

Anchors: the complete graph keeps today's O(N) path bitwise; the graph kernels run on a complete
adjacency agree with that path to rounding under the same random numbers; with given noise the
engine equals a plain numpy Euler-Maruyama written here (agent by agent through the dense
weights); the numbers do not depend on threads, drivers or batches; and Monte Carlo matches the
exact per-agent costs on a graph (beamswarm.exact.graph_exact_cost at the run's dt) in one
Bonferroni test.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats

from beamswarm.engine import CHUNK, SimulationNoise, concat_results, simulate
from beamswarm.errors import ModelError, SimulationError
from beamswarm.exact import graph_exact_cost
from beamswarm.network import NetworkSpec, as_network
from beamswarm.policy import build_policy
from conftest import paper_model

SEED = 20240702
#: Relative rounding between the graph kernels and another order of the same sums (see
#: tests/test_engine.py's ROUNDING).
ROUNDING = 1e-12
PER_REPLICATE = ("cost", "cost_agent0", "mean_T", "mean_paths", "theta_sq_paths", "power_paths", "final_states",
                 "cost_agents")
AVERAGES = ("mean_avg", "mean_second", "theta_mean", "theta_sq_mean", "power_mean", "cost_agents_mean",
            "cost_agents_stderr")
RING = NetworkSpec(kind="ring", degree=2)
ER = NetworkSpec(kind="erdos-renyi", p=0.2, seed=3)


def common_noise_model():
    """Paper model with common noise on the LoS and a random start (every term on)."""
    return paper_model(D=[[0.7, 0.0], [0.0, 0.5]], D0=[[0.1], [0.4]], Sigma0=np.diag([2.0, 1.0]))


def assert_bitwise(a, b, names=PER_REPLICATE + AVERAGES, context=""):
    for name in names:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), f"{name}: one result lacks it {context}"
        if x is not None:
            assert np.array_equal(x, y, equal_nan=True), f"{name} differs {context} (seed {SEED})"


def assert_rounding(got, want, what):
    want = np.asarray(want)
    scale = float(np.max(np.abs(want))) if want.size else 0.0
    np.testing.assert_allclose(got, want, rtol=ROUNDING, atol=ROUNDING * scale, err_msg=f"{what} (seed {SEED})")


# ----------------------------------------------------------------------------- numpy oracle
def numpy_on_graph(model, W, policy, deviator, noise, steps):
    """Euler-Maruyama on a graph in plain numpy from given increments: per-agent costs (R, N),
    final states (R, N, n) and the empirical mean at every step (R, steps + 1, n)."""
    dt = model.T / steps
    t = np.arange(steps) * dt
    gains = [policy.sample(t), (deviator or policy).sample(t)]
    x = noise.x_init.copy()
    R, N, n = x.shape
    J = np.zeros((R, N))
    means = [x.mean(axis=1)]
    who = np.zeros(N, dtype=int)
    who[0] = 1

    def stage(x, xb, Q, Qbar, S):
        e = x - xb @ S.T
        return np.einsum("rki,ij,rkj->rk", x, Q, x) + np.einsum("rki,ij,rkj->rk", e, Qbar, e)

    for i in range(steps):
        xb = np.einsum("kj,rja->rka", W, x)
        K = np.stack([gains[w][0][i] for w in who])
        L = np.stack([gains[w][1][i] for w in who])
        k = np.stack([gains[w][2][i] for w in who])
        u = -np.einsum("kjl,rkl->rkj", K, x) - np.einsum("kjl,rkl->rkj", L, xb) - k
        J += 0.5 * dt * (stage(x, xb, model.Q, model.Qbar, model.S) + np.einsum("rka,ab,rkb->rk", u, model.R, u))
        dW0 = np.zeros((R, 1, model.q0)) if noise.dW0 is None else noise.dW0[:, i, None, :]
        x = (x + dt * (x @ model.A.T + u @ model.B.T + xb @ model.Gamma.T) + noise.dW[:, i] @ model.D.T
             + dW0 @ model.D0.T)
        means.append(x.mean(axis=1))
    xb = np.einsum("kj,rja->rka", W, x)
    J += 0.5 * stage(x, xb, model.Q_T, model.Qbar_T, model.S_T)
    return J, x, np.stack(means, axis=1)


def given_noise(model, R, steps, N, rng):
    dt = model.T / steps
    own = ~np.array(model.shared, dtype=bool)
    x_init = np.broadcast_to(model.x0, (R, N, model.n)).copy()
    x_init[..., own] += rng.standard_normal((R, N, int(own.sum())))
    return SimulationNoise(dW=rng.standard_normal((R, steps, N, model.q)) * np.sqrt(dt),
                           dW0=rng.standard_normal((R, steps, model.q0)) * np.sqrt(dt) if model.q0 else None,
                           x_init=x_init)


@pytest.mark.parametrize("shared", [False, True], ids=["own-los", "shared-los"])
def test_engine_equals_numpy_oracle_with_given_noise(shared):
    """Erdos-Renyi graph (irregular, isolated agents on self-loops), agent 0 deviating: every
    agent's cost, the final states and the mean on the save grid equal the oracle to rounding."""
    model = common_noise_model() if not shared else paper_model(True)
    policy = build_policy(model, "mfg-feedback")
    deviator = policy.shifted(dk=[3.0], name="deviator")
    N, R, steps = 17, 3, 9
    net = NetworkSpec(kind="erdos-renyi", p=0.2, seed=3, isolated="self").build(N)   # two agents see themselves
    assert net.n_isolated > 0
    noise = given_noise(model, R, steps, N, np.random.default_rng(SEED))
    res = simulate(model, policy, n_agents=N, replicates=R, steps=steps, noise=noise, deviator=deviator,
                   network=net, save_every=1, return_final_states=True)
    J, xT, means = numpy_on_graph(model, net.dense_weights(), policy, deviator, noise, steps)
    assert_rounding(res.cost_agents, J, "per-agent costs")
    assert_rounding(res.cost, J.mean(axis=1), "per-agent average cost")
    assert_rounding(res.cost_agent0, J[:, 0], "agent 0's cost")
    assert_rounding(res.final_states, xT, "final states")
    assert_rounding(res.mean_paths, means, "mean on the save grid")
    theta = xT @ model.C.T
    assert_rounding(res.theta_sq_paths[:, -1], np.mean(np.sum(theta ** 2, axis=2), axis=1), "|theta_T|^2")
    assert res.network["label"] == "erdos-renyi(p=0.2)" and res.normals == 0


def test_specialised_graph_passes_match_the_generic_pass_bitwise():
    """make_graph_pass compiled for fixed sizes (each case of SPECIALISED, which graph_pass picks)
    does the generic pass's arithmetic: states, costs and save-time sums equal bit for bit."""
    from beamswarm.engine._graph_runner import graph_arrays
    from beamswarm.engine._kernels import graph as kg
    from beamswarm.engine._plan import _Plan

    g = np.random.default_rng(SEED)
    N, steps = 23, 4
    graph = graph_arrays(NetworkSpec(kind="erdos-renyi", p=0.2, seed=3, isolated="self").build(N))
    for model, case in ((common_noise_model(), (2, 2, 2, 1)), (paper_model(True), (1, 1, 2, 1))):
        policy = build_policy(model, "mfg")
        plan = _Plan(model, policy, policy.shifted(dk=[1.0]), N, steps, 1, False, False)
        assert (plan.no, plan.qo, plan.n, plan.m) == case and case in kg.SPECIALISED
        gb = kg.new_graph_batch(2, N, plan.no, plan.n, plan.nchunks, g.standard_normal((2, N)),
                                np.zeros((2, plan.n_saves, plan.grid_width)), np.zeros((2, 5)),
                                np.full(2, -1, dtype=np.int64))
        gb.x[...] = 10.0 * g.standard_normal(gb.x.shape)
        gb.shared[...] = g.standard_normal(gb.shared.shape)
        gb.noise[...] = g.standard_normal(gb.noise.shape)
        z = g.standard_normal((2, 1, N, plan.qo))
        for terminal, save in ((False, False), (False, True), (True, True)):
            generic, special = (kg.GraphBatch(*(a.copy() for a in gb)) for _ in range(2))
            kg.graph_pass_generic(plan.kernel_model, plan.kernel_plan, graph, generic, 2, 0, 2, 0, z, 0, 0, terminal,
                                  save)
            kg.graph_pass(kg.graph_spec(*case), plan.kernel_model, plan.kernel_plan, graph, special, 2, 0, 2, 0, z, 0, 0, terminal, save)
            what = f"case {case}, terminal={terminal}, save={save} (seed {SEED})"
            for name in ("x", "cost", "part"):
                assert np.array_equal(getattr(generic, name), getattr(special, name)), f"{name}: {what}"
            assert not np.array_equal(generic.cost, gb.cost), what


# ----------------------------------------------------------------------------- complete graph
def test_complete_graph_is_todays_path_bitwise():
    model = common_noise_model()
    kw = dict(n_agents=12, replicates=5, steps=10, rng=SEED, deviator=build_policy(model, "mfg").shifted(dk=[1.0]))
    plain = simulate(model, "mfg-feedback", **kw)
    full = np.ones((12, 12)) - np.eye(12)
    for network in (None, NetworkSpec(kind="complete"), as_network(None, 12), full, sp.csr_matrix(2.0 * full),
                    NetworkSpec(kind="ring", degree=12)):
        other = simulate(model, "mfg-feedback", network=network, **kw)
        assert_bitwise(plain, other, context=f"with network={type(network).__name__}")
        assert other.network is None and other.cost_agents_mean is None


def test_graph_kernels_on_a_complete_adjacency_agree_with_the_leave_one_out_path(monkeypatch):
    """Forced through the graph kernels, the complete graph draws the same normals and gives the
    O(N) path's numbers to rounding; the shared state is stepped with the same arithmetic (bitwise)."""
    sim = importlib.import_module("beamswarm.engine.simulation")
    for model, policy in ((common_noise_model(), "mfg-feedback"), (paper_model(True), "mfg")):
        kw = dict(n_agents=9, replicates=6, steps=12, rng=SEED, save_every=3,
                  deviator=build_policy(model, "mfg").shifted(dk=[2.0]))
        plain = simulate(model, policy, **kw)
        net = as_network(np.ones((9, 9)) - np.eye(9))
        monkeypatch.setattr(sim, "_interaction_graph", lambda network, n_agents: net)
        forced = simulate(model, policy, network=net, **kw)
        monkeypatch.undo()
        assert forced.network is not None and forced.normals == plain.normals
        for name in ("cost", "cost_agent0", "mean_T", "mean_paths", "theta_sq_paths", "power_paths"):
            assert_rounding(getattr(forced, name), getattr(plain, name), f"{name} ({model.name})")
        shr = np.flatnonzero(model.shared)
        assert np.array_equal(forced.mean_T[:, shr], plain.mean_T[:, shr]), "the shared state differs"


# ----------------------------------------------------------------------------- reproducibility
def test_threads_drivers_and_batches_do_not_change_the_numbers():
    """Two agent chunks on a ring: 4 replicates whole on one thread, chunk-parallel on two threads
    (4 < 4 x 2), and as two halves; all bitwise equal."""
    model = paper_model(True, Sigma0=np.diag([0.5, 0.0]))
    net = NetworkSpec(kind="ring", degree=4).build(CHUNK + 37)
    kw = dict(n_agents=CHUNK + 37, steps=3, rng=SEED, save_every=1, network=net,
              deviator=build_policy(model, "mfg").shifted(dk=[2.0]))
    whole = simulate(model, "mfg", replicates=4, threads=1, **kw)
    chunked = simulate(model, "mfg", replicates=4, threads=2, **kw)
    assert_bitwise(whole, chunked, context="between the whole-replicate and the chunk-parallel drivers")
    halves = concat_results([simulate(model, "mfg", replicates=2, threads=2, **kw),
                             simulate(model, "mfg", replicates=2, replicate_offset=2, threads=1, **kw)])
    assert_bitwise(whole, halves, context="between one call and two halves")


def test_small_runs_on_two_threads_and_pooled_agent_costs():
    model = common_noise_model()
    kw = dict(n_agents=11, steps=6, rng=SEED, network=RING)
    one = simulate(model, "mfg-feedback", replicates=10, threads=1, **kw)
    assert_bitwise(one, simulate(model, "mfg-feedback", replicates=10, threads=2, **kw), context="threads 1 and 2")
    parts = [simulate(model, "mfg-feedback", replicates=4, **kw),
             simulate(model, "mfg-feedback", replicates=6, replicate_offset=4, **kw)]
    assert_bitwise(one, concat_results(parts), context="between one call and two parts")
    from dataclasses import replace

    pooled = concat_results([replace(p, cost_agents=None) for p in parts])   # from each part's mean and s.e.
    assert pooled.cost_agents is None
    assert_rounding(pooled.cost_agents_mean, one.cost_agents_mean, "pooled mean")
    np.testing.assert_allclose(pooled.cost_agents_stderr, one.cost_agents_stderr, rtol=1e-9)
    df = one.to_pandas()
    assert len(df[df.quantity == "cost_agent"]) == 11 and "ring(degree=2)" in one.summary()


def test_errors_name_the_field():
    model = paper_model()
    with pytest.raises(SimulationError, match="coupling.*ring"):
        simulate(model, "mfg", n_agents=6, replicates=2, steps=2, coupling=True, network=RING)
    with pytest.raises(ModelError, match="N = 8.*asks for 6"):
        simulate(model, "mfg", n_agents=6, replicates=2, steps=2, network=RING.build(8))
    # coupling on the complete graph is still fine
    assert simulate(model, "mfg", n_agents=6, replicates=2, steps=2, coupling=True,
                    network=NetworkSpec(kind="complete")).chaos_T is not None


# ----------------------------------------------------------------------------- Monte Carlo vs exact
ALPHA = 0.01
CASES = [(RING, 20, 11), (ER, 50, 12), (NetworkSpec(kind="geometric", radius=0.3, seed=2, isolated="self"), 30, 13)]


def joint_test(res, ex, what):
    """Per-agent costs, their average and the mean at T against the exact Euler expectation at the
    run's dt, one Bonferroni test at family level ALPHA."""
    R = res.replicates
    J = res.cost_agents
    z = np.concatenate([(J.mean(0) - ex.J_agents) / (J.std(0, ddof=1) / np.sqrt(R)),
                        (res.mean_T.mean(0) - ex.mean[-1]) / (res.mean_T.std(0, ddof=1) / np.sqrt(R)),
                        [(res.cost_mean - ex.J_population) / res.cost_stderr]])
    p = 2 * stats.norm.sf(np.abs(z))
    level = ALPHA / p.size
    assert p.min() >= level, (f"{what}, seed {res.seed}: smallest p = {p.min():.3g} < {level:.3g} "
                              f"(|z| max {np.abs(z).max():.2f}, {p.size} checks)")


@pytest.mark.parametrize("spec, N, seed", CASES, ids=["ring", "erdos-renyi", "geometric"])
def test_monte_carlo_matches_exact_per_agent(spec, N, seed):
    """Ring N=20 (degree 2), Erdos-Renyi N=50 (p=0.2), geometric N=30: at R = 1500 and 20 steps,
    the exact expectation of this estimator at its own dt (no dt bias to allow for)."""
    model = common_noise_model()
    net = spec.build(N)
    steps = 20
    ex = graph_exact_cost(model, "mfg-feedback", network=net, steps=steps)
    res = simulate(model, "mfg-feedback", n_agents=N, replicates=1500, steps=steps, rng=seed, network=net, threads=2)
    joint_test(res, ex, f"{net.label} N={N}")
    assert np.ptp(ex.J_agents) > 0 or spec.kind == "ring"


def test_shared_los_on_a_ring_matches_exact():
    model = paper_model(True, Sigma0=np.diag([1.0, 0.0]))
    net = RING.build(20)
    steps = 20
    ex = graph_exact_cost(model, "mfg-feedback", network=net, steps=steps)
    res = simulate(model, "mfg-feedback", n_agents=20, replicates=1500, steps=steps, rng=14, network=net)
    joint_test(res, ex, "shared LoS on ring(degree=2) N=20")
    complete = simulate(model, "mfg-feedback", n_agents=20, replicates=1500, steps=steps, rng=14)
    assert np.array_equal(res.mean_T[:, 1], complete.mean_T[:, 1]), "one shared LoS per replicate, as on K_N"


# ----------------------------------------------------------------------------- compare and CLI
def test_compare_on_a_ring_threads_the_network_to_engine_and_theory():
    from beamswarm.comparison import compare

    model = paper_model()
    cmp = compare(model, "mfg", n_agents=12, replicates=300, steps=20, rng=15, network=RING)
    ex = graph_exact_cost(model, "mfg", network=RING.build(12))
    d = cmp.to_dict()
    assert cmp.consistent, cmp.summary()
    assert d["cost_exact_finite_n"] == pytest.approx(ex.J_population, rel=1e-12)
    assert np.allclose(d["cost_exact_agents"], ex.J_agents, rtol=1e-12)
    assert d["network"]["label"] == "ring(degree=2)" and len(d["cost_agents_mean"]) == 12
    assert [c.component for c in cmp.checks if c.quantity == "cost_agent"] == [str(k) for k in range(12)]
    assert d["exploitability"] >= 0.0 and "exploitability_mean" in d
    assert "over the agents of ring(degree=2)" in cmp.summary()
    from beamswarm.testing import reproduce_command

    assert "network=network" in reproduce_command(cmp, scenario="scenarios/paper.toml")
    with pytest.raises(ModelError, match="coupling"):
        compare(model, "mfg", n_agents=12, replicates=3, steps=2, network=RING, coupling=True)
    with pytest.raises(ModelError, match="best-response"):
        compare(model, "mfg", n_agents=12, replicates=3, steps=2, network=RING, deviator="best-response")


def test_compare_on_the_complete_graph_keeps_todays_numbers_and_lists_the_agents():
    from beamswarm.comparison import compare

    model = paper_model()
    kw = dict(n_agents=6, replicates=20, steps=10, rng=16)
    plain = compare(model, "mfg", **kw).to_dict()
    explicit = compare(model, "mfg", network=NetworkSpec(kind="complete"), **kw).to_dict()
    for key, value in plain.items():
        if key not in ("wall_time_s", "agent_steps_per_s"):
            assert np.array_equal(explicit[key], value) if key != "checks" else explicit[key] == value, key
    assert explicit["network"]["kind"] == "complete" and len(explicit["cost_exact_agents"]) == 6
    assert explicit["cost_exact_agents"][0] == pytest.approx(plain["cost_exact_finite_n"], rel=1e-12)


def test_graph_exploitability_is_omitted_past_the_limit(monkeypatch):
    compare_module = importlib.import_module("beamswarm.comparison")   # the module, not the function
    reference = importlib.import_module("beamswarm.exact.reference")   # where exact_reference reads its limit
    monkeypatch.setattr(reference, "GRAPH_EXPLOITABILITY_LIMIT", 10)
    cmp = compare_module.compare(paper_model(), "mfg", n_agents=8, replicates=5, steps=4, rng=17, network=RING)
    d = cmp.to_dict()
    assert "exploitability" not in d and "N n = 16 > 10" in d["exploitability_note"]


def test_cli_simulate_reads_the_scenario_network_and_the_override(root, capsys):
    import json

    from beamswarm.cli import main
    from beamswarm.model import load_scenario

    path = str(root / "scenarios" / "paper_ring.toml")
    args = ["simulate", path, "--agents", "10", "--replicates", "20", "--steps", "10", "--seed", "3", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    model = load_scenario(path).model
    ex = graph_exact_cost(model, "mfg", network=RING.build(10))
    assert out["cost_exact_finite_n"] == pytest.approx(ex.J_population, rel=1e-12)
    assert np.allclose(out["cost_exact_agents"], ex.J_agents, rtol=1e-12) and out["network"]["kind"] == "ring"
    assert main(args + ["--network", "ring:degree=4"]) == 0
    out4 = json.loads(capsys.readouterr().out)
    ex4 = graph_exact_cost(model, "mfg", network=NetworkSpec(kind="ring", degree=4).build(10))
    assert out4["cost_exact_finite_n"] == pytest.approx(ex4.J_population, rel=1e-12)
    assert main(args + ["--network", "complete"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert plain["network"]["kind"] == "complete" and "cost_agents_mean" not in plain
    with pytest.raises(SystemExit) as exc:
        main(args + ["--network", "ring:degre=4"])
    assert exc.value.code == 2 and "degre" in capsys.readouterr().err


def test_bench_numpy_baseline_on_a_graph_is_the_same_scheme():
    """Without noise both are deterministic: the sparse numpy baseline reproduces the graph path."""
    from beamswarm.engine.bench import numpy_euler

    model = paper_model(D=np.zeros((2, 1)), Sigma0=np.zeros((2, 2)))
    policy = build_policy(model, "mfg")
    net = ER.build(40)
    res = simulate(model, policy, n_agents=40, replicates=1, steps=10, rng=SEED, save_every=1, network=net)
    cost, power = numpy_euler(model, policy, n_agents=40, steps=10, rng=np.random.default_rng(SEED), save_every=1,
                              weights=net.weights)
    assert cost == pytest.approx(res.cost[0], rel=1e-12)
    assert power == pytest.approx(res.power_mean[-1], rel=1e-9)
