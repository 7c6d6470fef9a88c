"""Sweeps: resumable and order independent; the variance-reduced gap is unbiased and resolves the gap."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from beamswarm.engine import simulate
from beamswarm.exact import exact_cost
from beamswarm.policy import build_policy
from beamswarm.stats import fit_power_law, z_quantile
from beamswarm.sweeps import SweepError, gap_control_variate, joint_gap_test, load_sweep, point_seed, run_sweep, sweep
from conftest import scenario_model

ALPHA = 0.01   # family-wise level of the statistical checks in this module (Bonferroni within each test)


def test_interrupt_and_resume_gives_the_same_table(root, tmp_path):
    scen = scenario_model("scalar")
    kw = dict(n_agents=[2, 3, 5], replicates=12, steps=10, rng=3, batch_size=6)
    run_sweep(scen, out=tmp_path / "whole", **kw)

    class Stop(Exception):
        pass

    def stop(N, b):
        raise Stop

    with pytest.raises(Stop):
        run_sweep(scen, out=tmp_path / "cut", _after_batch=stop, **kw)
    assert len(load_sweep(tmp_path / "cut")) == 0          # one of six batches done, no complete point yet
    assert len(list((tmp_path / "cut" / "points").glob("*.npz"))) == 1
    run_sweep(scen, out=tmp_path / "cut", **kw)
    whole = (tmp_path / "whole" / "sweep.csv").read_bytes()
    assert (tmp_path / "cut" / "sweep.csv").read_bytes() == whole


def test_point_independent_of_other_points(root, tmp_path):
    scen = scenario_model("scalar")
    a = run_sweep(scen, n_agents=[5, 2], replicates=8, steps=10, rng=9, out=tmp_path / "a").table
    b = run_sweep(scen, n_agents=[2], replicates=8, steps=10, rng=9, out=tmp_path / "b").table
    assert a[a.N == 2].reset_index(drop=True).equals(b)
    # the in-memory sweep computes the same units: the same table, bit for bit
    assert sweep(scen, n_agents=[5, 2], replicates=8, steps=10, rng=9).table.equals(a)
    assert point_seed(9, 2, 0) != point_seed(9, 5, 0) != point_seed(9, 2, 1)


def test_other_settings_refused(root, tmp_path):
    scen = scenario_model("scalar")
    run_sweep(scen, n_agents=[2], replicates=4, steps=5, out=tmp_path)
    with pytest.raises(SweepError, match="other settings"):
        run_sweep(scen, n_agents=[2], replicates=4, steps=6, out=tmp_path)
    with pytest.raises(SweepError, match="agents"):
        run_sweep(scen, n_agents=[1], replicates=4, steps=5, out=tmp_path / "x")
    assert not (tmp_path / "x").exists()     # settings are validated before anything is created


@pytest.fixture(scope="module", params=["paper", "shared_los"])
def coupled_runs(request):
    """mfg policy, K = 50: per-replicate naive and variance-reduced gaps at N = 10, 100, on the
    paper model and on its shared-LoS variant (common noise: the control variate uses the
    random limit mean m of every replicate, reported by the engine)."""
    model = scenario_model(request.param)
    pol = build_policy(model, "mfg")
    K, R = 50, 800
    J_inf = exact_cost(model, pol, n_agents=math.inf, steps=K).J_population
    out = {}
    for N, seed in ((10, 101), (100, 102)):
        res = simulate(model, pol, n_agents=N, replicates=R, steps=K, rng=seed, coupling=True, save_every=1)
        naive = res.cost - res.twin_cost
        ell = gap_control_variate(model, pol, steps=K, mean_paths=res.mean_paths, limit_paths=res.limit_paths)
        exact = exact_cost(model, pol, n_agents=N, steps=K).J_population - J_inf
        out[N] = (naive, ell, exact, seed)
    return out


def test_control_variate_estimator_unbiased(coupled_runs):
    """z-tests of the variance-reduced gap against the exact gap, Bonferroni over the N's (alpha 0.01)."""
    z_crit = z_quantile(1 - ALPHA / len(coupled_runs))
    for N, (naive, ell, exact, seed) in coupled_runs.items():
        g = naive - ell
        z = (g.mean() - exact) / (g.std(ddof=1) / np.sqrt(g.size))
        assert abs(z) <= z_crit, f"N={N} seed={seed}: gap {g.mean():.6g} vs exact {exact:.6g}, z={z:.2f}"
        # the control variate itself has mean zero
        z_ell = ell.mean() / (ell.std(ddof=1) / np.sqrt(ell.size))
        assert abs(z_ell) <= z_crit, f"N={N} seed={seed}: control variate mean z={z_ell:.2f}"


def test_control_variate_resolves_the_gap(coupled_runs):
    """The 95% CI half-width is a fraction of the gap, and the standard error falls like 1/N.

    The naive pathwise difference has a standard deviation O(N^{-1/2}); after the control
    variate it is O(1/N), like the gap: the slope of its log standard error in log N is -1,
    against -1/2 for the naive estimator (two N a decade apart; the slope's sampling error at
    R = 800 is about sqrt(2) * 0.025 / ln 10, far below the 0.5 that separates the two).
    """
    (n1, (a1, e1, x1, _)), (n2, (a2, e2, x2, _)) = sorted(coupled_runs.items())
    sd = lambda v: v.std(ddof=1)
    slope_cv = np.log(sd(a2 - e2) / sd(a1 - e1)) / np.log(n2 / n1)
    slope_naive = np.log(sd(a2) / sd(a1)) / np.log(n2 / n1)
    assert abs(slope_cv + 1.0) < 0.25 and abs(slope_naive + 0.5) < 0.25
    for N, (naive, ell, exact, seed) in coupled_runs.items():
        g = naive - ell
        half = 1.96 * sd(g) / np.sqrt(g.size)
        # the sample sd is itself an estimate: relative standard error sqrt((kurtosis - 1) / (4 R))
        # (delta method); the 20% requirement fails only when exceeded significantly (one-sided, ALPHA)
        kurtosis = np.mean((g - g.mean()) ** 4) / np.var(g) ** 2
        se_rel = np.sqrt((kurtosis - 1.0) / (4.0 * g.size))
        bound = 0.2 * abs(exact) * (1.0 + z_quantile(1 - ALPHA) * se_rel)
        assert half < bound, f"N={N} seed={seed}: CI half-width {half:.4g} vs 20% of the gap {0.2 * abs(exact):.4g}"


def test_joint_gap_test_and_fit():
    import pandas as pd

    from scipy import stats

    t = pd.DataFrame({"N": [2, 20], "replicates": [50, 50], "gap_mean": [1.0, 0.5], "gap_exact": [1.01, 0.5],
                      "gap_stderr": [0.01, 0.01]})
    joint = joint_gap_test(t, alpha=0.05)          # one Check per N, Student t with R - 1 dof, Holm
    assert joint.consistent and [c.component for c in joint.checks] == ["N=2", "N=20"]
    assert joint.checks[0].p_value == pytest.approx(2 * stats.t.sf(1.0, 49), rel=1e-12)
    assert joint.checks[0].adjusted_p_value == pytest.approx(2 * joint.checks[0].p_value, rel=1e-12)
    t.loc[0, "gap_mean"] = 1.2
    bad = joint_gap_test(t)                        # the default family level: beamswarm.checks.DEFAULT_ALPHA
    assert bad.alpha == 0.01 and bad.verdict == "INCONSISTENT" and bad.checks[0].status == "reject"
    t.loc[1, "gap_stderr"] = 0.0
    assert joint_gap_test(t).checks[1].status == "not-testable"
    N = np.array([2.0, 20.0, 200.0])
    fit = fit_power_law(N, 3.0 / N, 0.01 * 3.0 / N)
    assert fit.slope == pytest.approx(-1.0, abs=1e-12)


def test_sweep_cli_and_plots(root, tmp_path, capsys):
    from beamswarm.cli import main

    out = tmp_path / "s"
    assert main(["sweep", str(root / "scenarios" / "scalar.toml"), "--agents", "2,4,8", "--replicates", "10",
                 "--steps", "8", "--out", str(out), "--figures"]) == 0
    text = capsys.readouterr().out
    assert "sweep.csv" in text and "gap_check" in text and "gap J^N - J^inf, Monte Carlo vs exact:" in text
    for name in ("cost_vs_N", "gap_vs_N", "exploitability_vs_N", "chaos_vs_N", "mean_over_time"):
        assert (out / f"{name}.png").stat().st_size > 5000
    assert main(["plot", str(out)]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["paper", "shared_los"])
def test_paper_sweep_resolves_the_gap(root, tmp_path, scenario):
    """The README's sweep: for every N in 2..1000 the 95% CI half-width of the gap is under 20% of the
    exact gap, and all points pass the Bonferroni joint test at family level 0.05; on the paper
    scenario and on its shared-LoS variant (common noise)."""
    table = sweep(scenario_model(scenario), n_agents=[2, 5, 10, 20, 50, 100, 200, 500, 1000],
                  replicates=1000, steps=100, rng=1, threads=2).table
    half = z_quantile(0.95) * table["gap_stderr"]
    assert np.all(half < 0.2 * table["gap_exact"].abs()), table[["N", "gap_mean", "gap_stderr", "gap_exact"]]
    joint = joint_gap_test(table, alpha=0.05)
    assert joint.consistent, f"seed 1: {joint.summary()}"


def test_default_batch_keeps_the_paths(root):
    """The README-sized command ``--agents 5,20,100 --replicates 1000 --steps 2000`` on the paper model
    (n = 2) used to be refused: its default plan now splits into 4 batches of 250, each within the
    engine's path budget; one batch at N = 5 runs and keeps its paths. A sweep that fits in one
    batch keeps batch_size = replicates (its numbers unchanged)."""
    from beamswarm.policy import resolve_policy
    from beamswarm.sweeps import PATH_BUDGET, SweepPlan
    from beamswarm.sweeps.core import run_batch

    model = scenario_model("paper")
    plan = SweepPlan.make(agents="5,20,100", replicates=1000, steps=2000, rng=9, policy="mfg", n_states=model.n)
    assert (plan.batch_size, plan.batches) == (250, 4)
    assert plan.batch_size * 2001 * (2 * model.n + 3) <= PATH_BUDGET
    data = run_batch(model, resolve_policy(model, "mfg"), plan, 5, 0)
    assert data["cost"].shape == (250,) and np.all(np.isfinite(data["control_variate"]))
    assert SweepPlan.make(agents=[2], replicates=1000, steps=100, rng=1, policy="mfg", n_states=2).batch_size == 1000
    # an explicit batch size that cannot keep its paths is refused before anything runs
    with pytest.raises(SweepError, match="at most 299"):
        SweepPlan.make(agents=[5], replicates=1000, steps=2000, rng=9, policy="mfg", n_states=2, batch_size=300)


def test_path_budget_is_the_engines_rule():
    """The engine keeps the paths of exactly the batches within PATH_BUDGET (scalar model, n = 1,
    2001 grid points x 5 values: 419 replicates keep them, 420 do not)."""
    from beamswarm.sweeps import PATH_BUDGET

    model = scenario_model("scalar")
    cap = PATH_BUDGET // (2001 * (2 * model.n + 3))
    assert cap == 419
    pol = build_policy(model, "mfg")
    kept = simulate(model, pol, n_agents=2, replicates=cap, steps=2000, rng=1, coupling=True, save_every=1)
    lost = simulate(model, pol, n_agents=2, replicates=cap + 1, steps=2000, rng=1, coupling=True, save_every=1)
    assert kept.mean_paths is not None and lost.mean_paths is None


# ---------------------------------------------------------------- issue 19: the scenario's network and schedules
def test_a_sweep_on_the_ring_is_the_rings(root, tmp_path, capsys):
    """``beamswarm sweep scenarios/paper_ring.toml`` wrote paper.toml's table byte for byte (gap_exact 1.537
    at N = 10 for the complete graph). Now the ring's: its continuous exact gap at N = 10 is 7.038 (against
    2.434 on the complete graph), the engine runs on the ring, and the gap is each replicate's cost minus
    the exact limit (no twins on a graph), unbiased: a z-test at alpha = 0.01, seed 8."""
    from beamswarm.cli import main
    from beamswarm.comparison import exact_reference
    from beamswarm.model import load_scenario

    out = {}
    for name in ("paper_ring", "paper"):
        argv = ["sweep", str(root / "scenarios" / f"{name}.toml"), "--agents", "10", "--replicates", "200",
                "--steps", "10", "--seed", "8", "--out", str(tmp_path / name)]
        assert main(argv) == 0
        out[name] = pd.read_csv(tmp_path / name / "sweep.csv").iloc[0]
    capsys.readouterr()
    ring, full = out["paper_ring"], out["paper"]
    assert ring["gap_exact_continuous"] == pytest.approx(7.038, abs=1e-3)
    assert full["gap_exact_continuous"] == pytest.approx(2.434, abs=1e-3)
    sc = load_scenario(root / "scenarios" / "paper_ring.toml")
    ref = exact_reference(sc.model, "mfg", n_agents=10, steps=10, exploitability="none", network=sc.network)
    assert ring["cost_exact_discrete"] == pytest.approx(ref.discrete.J_population, rel=1e-12)
    assert ring["gap_method"] == "cost-minus-exact-limit" and np.isnan(ring["chaos"])
    z = (ring["gap_mean"] - ring["gap_exact"]) / ring["gap_stderr"]
    assert abs(z) <= z_quantile(1 - ALPHA / 2), f"seed 8: ring gap z = {z:.2f}"
    manifest = json.loads((tmp_path / "paper_ring" / "sweep.json").read_text())
    assert manifest["network"]["label"] == "ring(degree=2)"
    assert main(["plot", str(tmp_path / "paper_ring")]) == 0        # no chaos figure: no twins on a graph
    figures = tmp_path / "paper_ring"
    assert (figures / "gap_vs_N.png").exists() and not (figures / "chaos_vs_N.png").exists()


def test_a_folder_of_another_graph_is_refused(root, tmp_path):
    from beamswarm.model import load_scenario
    from beamswarm.network import NetworkSpec
    from beamswarm.sweeps import SweepError, run_sweep

    model = load_scenario(root / "scenarios" / "paper.toml").model
    kw = dict(n_agents=[6], replicates=4, steps=4, out=tmp_path)
    run_sweep(model, network=NetworkSpec(kind="ring", degree=2), **kw)
    with pytest.raises(SweepError, match="other settings.*network"):
        run_sweep(model, network=NetworkSpec(kind="ring", degree=4), **kw)
    with pytest.raises(SweepError, match="other settings.*network"):
        run_sweep(model, **kw)


def test_a_time_varying_sweep_keeps_its_control_variate(root):
    """The control variate on the maneuver's schedules (coefficients on the grid, left point): unbiased
    (z-test against the exact gap, alpha 0.01, seed 5) and it still removes most of the variance."""
    from beamswarm.model import load_scenario
    from beamswarm.sweeps import sweep

    model = load_scenario(root / "scenarios" / "maneuver.toml").model
    t = sweep(model, n_agents=[10], replicates=300, steps=20, rng=5).table.iloc[0]
    z = (t["gap_mean"] - t["gap_exact"]) / t["gap_stderr"]
    assert abs(z) <= z_quantile(1 - ALPHA / 2), f"seed 5: maneuver gap z = {z:.2f}"
    assert t["gap_stderr"] < t["gap_naive_stderr"] / 10


def test_default_threads_give_the_table_of_one_thread():
    """A sweep uses every CPU by default (beamswarm.defaults.THREADS): its table equals the one of
    threads=1 exactly, with a point on the chunked driver (two chunks) beside whole replicates."""
    from beamswarm.engine import CHUNK

    model = scenario_model("paper")
    kw = {"n_agents": [3, CHUNK + 3], "replicates": 4, "steps": 3, "rng": 5}
    default, one = sweep(model, **kw).table, sweep(model, threads=1, **kw).table
    pd.testing.assert_frame_equal(default, one, check_exact=True)
