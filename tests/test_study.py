"""Parameter studies: a 2 x 3 grid on the paper scenario runs, resumes after an interruption to
the identical table, plots, and names bad study files in one line."""

import subprocess
import sys

import pandas as pd
import pytest

from beamswarm.sweeps import SweepError
from beamswarm.sweeps.study import STATUS_COLUMNS, STUDY_COLUMNS, load_study, run_study, write_study_figures
from conftest import ROOT

STUDY = """
scenario = "{scenario}"
agents = [5, 10, 20]
replicates = 20
steps = 8
seed = 2

[[vary]]
field = "cost.Qbar"
scale = [0.5, 1.0, 2.0]

[[vary]]
field = "T"
values = [0.5, 1.0, 1.5]
"""


def _write_study(folder):
    """Two fields, three values each (9 points), small sweeps; the scenario path is relative."""
    (folder / "sc").mkdir()
    (folder / "sc" / "paper.toml").write_text((ROOT / "scenarios" / "paper.toml").read_text())
    path = folder / "studies" / "s.toml"
    path.parent.mkdir()
    path.write_text(STUDY.format(scenario="../sc/paper.toml"))
    return path


@pytest.fixture()
def study_file(tmp_path):
    return _write_study(tmp_path)


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory):
    """The study run once, whole, for the module: (result, its folder)."""
    folder = tmp_path_factory.mktemp("study")
    return run_study(_write_study(folder), folder / "whole"), folder / "whole"


@pytest.fixture()
def whole(whole_run):
    return whole_run[0]


def test_study_table_and_plots(whole, tmp_path):
    t = whole.table
    assert list(t.columns) == ["point", "cost.Qbar (scale)", "T", *STUDY_COLUMNS, *STATUS_COLUMNS]
    assert len(t) == 9 * 3 and list(t["point"].unique()) == list(range(9))
    # the grid is applied: T changes the exact gap and PoA, the Qbar scale changes the exact gap
    first = t[t.N == 5].set_index("point")
    assert first.loc[0, "T"] == 0.5 and first.loc[1, "T"] == 1.0 and first.loc[3, "cost.Qbar (scale)"] == 1.0
    assert first["gap_exact"].nunique() == 9 and first.loc[0, "PoA"] != first.loc[1, "PoA"]
    # the point with the scenario's own values has the scenario's PoA
    from beamswarm import load_scenario, price_of_anarchy

    assert first.loc[4, "PoA"] == price_of_anarchy(load_scenario(ROOT / "scenarios" / "paper.toml").model,
                                                   steps=2000).poa
    assert (t["gap_ci_low"] < t["gap_mean"]).all() and (t["gap_mean"] < t["gap_ci_high"]).all()
    assert t.groupby("point")["gap_slope"].nunique().max() == 1       # one slope per point
    paths = write_study_figures(whole, tmp_path)
    assert sorted(p.name for p in paths) == ["gap_slope_vs_T.png", "gap_slope_vs_cost_Qbar_scale.png",
                                             "poa_vs_T.png", "poa_vs_cost_Qbar_scale.png"]
    assert all(p.stat().st_size > 5000 for p in paths)
    long = whole.to_pandas()
    assert set(long["quantity"]) == set(STUDY_COLUMNS[1:])
    assert set(t["gap_status"]) <= {"pass", "reject", "not-testable"}
    joint = whole.joint_test()
    assert len(joint.checks) == len(t) and joint.checks[0].component.startswith("p0 N=")


def test_interrupted_study_resumes_to_the_identical_table(study_file, whole_run, tmp_path):
    class Stop(Exception):
        pass

    def stop(i):
        if i == 3:
            raise Stop

    cut = tmp_path / "cut"
    with pytest.raises(Stop):
        run_study(study_file, cut, _after_point=stop)
    assert sorted(pd.read_csv(cut / "study.csv")["point"].unique()) == [0, 1, 2, 3]
    run_study(study_file, cut)
    assert (cut / "study.csv").read_bytes() == (whole_run[1] / "study.csv").read_bytes()
    # another grid into the same folder is refused
    study_file.write_text(study_file.read_text().replace("[0.5, 1.0, 1.5]", "[0.5, 1.0]"))
    with pytest.raises(SweepError, match="other settings"):
        run_study(study_file, cut)


@pytest.mark.parametrize("change, message", [
    (("\"cost.Qbar\"", "\"cost.Qbarr\""), "vary field 'cost.Qbarr': the scenario has no such key"),
    (("\"cost.Qbar\"", "\"nothing.Qbar\""), "the scenario has no table 'nothing'"),
    (("scale = [0.5, 1.0, 2.0]", "scale = []"), "must be a non-empty list"),
    (("seed = 2", "sed = 2"), "unknown key 'sed'"),
    (("values = [0.5, 1.0, 1.5]", "values = [0.5, -1.0]"), "T"),
])
def test_bad_study_files_are_one_line_errors(study_file, tmp_path, change, message):
    study_file.write_text(study_file.read_text().replace(*change))
    p = subprocess.run([sys.executable, "-m", "beamswarm", "study", str(study_file), "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and message in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()      # checked before anything is created


def test_the_shipped_study_file_parses():
    study = load_study(ROOT / "scenarios" / "studies" / "paper_coupling_horizon.toml")
    assert len(study.points()) == 9 and study.scenario_path == (ROOT / "scenarios" / "paper.toml").resolve()


def test_study_cli(study_file, tmp_path):
    from beamswarm.cli import main

    study_file.write_text(study_file.read_text().replace("[0.5, 1.0, 1.5]", "[1.0]"))
    assert main(["study", str(study_file), "--out", str(tmp_path / "o"), "--figures"]) == 0
    assert (tmp_path / "o" / "poa_vs_T.png").exists() and len(pd.read_csv(tmp_path / "o" / "study.csv")) == 9


# ---------------------------------------------------------------- issue 19: validated before anything runs
@pytest.mark.parametrize("change, message", [
    (("scale = [0.5, 1.0, 2.0]", 'scale = ["a"]'), "scale must be a list of factors"),
    (("scale = [0.5, 1.0, 2.0]", "scale = [[1, 2]]"), "got [1, 2]"),
    (("values = [0.5, 1.0, 1.5]", 'values = ["short", "long"]'), "values must be a list of finite numbers"),
    (("values = [0.5, 1.0, 1.5]", "values = [true]"), "got True"),
    (("replicates = 20", "replicates = 10000000000"), "replicates = 10000000000: the sweep's finished batches"),
    (("values = [0.5, 1.0, 1.5]", "values = [" + ", ".join(str(0.1 + 0.01 * i) for i in range(400)) + "]"),
     "3 x 400 = 1200 points is more than 1000"),
])
def test_bad_values_and_sizes_are_refused_before_anything_is_written(study_file, tmp_path, change, message):
    """scale = ["a"] or [[1, 2]] was a TypeError, string values a ValueError at the figure stage after
    study.csv was written; a study with replicates = 1e10 or a huge grid hung. One line, nothing created."""
    study_file.write_text(study_file.read_text().replace(*change))
    p = subprocess.run([sys.executable, "-m", "beamswarm", "study", str(study_file), "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and message in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()


def test_a_study_of_the_network_degree_has_one_row_per_graph(tmp_path):
    """network.degree = [2, 4] on the ring scenario wrote identical rows (the sweep ignored [network]):
    now each point is swept on its own ring, with that ring's exact gap."""
    from beamswarm.comparison import exact_reference
    from beamswarm.model import load_scenario
    from beamswarm.network import NetworkSpec

    path = tmp_path / "ring.toml"
    path.write_text(f'scenario = "{ROOT / "scenarios" / "paper_ring.toml"}"\nagents = [6]\nreplicates = 4\n'
                    'steps = 4\n[[vary]]\nfield = "network.degree"\nvalues = [2, 4]\n')
    t = run_study(path, tmp_path / "o").table
    model = load_scenario(ROOT / "scenarios" / "paper_ring.toml").model
    for degree, gap in zip(t["network.degree"], t["gap_exact"]):
        ref = exact_reference(model, "mfg", n_agents=6, steps=4, exploitability="none",
                              network=NetworkSpec(kind="ring", degree=int(degree), seed=7))
        assert gap == pytest.approx(ref.gap, rel=1e-12)
    assert t["gap_exact"].nunique() == 2


def test_a_study_of_a_time_varying_scenario_runs(tmp_path):
    """sweep and study on maneuver.toml: 'LQModel is not JSON serializable' before."""
    path = tmp_path / "m.toml"
    path.write_text(f'scenario = "{ROOT / "scenarios" / "maneuver.toml"}"\nagents = [3]\nreplicates = 4\n'
                    'steps = 4\n[[vary]]\nfield = "T"\nvalues = [0.5, 1.0]\n')
    t = run_study(path, tmp_path / "o").table
    assert len(t) == 2 and t["gap_exact"].nunique() == 2 and t["PoA"].nunique() == 2
