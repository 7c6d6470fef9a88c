"""One argument convention across the public API (docs/architecture.md, "An entry point's arguments"):
``model, policy`` positional first, ``rng=`` for randomness with one rule, ``sampler=`` wherever the
engine runs, ``exploitability=`` of one type."""

import inspect

import numpy as np
import pytest

import beamswarm
from beamswarm import compare, run_sweep, simulate, solve, sweep
from beamswarm.errors import ModelError, SimulationError
from beamswarm.exact import exact_reference
from beamswarm.link import link_report, link_study
from beamswarm.seeding import SEED_BITS, resolve_seed
from beamswarm.sweeps import SweepError
from conftest import paper_model, scenario_model

SWEEP = dict(n_agents=[2, 3], replicates=6, steps=5, batch_size=3)


def test_the_rng_rule():
    """None draws 63 bits of fresh entropy; an int is itself; a SeedSequence gives 63 bits of its state
    (its spawned children differ); a Generator one draw, refused where seeds are keyed."""
    a, b = resolve_seed(None), resolve_seed(None)
    assert a != b and 0 <= a < 2 ** SEED_BITS and 0 <= b < 2 ** SEED_BITS
    assert resolve_seed(7) == 7 and resolve_seed(np.int64(7)) == 7
    ss = np.random.SeedSequence(7)
    kids = ss.spawn(2)
    assert resolve_seed(ss) == resolve_seed(np.random.SeedSequence(7)) != resolve_seed(kids[0]) != resolve_seed(kids[1])
    assert resolve_seed(np.random.default_rng(3)) == resolve_seed(np.random.default_rng(3))
    with pytest.raises(SimulationError, match="^rng: a numpy Generator cannot seed this: its seeds are keyed per point"):
        resolve_seed(np.random.default_rng(3), keyed=True)
    for bad in (-1, 1.5, True, "7"):
        with pytest.raises(SimulationError, match="^rng: expected"):
            resolve_seed(bad)


@pytest.mark.parametrize("entry", [sweep, run_sweep])
def test_a_sweep_refuses_a_generator_in_one_line(entry, tmp_path):
    kw = dict(SWEEP, out=tmp_path / "s") if entry is run_sweep else SWEEP
    with pytest.raises(SweepError, match="^rng: a numpy Generator cannot seed this: its seeds are keyed per point and "
                                         "batch") as err:
        entry(scenario_model("scalar"), "mfg", rng=np.random.default_rng(1), **kw)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "s").exists()
    with pytest.raises(SweepError, match="^rng: expected a non-negative seed, got -1"):
        entry(scenario_model("scalar"), "mfg", rng=-1, **kw)


def test_a_sweep_takes_a_seed_sequence_and_records_its_integer():
    model = scenario_model("scalar")
    ss = np.random.SeedSequence(11)
    a = sweep(model, "mfg", rng=ss, **SWEEP)
    assert a.plan.seed == resolve_seed(ss)
    assert a.table.equals(sweep(model, "mfg", rng=resolve_seed(ss), **SWEEP).table)
    assert not a.table.equals(sweep(model, "mfg", rng=0, **SWEEP).table)


def test_a_sweep_takes_the_sampler_as_a_setting(tmp_path):
    """``sampler=`` reaches the engine (other numbers), is in the plan and in sweep.json, and a folder of
    one sampler refuses a run with the other."""
    model = scenario_model("scalar")
    lanes = sweep(model, "mfg", rng=2, **SWEEP)
    sfc = sweep(model, "mfg", rng=2, sampler="sfc64", **SWEEP)
    assert sfc.plan.sampler == "sfc64" and lanes.plan.sampler == "lanes"
    assert not np.array_equal(lanes.table["cost_mean"], sfc.table["cost_mean"])
    stored = run_sweep(model, "mfg", rng=2, sampler="sfc64", out=tmp_path / "s", **SWEEP)
    assert stored.table.equals(sfc.table)
    with pytest.raises(SweepError, match="other settings.*sampler"):
        run_sweep(model, "mfg", rng=2, out=tmp_path / "s", **SWEEP)
    with pytest.raises(SweepError, match="^sampler: expected one of 'lanes', 'sfc64', got 'x'"):
        sweep(model, "mfg", rng=2, sampler="x", **SWEEP)


def test_exploitability_is_one_type():
    """``exploitability=`` takes the same three strings in compare and exact_reference; a bool is refused
    in one line that says which string it meant."""
    model = paper_model()
    kw = dict(n_agents=3, steps=5)
    for value, meant in ((True, "'both'"), (False, "'none'")):
        with pytest.raises(ModelError, match=f"^exploitability: expected 'both', 'continuous' or 'none' \\({meant}"):
            compare(model, "mfg", replicates=4, rng=1, exploitability=value, **kw)
        with pytest.raises(ModelError, match="^exploitability: expected"):
            exact_reference(model, "mfg", exploitability=value, **kw)
    cont = compare(model, "mfg", replicates=4, rng=1, exploitability="continuous", **kw)
    both = compare(model, "mfg", replicates=4, rng=1, **kw)
    assert cont.reference.exploitability == both.reference.exploitability
    assert cont.reference.exploitability_discrete is None and both.reference.exploitability_discrete is not None
    assert "(at dt)" not in cont.summary() and "(at dt)" in both.summary()
    assert compare(model, "mfg", replicates=4, rng=1, exploitability="none", **kw).reference.exploitability is None


def test_model_and_policy_come_first_and_rng_is_the_seed():
    """Every public entry point that plays a policy takes ``model, policy`` as its first two
    positional parameters and ``rng`` (never ``seed``) as a keyword."""
    entries = [simulate, compare, sweep, run_sweep, link_report, link_study, beamswarm.exact_cost,
               beamswarm.best_response, exact_reference, solve]
    for f in entries:
        params = list(inspect.signature(f).parameters.values())
        assert params[0].name == "model", f.__name__
        assert params[1].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD, f.__name__
        assert params[1].name in ("policy", "policies", "concept"), f.__name__
        assert "seed" not in inspect.signature(f).parameters, f.__name__
    assert solve(paper_model(), "mfg").J == solve(paper_model(), concept="mfg").J


def test_a_single_run_takes_a_generator_and_records_its_seed():
    model = paper_model()
    res = simulate(model, "mfg", n_agents=3, replicates=4, steps=5, rng=np.random.default_rng(4))
    again = simulate(model, "mfg", n_agents=3, replicates=4, steps=5, rng=res.seed)
    assert np.array_equal(res.cost, again.cost)
