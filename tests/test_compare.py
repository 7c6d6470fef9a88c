"""compare(): Monte Carlo beside the exact theory, as one typed result.

Statistical checks: each comparison is a joint Holm test at family level ``ALPHA``; the
module runs four of them at fixed seeds, so a correct engine and theory fail it with
probability at most ``4 * ALPHA``. The power check derives its bias from the standard error.
"""

import math

import numpy as np
import pytest
from scipy import stats

from beamswarm import compare
from beamswarm.checks import mean_check
from beamswarm.comparison import BEST_RESPONSE
from beamswarm.engine import simulate
from beamswarm.errors import ModelError
from beamswarm.exact import exact_cost
from beamswarm.stats import z_quantile
from beamswarm.tables import LONG_COLUMNS
from conftest import paper_model

ALPHA = 0.01


@pytest.fixture(scope="module")
def paper_cmp():
    return compare(paper_model(), "mfg", n_agents=5, replicates=300, steps=40, rng=21, alpha=ALPHA)


def test_numbers_are_those_of_the_engine_and_the_theory(paper_cmp):
    """The assembly adds nothing of its own: the same seed gives the engine's numbers, and the exact
    values are exact_cost's at the run's dt and in continuous time."""
    md = paper_model()
    res = simulate(md, "mfg", n_agents=5, replicates=300, steps=40, rng=21)
    d = paper_cmp.to_dict()
    assert d["cost_mean"] == res.cost_mean and d["cost_stderr"] == res.cost_stderr
    assert d["cost_exact_discrete"] == exact_cost(md, "mfg", n_agents=5, steps=40).J_population
    assert d["cost_exact_finite_n"] == exact_cost(md, "mfg", n_agents=5).J_population
    assert d["cost_mean_field"] == exact_cost(md, "mfg", n_agents=math.inf).J_population
    assert d["exploitability"] > 0 and d["exploitability_discrete"] > 0


def test_joint_verdict_and_p_values(paper_cmp):
    cmp = paper_cmp
    labels = [c.label for c in cmp.checks]
    names = cmp.state_names
    assert labels == ["cost", f"mean_T[{names[0]}]", f"mean_T[{names[1]}]", "theta_sq_T", "power_T"]
    assert all(c.level == ALPHA / len(cmp.checks) for c in cmp.checks)
    methods = {c.label: c.method for c in cmp.checks}
    assert methods["cost"] == "t, 299 dof, sample variance"           # no exact law of the cost: Student t
    assert all(methods[k] == "z, exact variance" for k in labels[1:])   # Gaussian mean, |theta|^2, power: exact
    for c in cmp.checks:
        assert c.z == pytest.approx((c.estimate - c.exact) / c.stderr, rel=1e-15)
        if c.method.startswith("z"):   # two-sided normal p-value: |z| is exactly the quantile of 1 - p
            assert abs(c.z) == pytest.approx(z_quantile(1.0 - c.p_value), rel=1e-9)
        else:
            assert c.p_value == pytest.approx(2 * stats.t.sf(abs(c.z), c.replicates - 1), rel=1e-12)
    assert cmp.consistent, f"seed 21: {[(c.label, round(c.z, 2)) for c in cmp.checks]}"
    assert all(c.status == "pass" for c in cmp.checks) and cmp.verdict == "CONSISTENT"
    assert "CONSISTENT at family level 0.01" in cmp.summary()


def test_a_biased_exact_value_is_rejected(paper_cmp):
    """Power: an exact value off by 6 standard errors is rejected at the Bonferroni level (Holm's
    first step) with probability 1 - Phi(z_crit - 6) > 0.99 (z_crit = 3.29 for 5 checks at 0.01)."""
    res = paper_cmp.simulation
    good = paper_cmp.check("cost")
    biased = mean_check("cost", values=res.cost, exact=good.exact + 6.0 * good.stderr, level=good.level)
    assert biased.status == "reject" and biased.p_value < good.level, f"seed 21: z = {biased.z:.2f}"


def test_long_table(paper_cmp):
    df = paper_cmp.to_pandas()
    assert tuple(df.columns) == LONG_COLUMNS
    first = paper_cmp.state_names[0]
    row = df[(df.quantity == "mean_T_exact") & (df.component == first)]
    assert row["value"].item() == paper_cmp.check("mean_T", first).exact
    assert set(df[df.quantity == "mean"].component) == set(paper_cmp.state_names)
    assert df.attrs["kind"] == "comparison" and df.attrs["n_agents"] == 5


def test_best_response_deviator():
    """Agent 0 plays its exact Euler best response: its cost is checked, eps at dt is the best response's."""
    cmp = compare(paper_model(), "mfg", n_agents=5, replicates=300, steps=40, rng=22, deviator=BEST_RESPONSE)
    assert cmp.label == BEST_RESPONSE and cmp.simulation.deviator.startswith("best-response")
    assert cmp.reference.exploitability_discrete == cmp.reference.best_response.epsilon
    c = cmp.check("cost_agent0")
    assert c.exact == cmp.reference.discrete.J_agent0
    assert cmp.consistent, f"seed 22: {[(c.label, round(c.z, 2)) for c in cmp.checks]}"


@pytest.mark.parametrize("shared,policy,seed", [(False, "mfg", 23), (True, "mfg-feedback", 24)])
def test_coupled_gap_against_the_exact_gap(shared, policy, seed):
    """With coupling the pathwise cost gap is checked against J^N - J^inf at dt (own and shared LoS)."""
    cmp = compare(paper_model(shared=shared), policy, n_agents=4, replicates=300, steps=30, rng=seed, coupling=True)
    gap = cmp.check("cost_gap")
    assert gap.exact == cmp.reference.gap
    assert cmp.consistent, f"seed {seed}: {[(c.label, round(c.z, 2)) for c in cmp.checks]}"


def test_bad_settings():
    with pytest.raises(ModelError, match="alpha"):
        compare(paper_model(), n_agents=3, replicates=4, steps=5, alpha=1.5)
    with pytest.raises(ModelError, match="replicates"):
        compare(paper_model(), n_agents=3, replicates=1, steps=5)


def test_plot(paper_cmp):
    ax = paper_cmp.plot()
    assert "CONSISTENT" in ax.get_title()
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), paper_cmp.simulation.save_times)


def test_cost_mean_field_is_the_policys_own_limit(root):
    """simulate and sweep report the same cost_mean_field: the policy's own limit J^inf. Beside it
    the concept's solution value; a policy that is not its concept's limit solution (the
    deterministic-offset feedback under common noise, az/el scenario) gets a note saying the
    difference does not depend on N; the measured-mean feedback gets none."""
    from beamswarm import load_scenario
    from beamswarm.sweeps.core import ExactColumns

    model = load_scenario(root / "scenarios" / "azel.toml").model
    for policy, noted in (("mfg", True), ("mfg-feedback", False)):
        cmp = compare(model, policy, n_agents=3, replicates=4, steps=10, rng=1)
        d = cmp.to_dict()
        assert d["cost_mean_field"] == ExactColumns(model, policy, 10)(3)["cost_mean_field"]
        assert (d["cost_mean_field_note"] is not None) == noted, d["cost_mean_field_note"]
        if noted:
            assert "does not depend on N" in d["cost_mean_field_note"]
            assert abs(d["cost_mean_field"] - d["cost_solution"]) > 1e-6 * d["cost_solution"]


def test_default_policy_is_the_limit_equilibrium(root, capsys):
    import json

    from beamswarm.cli import main

    assert main(["simulate", str(root / "scenarios" / "shared_los.toml"), "--agents", "3", "--replicates", "4",
                 "--steps", "5", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["population_policy"] == "mfg-feedback" and "common noise" in out["policy_note"]
    assert compare(paper_model(), n_agents=3, replicates=4, steps=5, rng=1).label == "mfg"


def test_outage_and_bit_error_rate_in_the_comparison(root, capsys):
    """With tau (and snr_db) the comparison checks the outage probability and the OOK bit-error rate
    at T (Monte Carlo from the final states against the exact Gaussian values, exact variances):
    on the paper, shared-LoS and az/el (2-D theta) scenarios each testable check is within the
    Bonferroni bound at family level 0.01 over the six; a not-testable one names an R above the
    run's (az/el's bit-error rate is skewed 5.3, excess kurtosis 39: it needs more than 200)."""
    import json

    from beamswarm import load_scenario
    from beamswarm.cli import main

    names = ("paper", "shared_los", "azel")
    z_crit = z_quantile(1.0 - ALPHA / (2 * 2 * len(names)))
    tested = 0
    for seed, name in enumerate(names, start=41):
        model = load_scenario(root / "scenarios" / f"{name}.toml").model
        cmp = compare(model, n_agents=8, replicates=200, steps=30, rng=seed, tau=0.5, snr_db=10.0)
        for q in ("outage_T", "ber_T"):
            c = cmp.check(q)
            assert 0.0 < c.exact < 1.0 and c.method == "z, exact variance", (name, q, c.method)
            if c.testable:
                tested += 1
                assert abs(c.z) <= z_crit, f"{name} seed {seed}: {q} z = {c.z:.2f}"
            else:
                assert c.replicates_needed > 200 and "needs R >=" in c.note, c.note
    assert tested >= 4
    assert main(["simulate", str(root / "scenarios" / "paper.toml"), "--agents", "4", "--replicates", "20",
                 "--steps", "10", "--seed", "1", "--threshold", "0.5", "--snr-db", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"outage_T", "ber_T"} <= {c["quantity"] for c in out["checks"]}
    assert {c["status"] for c in out["checks"]} <= {"pass", "reject", "not-testable"}
    with pytest.raises(ModelError, match="snr_db"):
        compare(paper_model(), n_agents=3, replicates=4, steps=5, snr_db=10.0)
