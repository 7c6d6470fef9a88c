"""Smoke run of analysis/maneuver_link_study.py on scenarios/maneuver.toml at a tiny size (headless)."""

import importlib.util
import re
import sys

import numpy as np
import pandas as pd
import pytest


@pytest.fixture(scope="module")
def study_module(root):
    name = "maneuver_link_study"
    spec = importlib.util.spec_from_file_location(name, root / "analysis" / "maneuver_link_study.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(name, None)


def test_script_smoke(study_module, root, tmp_path):
    out = tmp_path / "study"
    rc = study_module.main([str(root / "scenarios" / "maneuver.toml"), str(out), "--agents", "5", "--replicates", "20",
                            "--steps", "20", "--seed", "3"])
    assert rc == 0
    for name in ("report.md", "table.csv", "link_over_time.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    text = (out / "report.md").read_text()
    assert "Time-varying fields:" in text and "| mfg-feedback |" in text and "| mfc-feedback |" in text
    df = pd.read_csv(out / "table.csv")
    assert set(df.policy) == {"mfg-feedback", "mfc-feedback"}
    assert {"outage_T", "ber_avg", "capacity_avg"} <= set(df.quantity)


def test_report_says_what_the_verdict_means(study_module, root, tmp_path):
    """The report gives each policy's verdict with its count of not-testable checks and explains it;
    the table has each check's status (at R = 20 nothing is testable: the verdict says so)."""
    out = tmp_path / "study"
    assert study_module.main([str(root / "scenarios" / "maneuver.toml"), str(out), "--agents", "5",
                              "--replicates", "20", "--steps", "20", "--seed", "3"]) == 0
    text = (out / "report.md").read_text()
    assert "What the verdict means: CONSISTENT says that no check that can be tested" in text
    assert "- mfg-feedback: NOT TESTABLE (0 tested" in text and "- mfc-feedback: NOT TESTABLE (0 tested" in text
    df = pd.read_csv(out / "table.csv")
    assert set(df.status) <= {"pass", "reject", "not-testable"} and "not-testable" in set(df.status)


@pytest.mark.slow
def test_script_at_its_default_sizes_is_not_rejected(study_module, root, tmp_path):
    """The README's command (N = 100, R = 200, K = 1000, the scenario's seed) reported INCONSISTENT for
    both policies (z = -6736 and -5.4e54 on the power factor and the capacity at T). Neither is now;
    the far-off-beam metrics at T are not testable."""
    out = tmp_path / "study"
    assert study_module.main([str(root / "scenarios" / "maneuver.toml"), str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "INCONSISTENT" not in text.split("What the verdict means")[0]
    df = pd.read_csv(out / "table.csv").set_index(["policy", "quantity"])
    assert df.loc[("mfc-feedback", "power_T"), "status"] == "not-testable"
    assert df.loc[("mfc-feedback", "capacity_T"), "status"] == "not-testable"
    # a tested check has a finite statistic (some were z = nan before)
    tested = df[df.status != "not-testable"]
    assert len(tested) and np.isfinite(tested.statistic).all(), tested
    # the README's account of this run is the report's: its counts of tested checks per policy
    readme = (root / "README.md").read_text()
    for policy in ("mfg-feedback", "mfc-feedback"):
        found = re.search(rf"- {policy}: CONSISTENT, (\d+) not testable \((\d+) tested, 0 rejected\)", text)
        assert found, text
        untested, tested = map(int, found.groups())
        assert f"`{policy}`: {tested} of {tested + untested} tested" in readme
