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


def paper_model(shared=False, **changes):
    """The paper's example built in code (own LoS per agent), or its shared-LoS variant.

    Independent of the scenario loader on purpose: tests of the engine and the exact theory
    should not fail because of a scenario file. ``changes`` override fields.
    """
    import math

    import numpy as np

    from beamswarm.model import LQModel

    kw = dict(A=np.diag([1.5, 1.0]), B=[[1.0], [0.0]], Gamma=np.eye(2), D=math.sqrt(0.5) * np.eye(2),
              D0=np.zeros((2, 0)), Q=np.diag([90.0, 30.0]), Qbar=np.diag([10.0, 5.0]), Q_T=np.eye(2),
              Qbar_T=np.diag([4.5, 2.5]), R=[[130.0]], S=np.eye(2), S_T=np.eye(2), x0=[40.0, 20.0],
              Sigma0=np.zeros((2, 2)), T=1.0, C=[[1.0, -1.0]], divergence=10.0, name="paper")
    if shared:
        kw.update(D=[[math.sqrt(0.5)], [0.0]], D0=[[0.0], [math.sqrt(0.5)]], shared=(False, True),
                  name="paper-shared")
    kw.update(changes)
    return LQModel(**kw)
