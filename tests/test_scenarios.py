"""Scenario files and the optical beam builder: the paper's numbers, the LoS sharing, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from beamswarm.errors import BeamswarmError, ModelError, ScenarioError
from beamswarm.model import (
    LosBlock,
    LQModel,
    PointingBlock,
    QuadraticCost,
    Scenario,
    TimeVaryingLQModel,
    load_scenario,
    noise_loading,
    optical_beam_model,
)

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
PAPER = SCENARIOS / "paper.toml"
ATOL = 1e-12


def _write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, f"test setup: {old!r} not in the template"
    return text.replace(old, new, 1)


# ---------------------------------------------------------------- the shipped files
@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_scenario_loads(path):
    scenario = load_scenario(path)
    assert isinstance(scenario, Scenario)
    assert isinstance(scenario.model, (LQModel, TimeVaryingLQModel))
    assert scenario.name == scenario.model.name == path.stem
    assert scenario.description
    assert scenario.path == path
    assert scenario.solver["steps"] > 0
    assert set(scenario.run) <= {"agents", "replicates", "steps", "seed"}


def test_the_four_scenarios_are_shipped():
    assert {p.stem for p in SCENARIOS.glob("*.toml")} >= {"paper", "shared_los", "azel", "scalar"}


def test_paper_matches_the_printed_numbers():
    m = load_scenario(PAPER).model
    expected = {
        "A": np.diag([1.5, 1.0]),
        "B": np.array([[1.0], [0.0]]),
        "Gamma": np.eye(2),
        "rho": np.diag([0.25, 0.25]),
        "Q": np.diag([90.0, 30.0]),
        "Qbar": np.diag([10.0, 5.0]),
        "Q_T": np.eye(2),
        "Qbar_T": np.diag([4.5, 2.5]),
        "R": np.array([[130.0]]),
        "S": np.eye(2),
        "S_T": np.eye(2),
        "Sigma0": np.zeros((2, 2)),
        "C": np.array([[1.0, -1.0]]),
    }
    for name, value in expected.items():
        np.testing.assert_allclose(getattr(m, name), value, rtol=0, atol=ATOL, err_msg=name)
    np.testing.assert_array_equal(m.x0, [40.0, 20.0])
    assert m.D0.shape == (2, 0) and not m.has_common_noise
    assert m.shared == (False, False)
    assert m.T == 1.0 and m.divergence == 10.0
    assert (m.n, m.m) == (2, 1)
    assert m.state_names == ("pointing", "los")
    assert load_scenario(PAPER).solver == {"steps": 2000}


def test_shared_los_moves_the_los_noise_into_D0():
    own, shared = load_scenario(PAPER).model, load_scenario(SCENARIOS / "shared_los.toml").model
    assert shared.shared == (False, True)
    np.testing.assert_allclose(shared.D, own.D[:, :1], atol=ATOL)
    np.testing.assert_allclose(shared.D0, own.D[:, 1:], atol=ATOL)
    np.testing.assert_allclose(shared.rho + shared.rho0, own.rho, atol=ATOL)
    assert shared.has_common_noise
    for name in ("A", "B", "Gamma", "Q", "Qbar", "Q_T", "Qbar_T", "R", "C", "x0"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(own, name), err_msg=name)
    # the model's own consistency check accepts it, and would refuse own noise on the LoS
    assert shared.replace() == shared
    with pytest.raises(ModelError, match="field 'shared'"):
        shared.replace(D=own.D)


def test_azel_is_two_axis_with_a_shared_los():
    m = load_scenario(SCENARIOS / "azel.toml").model
    assert (m.n, m.m, m.C.shape) == (4, 2, (2, 4))
    assert m.state_names == ("pointing_az", "pointing_el", "los_az", "los_el")
    assert m.shared == (False, False, True, True)
    assert np.any(m.Sigma0[:2, :2]) and not np.any(m.Sigma0[2:, :]) and not np.any(m.Sigma0[:, 2:])
    np.testing.assert_array_equal(m.B[2:], 0.0)
    np.testing.assert_array_equal(m.D[2:], 0.0)
    np.testing.assert_array_equal(m.D0[:2], 0.0)


def test_scalar_is_a_general_form_scalar_model():
    m = load_scenario(SCENARIOS / "scalar.toml").model
    assert (m.n, m.m, m.q, m.q0) == (1, 1, 1, 0)
    assert m.Sigma0[0, 0] > 0 and m.D[0, 0] != 0


# ---------------------------------------------------------------- the builder
def _blocks(**los_kw):
    pointing = PointingBlock(A=[[0.5, 0.2], [-0.2, 0.5]], B=np.eye(2), Gamma=0.2 * np.eye(2),
                             C=np.eye(2), rho=np.diag([0.05, 0.05]))
    los = LosBlock(A=-0.5 * np.eye(2), C=np.eye(2), rho=np.diag([0.4, 0.2]), **los_kw)
    cost = QuadraticCost(Q=0.1 * np.eye(4), Qbar=np.zeros((4, 4)), Q_T=0.1 * np.eye(4),
                         Qbar_T=np.zeros((4, 4)), R=np.eye(2))
    return dict(pointing=pointing, los=los, cost=cost, x0=[1.0, -1.0, 0.0, 0.0], T=1.0, divergence=1.0)


def test_C_gives_theta_as_pointing_minus_los():
    m = optical_beam_model(**_blocks(), shared_los=False)
    x = np.random.default_rng(1).normal(size=(4, 5))
    np.testing.assert_allclose(m.C @ x, x[:2] - x[2:], atol=ATOL)


def test_tracking_weight_adds_CtWC():
    W, W_T = np.array([[50.0, 5.0], [5.0, 40.0]]), np.diag([10.0, 3.0])
    plain = optical_beam_model(**_blocks(), shared_los=True)
    tracked = optical_beam_model(**_blocks(), shared_los=True, tracking_weight=W, tracking_weight_T=W_T)
    C = plain.C
    np.testing.assert_allclose(tracked.Q - plain.Q, C.T @ W @ C, atol=ATOL)
    np.testing.assert_allclose(tracked.Q_T - plain.Q_T, C.T @ W_T @ C, atol=ATOL)
    x = np.random.default_rng(2).normal(size=4)  # x'(C'WC)x is the cost of theta = Cx
    theta = x[:2] - x[2:]
    assert np.isclose(x @ (tracked.Q - plain.Q) @ x, theta @ W @ theta)
    np.testing.assert_array_equal(tracked.Qbar, plain.Qbar)


def test_shared_flag_only_moves_the_noise():
    own = optical_beam_model(**_blocks(Gamma=0.1 * np.eye(2)), shared_los=False)
    shared = optical_beam_model(**_blocks(Gamma=0.1 * np.eye(2)), shared_los=True)
    assert (own.q, own.q0, shared.q, shared.q0) == (4, 0, 2, 2)
    np.testing.assert_allclose(shared.rho + shared.rho0, own.rho, atol=ATOL)
    np.testing.assert_array_equal(shared.Gamma, own.Gamma)
    assert shared.shared == (False, False, True, True) and own.shared == (False,) * 4
    assert own.state_names == ("pointing_1", "pointing_2", "los_1", "los_2")


def test_shared_los_must_start_deterministic():
    Sigma0 = np.diag([0.1, 0.1, 0.2, 0.0])
    optical_beam_model(**_blocks(), shared_los=False, Sigma0=Sigma0)  # fine with own LoS
    with pytest.raises(ModelError, match="field 'Sigma0'"):
        optical_beam_model(**_blocks(), shared_los=True, Sigma0=Sigma0)


def test_builder_names_the_block_field():
    kw = _blocks()
    kw["los"] = LosBlock(A=np.eye(2), C=np.ones((3, 2)), rho=np.eye(2))
    with pytest.raises(ModelError, match=r"field 'los\.C': expected shape \(2, 2\)"):
        optical_beam_model(**kw, shared_los=False)
    with pytest.raises(ModelError, match="exactly one of 'pointing.D' or 'pointing.rho'"):
        PointingBlock(A=1, B=1, Gamma=1, C=1)
    with pytest.raises(ModelError, match="field 'tracking_weight'"):
        optical_beam_model(**_blocks(), shared_los=False, tracking_weight=-np.eye(2))


def test_noise_loading_is_the_symmetric_root_of_2rho():
    G = np.random.default_rng(3).normal(size=(3, 2))
    rho = 0.5 * G @ G.T  # rank 2: semidefinite
    D = noise_loading(rho)
    np.testing.assert_allclose(0.5 * D @ D.T, rho, atol=1e-12)
    np.testing.assert_allclose(D, D.T, atol=0)
    assert np.linalg.eigvalsh(D).min() > -1e-12
    assert noise_loading(0.25).shape == (1, 1)
    with pytest.raises(ModelError, match="field 'rho'"):
        noise_loading([[1.0, 0.0], [0.0, -1.0]])


# ---------------------------------------------------------------- the general form
GENERAL = """
name = "general"
T = 2.0
[model]
A = [[0.0, 1.0], [0.0, -0.5]]
B = [0.0, 1.0]
Gamma = [[0.1, 0.0], [0.0, 0.0]]
rho = [[0.0, 0.0], [0.0, 0.02]]
rho0 = [[0.0, 0.0], [0.0, 0.01]]
C = [1.0, 0.0]
divergence = 0.5
shared = [false, false]
state_names = ["angle", "rate"]
[cost]
Q = [[1.0, 0.0], [0.0, 0.0]]
Qbar = [[0.0, 0.0], [0.0, 0.0]]
Q_T = [[1.0, 0.0], [0.0, 0.0]]
Qbar_T = [[0.0, 0.0], [0.0, 0.0]]
R = 2
tracking_weight = 3.0
[initial]
x0 = [1.0, 0.0]
"""


def test_general_form_with_vectors_scalars_and_defaults(tmp_path):
    s = load_scenario(_write(tmp_path, GENERAL))
    m = s.model
    np.testing.assert_array_equal(m.B, [[0.0], [1.0]])
    np.testing.assert_array_equal(m.C, [[1.0, 0.0]])
    np.testing.assert_allclose(m.rho, [[0.0, 0.0], [0.0, 0.02]], atol=ATOL)
    np.testing.assert_allclose(m.rho0, [[0.0, 0.0], [0.0, 0.01]], atol=ATOL)
    np.testing.assert_array_equal(m.Q, [[4.0, 0.0], [0.0, 0.0]])  # Q + C'WC, W = 3
    np.testing.assert_array_equal(m.R, [[2.0]])
    np.testing.assert_array_equal(m.S, np.eye(2))
    np.testing.assert_array_equal(m.S_T, np.eye(2))
    np.testing.assert_array_equal(m.Sigma0, np.zeros((2, 2)))
    assert m.state_names == ("angle", "rate") and m.T == 2.0
    assert s.description == "" and s.solver == {} and s.run == {}


def test_scalar_means_a_1x1_matrix(tmp_path):
    text = PAPER.read_text()
    a = load_scenario(_write(tmp_path, text, "a.toml")).model
    b = load_scenario(_write(tmp_path, _edit(text, "R = [[130.0]]", "R = 130"), "b.toml")).model
    assert a == b


def test_D_and_rho_give_the_same_model(tmp_path):
    text = PAPER.read_text()
    a = load_scenario(_write(tmp_path, text, "a.toml")).model
    text = _edit(text, "rho = 0.25\nC = 1.0\nstate_names = [\"pointing\"]",
                 "D = 0.7071067811865476\nC = 1.0\nstate_names = [\"pointing\"]")
    b = load_scenario(_write(tmp_path, text, "b.toml")).model
    np.testing.assert_allclose(a.D, b.D, atol=1e-15)


# ---------------------------------------------------------------- errors
# (edit of paper.toml, error type, regex the message must match)
ERRORS = {
    "unknown key": (("C = 1.0\nstate_names = [\"pointing\"]", "C = 1.0\nFoo = 1\nstate_names = [\"pointing\"]"),
                    ScenarioError, r"unknown key 'optical\.pointing\.Foo'; allowed: A, B, Gamma, C, D, rho"),
    "unknown top-level key": (("T = 1.0", "T = 1.0\nhorizon = 2"), ScenarioError, r"unknown key 'horizon'"),
    "unknown table": (("[solver]", "[solvers]\nsteps = 1\n[solver]"), ScenarioError, r"unknown key 'solvers'"),
    "missing key": (("R = [[130.0]]", ""), ScenarioError, r"missing required key 'cost\.R'"),
    "missing noise": (("rho = 0.25\nC = 1.0\nstate_names = [\"los\"]", "C = 1.0\nstate_names = [\"los\"]"),
                      ScenarioError, r"missing required key 'optical\.los\.D' \(or 'optical\.los\.rho'\)"),
    "both D and rho": (("rho = 0.25\nC = 1.0\nstate_names = [\"los\"]", "rho = 0.25\nD = 1.0\nC = 1.0\nstate_names = [\"los\"]"),
                       ScenarioError, r"exactly one of 'optical\.los\.D' or 'optical\.los\.rho'"),
    "missing table": (("[initial]\nx0 = [40.0, 20.0]", ""), ScenarioError, r"missing required key 'initial'"),
    "both forms": (("[cost]", "[model]\nA = 1\n[cost]"), ScenarioError, r"exactly one of the tables \[optical\] or \[model\], got both"),
    "bad TOML": (("A = 1.5", "A = [1.5"), ScenarioError, r"invalid TOML"),
    "not a number": (("A = 1.5", "A = true"), ScenarioError, r"key 'optical\.pointing\.A': expected a number"),
    "not a bool": (("[optical]\nshared_los = false", "[optical]\nshared_los = \"no\""), ScenarioError, r"key 'optical\.shared_los'"),
    "bad run size": (("agents = 100", "agents = 0"), ScenarioError, r"key 'run\.agents': expected an integer >= 1"),
    "bad solver steps": (("steps = 2000", "steps = 2.5"), ScenarioError, r"key 'solver\.steps'"),
    "wrong shape": (("Q = [[90.0, 0.0], [0.0, 30.0]]", "Q = [[90.0, 0.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 1.0]]"),
                    ModelError, r"field 'Q': expected shape \(2, 2\)"),
    "wrong block shape": (("B = 1.0", "B = [1.0, 2.0]"), ModelError, r"field 'pointing\.B': expected shape \(1, \?\)"),
    "indefinite R": (("R = [[130.0]]", "R = [[-130.0]]"), ModelError, r"field 'R': expected a symmetric positive definite"),
    "NaN in a cost": (("Qbar = [[10.0, 0.0], [0.0, 5.0]]", "Qbar = [[nan, 0.0], [0.0, 5.0]]"),
                      ModelError, r"field 'Qbar': all entries must be finite"),
    "NaN in a noise": (("rho = 0.25\nC = 1.0\nstate_names = [\"pointing\"]", "rho = nan\nC = 1.0\nstate_names = [\"pointing\"]"),
                       ModelError, r"field 'pointing\.rho': all entries must be finite"),
    "negative rho": (("rho = 0.25\nC = 1.0\nstate_names = [\"los\"]", "rho = -0.25\nC = 1.0\nstate_names = [\"los\"]"),
                     ModelError, r"field 'los\.rho': expected a symmetric positive semidefinite"),
    "bad horizon": (("T = 1.0", "T = -1.0"), ModelError, r"field 'T'"),
    "random shared LoS": (("[optical]\nshared_los = false", "[optical]\nshared_los = true"), ModelError, r"field 'Sigma0'"),
}


@pytest.mark.parametrize("case", list(ERRORS), ids=list(ERRORS))
def test_errors_name_the_key(tmp_path, case):
    (old, new), kind, pattern = ERRORS[case]
    text = _edit(PAPER.read_text(), old, new)
    if case == "random shared LoS":
        text = _edit(text, "x0 = [40.0, 20.0]", "x0 = [40.0, 20.0]\nSigma0 = [[1.0, 0.0], [0.0, 1.0]]")
    path = _write(tmp_path, text)
    with pytest.raises(kind, match=pattern) as info:
        load_scenario(path)
    assert isinstance(info.value, BeamswarmError)
    assert str(info.value).startswith(f"{path}: "), str(info.value)


def test_neither_form_is_an_error(tmp_path):
    text = GENERAL.replace("[model]", "[modell]")
    with pytest.raises(ScenarioError, match="unknown key 'modell'"):
        load_scenario(_write(tmp_path, text))
    start = GENERAL.index("[model]")
    text = GENERAL[:start] + GENERAL[GENERAL.index("[cost]"):]
    with pytest.raises(ScenarioError, match=r"got neither"):
        load_scenario(_write(tmp_path, text))


def test_general_form_errors_name_the_field(tmp_path):
    with pytest.raises(ScenarioError, match=r"key 'model\.shared': expected a list of booleans"):
        load_scenario(_write(tmp_path, _edit(GENERAL, "shared = [false, false]", "shared = [\"no\", false]")))
    with pytest.raises(ModelError, match=r"field 'shared': expected 2 booleans"):
        load_scenario(_write(tmp_path, _edit(GENERAL, "shared = [false, false]", "shared = [false]")))
    with pytest.raises(ModelError, match=r"field 'rho0'"):
        load_scenario(_write(tmp_path, _edit(GENERAL, "rho0 = [[0.0, 0.0], [0.0, 0.01]]", "rho0 = 0.01")))
    with pytest.raises(ModelError, match=r"field 'tracking_weight'"):
        load_scenario(_write(tmp_path, _edit(GENERAL, "tracking_weight = 3.0", "tracking_weight = -3.0")))


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError, match="scenario file not found: ") as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_a_non_table_where_a_table_belongs(tmp_path):
    text = GENERAL.replace("[initial]\nx0 = [1.0, 0.0]\n", "").replace("name = ", "initial = 1\nname = ")
    with pytest.raises(ScenarioError, match=r"key 'initial' must be a table"):
        load_scenario(_write(tmp_path, text))
