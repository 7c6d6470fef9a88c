"""The command line speaks one vocabulary: one meaning per flag name across subcommands, a version,
help for every positional argument, and the link values printed in text mode."""

import argparse
import collections
import subprocess
import sys

import pytest

import beamswarm
from beamswarm.cli import build_parser, main
from conftest import ROOT

PAPER = str(ROOT / "scenarios" / "paper.toml")


def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def flag_meanings(subparsers) -> dict:
    """``{flag: {(action kind, metavar, nargs), ...}}`` over every subcommand."""
    seen = collections.defaultdict(set)
    for parser in subparsers.values():
        for a in parser._actions:
            for option in a.option_strings:
                if option.startswith("--") and option not in ("--help", "--debug"):
                    seen[option].add((type(a).__name__, a.metavar, a.nargs))
    return seen


def test_one_meaning_per_flag_name():
    """A flag takes the same kind of value (or none) under every subcommand: ``--plot PATH`` writes one
    figure (solve, link, nash); ``--figures`` writes a folder's figures (sweep, study); ``--threshold TAU``
    and ``--snr-db DB`` are the link's in simulate and link. The check of the check: a subcommand that
    used ``--plot`` as a bare flag (sweep, before) is found."""
    subs = _subparsers()
    assert {k: v for k, v in flag_meanings(subs).items() if len(v) > 1} == {}
    assert {("_StoreAction", "TAU", None)} == flag_meanings(subs)["--threshold"]
    assert {("_StoreAction", "DB", None)} == flag_meanings(subs)["--snr-db"]
    for name in ("solve", "link", "nash"):
        assert "--plot" in subs[name]._option_string_actions, name
    for name in ("sweep", "study"):
        assert "--figures" in subs[name]._option_string_actions and "--plot" not in subs[name]._option_string_actions
    bad = argparse.ArgumentParser()
    bad.add_argument("--plot", action="store_true")
    assert flag_meanings({**subs, "bad": bad})["--plot"] == {("_StoreAction", "PATH", None), ("_StoreTrueAction", None, 0)}


def test_every_positional_argument_has_help():
    missing = [f"{name} {a.dest}" for name, p in _subparsers().items() for a in p._actions
               if not a.option_strings and not isinstance(a, argparse._SubParsersAction) and not a.help]
    assert missing == []


def test_version():
    p = subprocess.run([sys.executable, "-m", "beamswarm", "--version"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == f"beamswarm {beamswarm.__version__}", p


def test_text_mode_simulate_prints_the_outage_and_the_bit_error_rate(capsys):
    """``simulate --threshold --snr-db`` without ``--json``: the outage and BER estimates beside their exact
    values (the same numbers as the JSON's checks)."""
    args = [PAPER, "--agents", "4", "--replicates", "30", "--steps", "10", "--seed", "2", "--threads", "1"]
    assert main(["simulate", *args, "--threshold", "0.5", "--snr-db", "10"]) == 0
    text = capsys.readouterr().out
    assert main(["simulate", *args, "--threshold", "0.5", "--snr-db", "10", "--json"]) == 0
    import json

    checks = {c["quantity"]: c for c in json.loads(capsys.readouterr().out)["checks"]}
    outage = next(line for line in text.splitlines() if line.startswith("outage at T"))
    ber = next(line for line in text.splitlines() if line.startswith("BER at T"))
    assert f"{checks['outage_T']['estimate']:.6g} +- " in outage and "P(h_T < 0.5)" in outage
    assert f"exact {checks['outage_T']['exact']:.6g}" in outage
    assert f"{checks['ber_T']['estimate']:.6g} +- " in ber and "at 10 dB" in ber
    assert main(["simulate", *args]) == 0
    assert "outage at T" not in capsys.readouterr().out


@pytest.mark.parametrize("command", ["sweep", "study"])
def test_the_folder_commands_write_figures_only_when_asked(command, tmp_path, capsys):
    if command == "sweep":
        argv = ["sweep", PAPER, "--agents", "2,3,4", "--replicates", "4", "--steps", "4", "--out", str(tmp_path)]
    else:
        study = tmp_path / "study.toml"
        study.write_text((ROOT / "tests" / "data" / "study_tiny.toml").read_text()
                         .replace('"../../scenarios/', f'"{ROOT}/scenarios/').replace("replicates = 40", "replicates = 4")
                         .replace("steps = 20", "steps = 4"))
        argv = ["study", str(study), "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    assert not list(tmp_path.rglob("*.png"))
    assert main(argv + ["--figures"]) == 0
    assert list(tmp_path.rglob("*.png"))
