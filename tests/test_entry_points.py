"""Every entry point reads the whole scenario, or refuses what it cannot do (issue 19).

One test, parametrised over entry points x scenario features: for each pair the entry point runs on
a small paper scenario and on the same scenario with the feature added, with the same seed. Either
the numbers change (the feature reached the computation; a dropped feature leaves every number of
the same seed bitwise equal: that is how ``sweep scenarios/paper_ring.toml`` wrote paper.toml's
table), or the run is refused with exit status 2 and one line naming the feature.

An entry point is a function ``run(scenario_path, tmp_path) -> dict`` of the numbers it reports
(:data:`ENTRY_POINTS`); a feature is an edit of the scenario's text and the words a refusal of it
must contain (:data:`FEATURES`). A new entry point (``beamswarm nash``, say) is one more entry of
:data:`ENTRY_POINTS`; a new scenario feature is one more entry of :data:`FEATURES`.
"""

import json
import math

import pandas as pd
import pytest

from beamswarm.cli import main
from beamswarm.errors import BeamswarmError
from conftest import ROOT

PAPER = (ROOT / "scenarios" / "paper.toml").read_text()
SIZES = {"agents": 4, "replicates": 6, "steps": 6, "seed": 3}


class Refused(Exception):
    """The entry point refused the scenario: exit status and stderr."""

    def __init__(self, code, err):
        super().__init__(err)
        self.code, self.err = code, err


def _cli(capsys, *argv):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    if code != 0:
        raise Refused(code, out.err)
    return out.out


def _numbers(obj, prefix="") -> dict:
    """Every number of a JSON value, by its path (times and timings left out)."""
    skip = ("wall_time", "agent_steps_per_s", "threads", "seconds")
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not any(s in str(k) for s in skip):
                out.update(_numbers(v, f"{prefix}.{k}"))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(_numbers(v, f"{prefix}[{i}]"))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out[prefix] = float(obj)
    return out


def _table(path) -> dict:
    t = pd.read_csv(path)
    return {f"{c}[{i}]": float(v) for c in t.columns for i, v in enumerate(t[c])
            if isinstance(v, (int, float)) and not isinstance(v, bool) and "wall" not in c}


def run_simulate(path, tmp_path, capsys):
    return _numbers(json.loads(_cli(capsys, "simulate", path, *_flags("agents", "replicates", "steps", "seed"),
                                    "--json")))


def run_compare(path, tmp_path, capsys):
    """The library entry point: ``compare`` on the scenario's model and network."""
    from beamswarm.comparison import compare
    from beamswarm.model import load_scenario

    try:
        sc = load_scenario(path)
        cmp = compare(sc.model, n_agents=SIZES["agents"], replicates=SIZES["replicates"], steps=SIZES["steps"],
                      rng=SIZES["seed"], network=sc.network)
    except BeamswarmError as exc:
        raise Refused(2, f"compare: error: {exc}\n") from None
    return _numbers(cmp.to_dict())


def run_sweep(path, tmp_path, capsys):
    out = tmp_path / "sweep"
    _cli(capsys, "sweep", path, "--agents", SIZES["agents"], *_flags("replicates", "steps", "seed"), "--out", out)
    return _table(out / "sweep.csv")


def run_study(path, tmp_path, capsys):
    study = tmp_path / "study.toml"
    study.write_text(f'scenario = "{path}"\nagents = [{SIZES["agents"]}]\nreplicates = {SIZES["replicates"]}\n'
                     f'steps = {SIZES["steps"]}\nseed = {SIZES["seed"]}\n[[vary]]\nfield = "T"\nvalues = [1.0]\n')
    _cli(capsys, "study", study, "--out", tmp_path / "study")
    return _table(tmp_path / "study" / "study.csv")


def run_link(path, tmp_path, capsys):
    return _numbers(json.loads(_cli(capsys, "link", path, "--snr-db", 10, "--threshold", 0.5,
                                    *_flags("agents", "replicates", "steps", "seed"), "--json")))


def run_nash(path, tmp_path, capsys):
    """The N-player equilibria (exact theory: no seed, no Monte Carlo)."""
    return _numbers(json.loads(_cli(capsys, "nash", path, "--agents", f"2,{SIZES['agents']}", "--json")))


def _flags(*names):
    return [x for n in names for x in (f"--{n}", SIZES[n])]


#: name -> run(scenario path, tmp_path, capsys) -> {number's path: value}
ENTRY_POINTS = {"simulate": run_simulate, "compare": run_compare, "sweep": run_sweep, "study": run_study,
                "link": run_link, "nash": run_nash}

_SCHEDULE = 'A = { t = [0.0, 0.5], values = [1.5, 2.5], interpolation = "previous" }'
#: name -> (edit of the scenario text, words of which a refusal names at least one)
FEATURES = {
    "network": (lambda t: t + '\n[network]\nkind = "ring"\ndegree = 2\n', ("network",)),
    "schedule": (lambda t: t.replace("A = 1.5", _SCHEDULE, 1), ("time-varying", "vary in time", "schedule")),
    "optical": (lambda t: t.replace("\nshared_los = false", "\nshared_los = true", 1), ("optical", "shared")),
    "schedule+network": (lambda t: t.replace("A = 1.5", _SCHEDULE, 1) + '\n[network]\nkind = "ring"\ndegree = 2\n',
                         ("network",)),
}


@pytest.fixture(scope="module")
def base_numbers(tmp_path_factory):
    """Each entry point on the plain scenario, once."""
    cache = {}

    def get(entry, capsys):
        if entry not in cache:
            folder = tmp_path_factory.mktemp(f"base-{entry}")
            path = folder / "paper.toml"
            path.write_text(PAPER)
            cache[entry] = ENTRY_POINTS[entry](path, folder, capsys)
        return cache[entry]

    return get


@pytest.mark.parametrize("feature", sorted(FEATURES))
@pytest.mark.parametrize("entry", sorted(ENTRY_POINTS))
def test_every_entry_point_reads_the_feature_or_refuses_it(entry, feature, base_numbers, tmp_path, capsys):
    edit, words = FEATURES[feature]
    text = edit(PAPER)
    assert text != PAPER, feature
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    base = base_numbers(entry, capsys)
    try:
        got = ENTRY_POINTS[entry](path, tmp_path, capsys)
    except Refused as r:
        lines = r.err.strip().splitlines()
        assert r.code == 2 and len(lines) == 1 and "Traceback" not in r.err, (entry, feature, r.code, r.err)
        assert any(w in lines[0] for w in words), (entry, feature, lines[0])
        return
    common = set(base) & set(got)
    assert common, (entry, feature)
    changed = [k for k in common if not (got[k] == base[k] or (math.isnan(got[k]) and math.isnan(base[k])))]
    assert changed, f"{entry} ignored the scenario's {feature}: every number of the same seed is unchanged"
