"""Smoke run of analysis/maneuver_link_study.py on scenarios/maneuver.toml at a tiny size (headless)."""

import importlib.util
import sys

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
