"""Nothing silently wrong: every bad input or numerical failure is one line on stderr and exit 2,
with no warnings before it; a well-posed problem of any scale solves, in bounded time."""

import subprocess
import sys

import numpy as np
import pytest

from beamswarm import solve
from beamswarm.errors import ModelError, ScenarioError
from beamswarm.model import load_scenario
from beamswarm.model.scenario import MAX_SCENARIO_BYTES
from conftest import ROOT, paper_model

SCALAR = (ROOT / "scenarios" / "scalar.toml").read_text()
PAPER = (ROOT / "scenarios" / "paper.toml").read_text()


def cli(*args, timeout=120):
    p = subprocess.run([sys.executable, "-m", "beamswarm", *map(str, args)], capture_output=True, text=True,
                       cwd=ROOT, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def variant(tmp_path, text, old, new, name="bad.toml"):
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old,new", [("R = 1.0", "R = 1e-300"), ("A = 0.5", "A = 1e200"), ("Q = 1.0", "Q = 1e308"),
                                     ("x0 = 1.0", "x0 = 1e150")])
def test_numerical_failures_are_one_line_without_warnings(tmp_path, old, new):
    code, out, err = cli("solve", variant(tmp_path, SCALAR, old, new))
    assert code == 2, out
    assert len(err.strip().splitlines()) == 1 and "Warning" not in err and "Traceback" not in err, err


def test_large_initial_states_solve_and_overflowing_ones_are_refused_at_once(tmp_path):
    """x0 = 1e11 is well posed (the mean part scales like |x0|^2): it solves, and the pointing
    block's PoA is the x0 -> inf limit of the mean part alone. x0 = 1e200 would overflow the
    payoff: refused in one line, in seconds (it used to hang in solve_ivp)."""
    big = solve(paper_model(x0=[1e11, 20.0]), concept="mfg")
    assert big.success and np.isfinite(big.J) and big.J > 1e22
    code, _, err = cli("solve", variant(tmp_path, PAPER, "x0 = [40.0, 20.0]", "x0 = [1e200, 20.0]"), timeout=60)
    assert code == 2 and "beyond double precision" in err and len(err.strip().splitlines()) == 1, err


def test_numerically_singular_control_weight_is_refused():
    with pytest.raises(ModelError, match=r"field 'R': positive definite only to within rounding"):
        paper_model(B=np.eye(2), R=np.diag([1.0, 1e-17]))


@pytest.mark.parametrize("target", ["/dev/zero", "scenarios", "big"])
def test_scenario_files_are_regular_and_small(tmp_path, target):
    if target == "big":
        path = tmp_path / "big.toml"
        path.write_text("# " + "x" * MAX_SCENARIO_BYTES + "\n" + SCALAR)
    else:
        path = ROOT / target if not target.startswith("/") else target
    with pytest.raises(ScenarioError, match="regular file|larger than"):
        load_scenario(path)


def test_solve_plot_paths(tmp_path):
    scen = ROOT / "scenarios" / "scalar.toml"
    code, out, _ = cli("solve", scen, "--plot", tmp_path / "report")
    assert code == 0 and f"plot      {tmp_path / 'report.png'}" in out and (tmp_path / "report.png").stat().st_size
    for bad, why in ((tmp_path / "missing" / "x.png", "does not exist"), (tmp_path / "x.foo", "unsupported figure"),
                     (tmp_path, "is a folder")):
        code, _, err = cli("solve", scen, "--plot", bad)
        assert code == 2 and why in err and len(err.strip().splitlines()) == 1, err
