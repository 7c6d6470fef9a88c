"""The N-player equilibria at the entry points: sweep columns and figure, a sweep of policy="nash",
``beamswarm nash`` (output, JSON, figure, one-line errors with exit 2)."""

import json
import math

import pytest

from beamswarm.cli import main
from beamswarm.nash import nash_equilibrium, nash_scan
from beamswarm.nash.scan import NASH_COLUMNS

from conftest import ROOT, scenario_model

PAPER = str(ROOT / "scenarios" / "paper.toml")
RTOL = 1e-9


@pytest.fixture(scope="module")
def paper_sweep():
    from beamswarm.sweeps import sweep

    return sweep(scenario_model("paper"), n_agents=[2, 4, 8], replicates=8, steps=10, rng=3)


def test_sweep_rows_have_the_nash_columns(paper_sweep):
    """Every sweep row carries the N-player game beside its limit (beamswarm.nash.scan), the same numbers
    as nash_equilibrium and the mean field solution, and the sweep's own exploitability column stays its policy's."""
    from beamswarm.meanfield import decoupling_solution
    from beamswarm.sweeps.core import COLUMNS

    model = scenario_model("paper")
    t = paper_sweep.table
    assert list(t.columns) == COLUMNS
    J_mfg = decoupling_solution(model, "mfg").J
    for _, r in t.iterrows():
        N = int(r["N"])
        J = nash_equilibrium(model, N).J
        assert r["cost_nash_exact"] == pytest.approx(J, rel=RTOL)
        assert r["cost_nash_open_loop_exact"] == pytest.approx(nash_equilibrium(model, N, information="open-loop").J,
                                                               rel=RTOL)
        assert r["nash_gap"] == pytest.approx(J - J_mfg, rel=1e-6)
        # the sweep's policy is the mean field one (mfg): its exact J^N and eps_N are the same numbers
        assert r["cost_mean_field_policy"] == pytest.approx(r["cost_exact_finite_n"], rel=RTOL)
        assert r["mean_field_exploitability"] == pytest.approx(r["exploitability"], rel=RTOL)
        assert r["mean_field_excess"] == pytest.approx(r["cost_exact_finite_n"] - J, rel=1e-6)
        assert r["poa_nash"] == pytest.approx(J / r["cost_social_exact"], rel=RTOL)
    fits = paper_sweep.nash_fits
    assert set(fits) >= {"nash_gap", "mean_field_excess", "exploitability"}
    figs = paper_sweep.plot()
    assert "nash_vs_N" in figs and len(figs["nash_vs_N"].axes) == 2
    long = paper_sweep.to_pandas()
    assert {"cost_nash_exact", "nash_gap", "poa_nash"} <= set(long["quantity"])


def test_a_sweep_of_the_nash_policy(tmp_path):
    """policy="nash" in a folder sweep: each N runs its own equilibrium, its exact columns are the
    equilibrium's (Euler and continuous), the pathwise gap agrees with its exact value (joint test),
    and the folder reopens (open_sweep resolves the policy at N)."""
    from beamswarm.sweeps import open_sweep, run_sweep

    model = scenario_model("shared_los")
    res = run_sweep(model, n_agents=[2, 6], replicates=24, steps=10, rng=11, policy="nash", out=tmp_path / "s")
    t = res.table
    assert list(t["policy"]) == ["nash", "nash"]
    for _, r in t.iterrows():
        eq = nash_equilibrium(model, int(r["N"]), steps=10)
        assert r["cost_exact_discrete"] == pytest.approx(eq.J_discrete, rel=1e-12)
        assert r["cost_exact_finite_n"] == pytest.approx(eq.J, rel=RTOL)
        assert r["cost_nash_exact"] == pytest.approx(eq.J, rel=RTOL)
        assert abs(r["exploitability"]) <= RTOL * eq.J       # the closed-loop equilibrium: eps_N = 0
    # each N's own limit (the N-player gains played by infinitely many): different limits
    assert t["cost_mean_field"].iloc[0] != t["cost_mean_field"].iloc[1]
    joint = res.joint_gap_test(alpha=0.01)
    assert joint.consistent, (joint.summary(), "seed 11")
    again = open_sweep(tmp_path / "s")
    assert again.plan.policy == "nash" and list(again.table["N"]) == [2, 6]
    assert min(again.paths) == 2


def test_study_accepts_the_nash_policy(tmp_path):
    from beamswarm.sweeps.study import load_study

    study = tmp_path / "s.toml"
    study.write_text(f'scenario = "{PAPER}"\nagents = [2, 4]\nreplicates = 4\nsteps = 5\npolicy = "nash"\n'
                     '[[vary]]\nfield = "cost.Qbar"\nscale = [1.0, 2.0]\n')
    assert load_study(study).policy == "nash"


# ---------------------------------------------------------------- beamswarm nash
def test_cli_prints_every_n(capsys):
    assert main(["nash", PAPER, "--agents", "2,5,10,100"]) == 0
    out = capsys.readouterr().out
    for word in ("J^N_Nash(CL)", "J^N_Nash(OL)", "J^N(mf)", "eps_N(mf)", "J^N_soc", "PoA_N", "order", "J_MFG"):
        assert word in out, word
    lines = [ln for ln in out.splitlines() if ln.strip().startswith(("2 ", "5 ", "10 ", "100 "))]
    assert len(lines) == 4


def test_cli_json_and_plot(tmp_path, capsys):
    fig = tmp_path / "nash.png"
    assert main(["nash", str(ROOT / "scenarios" / "systemic_risk.toml"), "--agents", "2,3,5,10",
                 "--information", "closed-loop", "--json", "--plot", str(fig)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert fig.is_file() and fig.stat().st_size > 1000
    assert [r["N"] for r in data["rows"]] == [2, 3, 5, 10]
    assert set(NASH_COLUMNS) <= set(data["rows"][0])
    assert data["rows"][0]["cost_nash_open_loop_exact"] is None       # not asked for: NaN -> null
    scan = nash_scan(scenario_model("systemic_risk"), [2, 3, 5, 10], information=("closed-loop",))
    assert data["rows"][2]["cost_nash_exact"] == pytest.approx(float(scan.table["cost_nash_exact"].iloc[2]), rel=1e-12)
    assert data["fits"]["nash_gap"]["slope"] == pytest.approx(scan.fits["nash_gap"].slope, rel=1e-9)


def _blowing_up_scenario(tmp_path):
    path = tmp_path / "blow.toml"
    path.write_text("""name = "blow"
T = 1.0
[model]
A = 0.19
B = 1.0
Gamma = 0.107
D = 0.3
[cost]
Q = 0.0
Qbar = 1.52
Q_T = 0.0
Qbar_T = 2.67
R = 1.0
S = 1.78
S_T = 1.78
[initial]
x0 = 1.0
""")
    return path


@pytest.mark.parametrize("argv, words", [
    (["--agents", "1,3"], ["agents", ">= 2"]),
    (["--agents", "2,x"], ["agents", "integers"]),
    ("ring", ["network", "ring", "dense"]),
    ("blow", ["blew up"]),
])
def test_cli_errors_are_one_line_exit_2(tmp_path, capsys, argv, words):
    if argv == "ring":
        args = ["nash", str(ROOT / "scenarios" / "paper_ring.toml")]
    elif argv == "blow":
        args = ["nash", str(_blowing_up_scenario(tmp_path)), "--agents", "2"]
    else:
        args = ["nash", PAPER, *argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err


def test_cli_help_loads_no_numerics():
    from test_imports import loaded_after

    code = ("import contextlib, io, runpy, sys\n"
            "sys.argv = ['beamswarm', 'nash', '--help']\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n"
            "        runpy.run_module('beamswarm', run_name='__main__', alter_sys=True)\n"
            "    except SystemExit as exc:\n"
            "        assert exc.code == 0\n")
    assert loaded_after(code) == []


def test_simulate_cli_runs_the_nash_policy(capsys):
    assert main(["simulate", PAPER, "--policy", "nash", "--agents", "3", "--replicates", "16", "--steps", "10",
                 "--seed", "5", "--json", "--threads", "1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["policy"] == "nash" and math.isfinite(data["cost_exact_discrete"])
    assert abs(data["exploitability"]) <= RTOL * data["cost_exact_finite_n"]
    assert data["cost_exact_discrete"] == pytest.approx(nash_equilibrium(scenario_model("paper"), 3, steps=10).J_discrete,
                                                        rel=1e-12)


def test_nplayer_study_smoke(root, tmp_path, capsys):
    """analysis/nplayer_study.py at a tiny size, headless: its tables, fits and figure, and the claim it
    is run for (on the paper scenario the Nash gap is the large finite-N error)."""
    from test_analysis import run_script

    run_script(root, "nplayer_study.py", tmp_path, root / "scenarios" / "paper.toml",
               root / "scenarios" / "systemic_risk.toml", "--agents", "2,5,10", "--fit-from", "2")
    import pandas as pd

    t = pd.read_csv(tmp_path / "nplayer_study.csv")
    fits = pd.read_csv(tmp_path / "fits.csv")
    assert set(t["scenario"]) == {"paper", "systemic_risk"} and (tmp_path / "nplayer_gap_vs_N.png").stat().st_size
    assert {"nash_gap", "mean_field_policy_gap", "exploitability", "gain_self", "gain_others"} <= set(fits["quantity"])
    paper = t[(t["scenario"] == "paper") & (t["N"] == 10)].iloc[0]
    assert abs(paper["nash_gap"]) > 100 * abs(paper["mean_field_policy_gap"])
    assert abs(paper["nash_gap"]) > 10 * paper["exploitability"]
    assert "| 10 |" in (tmp_path / "report.md").read_text()
