import os
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))


@pytest.fixture(scope="session")
def root():
    return ROOT


def scenario_model(name):
    from beamswarm.model import load_scenario

    return load_scenario(ROOT / "scenarios" / f"{name}.toml").model
