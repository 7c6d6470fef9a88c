"""Every shared rule has one public home, and the places that use it read it there: the save grid
(beamswarm.defaults.default_save_every), the memory budget of kept paths (beamswarm.budget.PATH_VALUES),
seeds (beamswarm.seeding, tests/test_arguments.py), the power factor's rate (beamswarm.model.power_rate),
and explicit fields instead of inference: ExactReference.on_graph, PowerLawFit.law."""

import dataclasses
import importlib

import numpy as np
import pytest

from beamswarm import budget
from beamswarm.defaults import SAVE_POINTS, default_save_every
from beamswarm.engine import simulate
from beamswarm.exact import exact_reference
from beamswarm.link import power_factor, received_power_factors
from beamswarm.model import power_rate
from beamswarm.network import NetworkSpec
from beamswarm.stats import fit_power_law
from beamswarm.testing import gap_rate_p_value, slope_quantile
from conftest import paper_model


@pytest.mark.parametrize("steps", [1, 49, 50, 99, 100, 1000])
def test_the_engine_saves_on_the_default_grid(steps):
    assert default_save_every(steps) == max(1, steps // SAVE_POINTS)
    res = simulate(paper_model(), "mfg", n_agents=2, replicates=2, steps=steps, rng=1)
    assert res.save_every == default_save_every(steps)


def test_one_memory_budget():
    """The engine's kept paths, its per-agent costs on a graph and a sweep batch's paths share one budget."""
    from beamswarm.sweeps import PATH_BUDGET

    simulation = importlib.import_module("beamswarm.engine.simulation")
    graph_runner = importlib.import_module("beamswarm.engine._graph_runner")
    assert simulation._PATH_LIMIT == graph_runner.AGENT_COST_LIMIT == PATH_BUDGET == budget.PATH_VALUES == 2 ** 22


def test_one_power_rate():
    """The model's rate, the link's sample factor and the pair's factors are exp(-power_rate(div) |theta|^2)."""
    model = paper_model()
    assert model.power_rate == power_rate(model.divergence) == 2.0 / model.divergence ** 2
    assert power_rate(None) == 0.0
    theta = np.array([[0.3, -1.2], [2.0, 0.5]])
    h = np.exp(-power_rate(10.0) * np.sum(theta ** 2, axis=-1))
    assert np.array_equal(power_factor(theta, 10.0), h)
    back, forth = received_power_factors(theta[0], theta[1], 10.0)
    assert (back, forth) == (h[1], h[0])


def test_the_reference_says_whether_it_is_on_a_graph():
    """``on_graph`` is a field, and every agent's exact cost is there without a network (it used to
    read the network's size and fail without one)."""
    model = paper_model()
    plain = exact_reference(model, "mfg", n_agents=4, steps=5, exploitability="none")
    assert plain.on_graph is False and plain.n_agents == 4 and plain.network is None
    J = plain.agents_exact()
    assert J.shape == (4,) and J[0] == plain.continuous.J_agent0 and np.all(J[1:] == plain.continuous.J_others)
    ring = exact_reference(model, "mfg", n_agents=6, steps=5, exploitability="none",
                           network=NetworkSpec(kind="ring", degree=2))
    assert ring.on_graph is True and ring.n_agents == 6 and ring.agents_exact("discrete").shape == (6,)


def test_a_fit_says_its_law():
    """A weighted fit (known standard errors) is normal, an ordinary one Student t; the p-value and
    the quantile read the field (replacing it changes them), not the interval's width."""
    N = np.array([2.0, 4.0, 8.0, 16.0, 32.0])
    y = 3.0 / N * np.exp(np.array([0.05, -0.04, 0.03, -0.02, 0.01]))
    weighted, ordinary = fit_power_law(N, y, 0.05 * y), fit_power_law(N, y)
    assert weighted.law == "normal" and ordinary.law == "t"
    as_t = dataclasses.replace(weighted, law="t")
    assert slope_quantile(as_t, 0.95) > slope_quantile(weighted, 0.95)
    assert gap_rate_p_value(as_t, -0.9) > gap_rate_p_value(weighted, -0.9)
