"""A user's statistical tests of their own scenario file, with beamswarm.testing and its pytest plugin.

Run with ``pytest examples/test_my_scenario.py`` (the plugin loads itself once beamswarm is
installed); ``--beamswarm-fpr 100`` reruns the statistical tests over 100 seeds and reports
how often each rejects, against its alpha. The scenario (the paper's numbers, a scalar
pointing angle tracking its own line of sight) is written into a temporary folder here so
that the example is one file; a real project keeps it in ``scenarios/`` and passes its path.
"""

import pytest

from beamswarm import compare, load_scenario
from beamswarm.testing import assert_consistent, assert_exploitability_below, assert_mean_tracks_eta

SCENARIO = """
name = "my_tracker"
T = 1.0

[optical]
shared_los = false
divergence = 10.0

[optical.pointing]
A = 1.5
B = 1.0
Gamma = 1.0
rho = 0.25
C = 1.0
state_names = ["pointing"]

[optical.los]
A = 1.0
Gamma = 1.0
rho = 0.25
C = 1.0
state_names = ["los"]

[cost]
Q = [[90.0, 0.0], [0.0, 30.0]]
Qbar = [[10.0, 0.0], [0.0, 5.0]]
Q_T = [[1.0, 0.0], [0.0, 1.0]]
Qbar_T = [[4.5, 0.0], [0.0, 2.5]]
R = [[130.0]]

[initial]
x0 = [40.0, 20.0]
"""

ALPHA = 0.01                               # each statistical test below fails a correct model w.p. <= 1%
RUN = dict(n_agents=5, replicates=100, steps=20)


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "my_tracker.toml"
    path.write_text(SCENARIO)
    return path


@pytest.mark.statistical(alpha=ALPHA)
def test_monte_carlo_matches_exact_theory(scenario_file, beamswarm_rng, beamswarm_record):
    scenario = load_scenario(scenario_file)
    comparison = compare(scenario.model, "mfg", rng=beamswarm_rng, **RUN)
    assert_consistent(comparison, alpha=ALPHA, scenario=scenario, record=beamswarm_record)


@pytest.mark.statistical(alpha=ALPHA)
def test_empirical_mean_tracks_eta(scenario_file, beamswarm_rng, beamswarm_record):
    scenario = load_scenario(scenario_file)
    comparison = compare(scenario.model, "mfg", rng=beamswarm_rng, **RUN)
    assert_mean_tracks_eta(comparison, alpha=ALPHA, scenario=scenario, record=beamswarm_record)


def test_mean_field_policy_is_an_approximate_nash_equilibrium(scenario_file):
    # exact, no Monte Carlo: eps_N of the paper's numbers is about 3.0e2 at N = 5 and falls like 1/N
    assert_exploitability_below(load_scenario(scenario_file).model, "mfg", [5, 10], eps=400.0)
