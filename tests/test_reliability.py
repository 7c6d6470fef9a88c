"""Nothing silently wrong: every bad input or numerical failure is one line on stderr and exit 2,
with no warnings before it; a well-posed problem of any scale solves, in bounded time."""

import subprocess
import sys

import numpy as np
import pytest

from beamswarm import solve
from beamswarm.errors import ModelError, ScenarioError, SimulationError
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


def _scalar_common_noise():
    from beamswarm.model import LQModel

    return LQModel(A=[[0.5]], B=[[1.0]], Gamma=[[0.3]], D=[[0.4]], D0=[[0.3]], Q=[[1.0]], Qbar=[[0.5]], Q_T=[[1.0]],
                   Qbar_T=[[0.5]], R=[[1.0]], S=[[1.0]], S_T=[[1.0]], x0=[1.0], Sigma0=[[0.25]], T=1.0, C=[[1.0]],
                   name="scalar-common")


def test_chaos_agrees_with_its_exact_value_at_dt():
    """The engine's chaos E|x_T - twin_T|^2 against its exact Euler value (beamswarm.exact.exact_chaos)
    for every shipped scenario and a scalar model with common noise: z-tests with the replicates'
    standard error, Bonferroni over the cases at family level 0.01, seeds in the message. (That
    the engine's chaos is the distance of the final states, never negative, is
    tests/test_engine.py::test_chaos_is_the_distance_of_the_final_states.)"""
    from beamswarm.engine import simulate
    from beamswarm.exact import exact_chaos
    from beamswarm.policy import default_policy
    from beamswarm.stats import z_quantile
    from conftest import SCENARIOS

    cases = [(p.stem, load_scenario(p).model) for p in SCENARIOS] + [("scalar-common", _scalar_common_noise())]
    z_crit = z_quantile(1.0 - 0.01 / len(cases))
    for seed, (name, model) in enumerate(cases, start=31):
        pol = default_policy(model)
        res = simulate(model, pol, n_agents=5, replicates=400, steps=40, rng=seed, coupling=True)
        c = res.chaos_T_replicates
        exact = exact_chaos(model, pol, n_agents=5, steps=40)[-1]
        assert np.all(c >= 0.0), f"{name} seed {seed}: negative chaos"
        z = (c.mean() - exact) / (c.std(ddof=1) / np.sqrt(c.size))
        assert abs(z) <= z_crit, f"{name} seed {seed}: chaos {c.mean():.6g} vs exact {exact:.6g}, z = {z:.2f}"
    # in the limit the others' mean is the limit mean: zero up to rounding (machine epsilon squared
    # relative to the finite-N distance, since e is a difference of equal recursions)
    model = cases[0][1]
    at_inf = exact_chaos(model, "mfg", n_agents=float("inf"), steps=10)[-1]
    assert abs(at_inf) <= np.finfo(float).eps * exact_chaos(model, "mfg", n_agents=5, steps=10)[-1]


def test_an_unstable_euler_step_is_an_error_not_a_number(tmp_path):
    """A = 1000 at dt = 0.01: the explicit scheme explodes below the state bound (cost ~1e193); that
    used to print a cost "+- inf" and exit 0. Now one line, naming the cause and the remedy."""
    code, out, err = cli("simulate", variant(tmp_path, SCALAR, "A = 0.5", "A = 1000.0"), "--agents", 5,
                         "--replicates", 20, "--steps", 100, "--seed", 1)
    assert code == 2 and len(err.strip().splitlines()) == 1, out + err
    assert "unstable at this step; use more steps" in err and "Warning" not in err


def test_compare_fails_on_an_unstable_run_before_the_exact_theory(tmp_path, monkeypatch):
    """The same unstable model through compare(): the Monte Carlo runs first on the complete graph,
    so the overflow is reported before the exact theory (minutes on a stiff model) is computed."""
    import beamswarm.comparison as comparison

    def never(*args, **kwargs):
        raise AssertionError("the exact theory was computed before the Monte Carlo")

    monkeypatch.setattr(comparison, "exact_reference", never)
    model = load_scenario(variant(tmp_path, SCALAR, "A = 0.5", "A = 1000.0")).model
    with pytest.raises(SimulationError, match="unstable at this step"):
        comparison.compare(model, "mfg", n_agents=5, replicates=20, steps=100, rng=1)


@pytest.mark.parametrize("args,flag", [
    (("simulate", "--agents", 10 ** 12, "--replicates", 2), "--agents"),
    (("simulate", "--agents", 5, "--replicates", 2, "--steps", 10 ** 12), "--steps"),
    (("simulate", "--agents", 5, "--replicates", 10 ** 12), "--replicates"),
    (("solve", "--steps", 10 ** 12), "--steps"),
    (("sweep", "--agents", 10 ** 12, "--replicates", 4, "--out", "OUT"), "--agents"),
])
def test_sizes_beyond_memory_are_refused_before_allocating(tmp_path, args, flag):
    """Sizes whose arrays cannot fit (10^12 agents, steps or replicates: terabytes) are refused at
    once in one line that names the flag and the estimate; a sweep creates nothing."""
    command, *rest = args
    rest = [str(tmp_path / "out") if a == "OUT" else a for a in rest]
    code, _, err = cli(command, ROOT / "scenarios" / "paper.toml", *rest, timeout=60)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"error: {flag} {10 ** 12}: " in err and "of memory" in err, err
    assert not (tmp_path / "out").exists()


GENERIC = """
name = "generic"
description = "A generic LQ model: no optics."
T = 1.0
[model]
A = [[0.0, 1.0], [-1.0, -0.2]]
B = [[0.0], [1.0]]
Gamma = [[0.0, 0.0], [0.1, 0.0]]
D = [[0.0], [0.3]]
[cost]
Q = [[1.0, 0.0], [0.0, 0.5]]
Qbar = [[0.2, 0.0], [0.0, 0.0]]
Q_T = [[1.0, 0.0], [0.0, 0.0]]
Qbar_T = [[0.0, 0.0], [0.0, 0.0]]
R = 1.0
[initial]
x0 = [1.0, 0.0]
"""


def test_a_generic_model_needs_no_optics(tmp_path):
    """No C and no divergence: solve, simulate (checked against exact, no tracking-error or power
    metrics: null in JSON, not 0 or 1), sweep and plot work; link metrics are refused in one line."""
    import json

    path = tmp_path / "generic.toml"
    path.write_text(GENERIC)
    model = load_scenario(path).model
    assert not model.has_tracking_error and not model.has_power_factor and model.C.shape == (0, 2)
    assert cli("solve", path)[0] == 0
    code, out, err = cli("simulate", path, "--agents", 10, "--replicates", 100, "--steps", 30, "--seed", 5, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["theta_sq_T"] is None and d["power_T"] is None and d["consistent"], d["checks"]
    assert {c["quantity"] for c in d["checks"]} == {"cost", "mean_T"}
    assert cli("sweep", path, "--agents", "2,4,8", "--replicates", 20, "--steps", 10, "--out", tmp_path / "s",
               "--figures")[0] == 0
    code, _, err = cli("link", path, "--snr-db", 10, "--threshold", 0.5, "--agents", 4, "--replicates", 4,
                       "--steps", 5)
    assert code == 2 and "link metrics need C and divergence" in err and len(err.strip().splitlines()) == 1, err
