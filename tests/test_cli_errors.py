"""Bad input gives one line naming the problem and exit status 2, from the real console script."""

import subprocess
import sys

import pytest

from beamswarm.cli import main


def edited_paper(root, tmp_path, old, new):
    text = (root / "scenarios" / "paper.toml").read_text()
    assert old in text, old
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


CASES = {
    # name: (old text, new text, words the message must contain)
    "wrong shape": ("Q = [[90.0, 0.0], [0.0, 30.0]]", "Q = [[90.0, 0.0, 0.0], [0.0, 30.0, 0.0]]", ["Q", "shape"]),
    "indefinite R": ("R = [[130.0]]", "R = [[-130.0]]", ["R", "positive definite"]),
    "NaN": ("Qbar = [[10.0, 0.0], [0.0, 5.0]]", "Qbar = [[nan, 0.0], [0.0, 5.0]]", ["Qbar", "finite"]),
    "unknown key": ("[initial]", "[initial]\nx00 = 3", ["unknown key", "x00"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_exit_2(root, tmp_path, capsys, case):
    old, new, words = CASES[case]
    path = edited_paper(root, tmp_path, old, new)
    assert main(["solve", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err


def test_missing_file_exit_2(tmp_path, capsys):
    assert main(["solve", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "not found" in err and "nope.toml" in err and len(err.splitlines()) == 1


def test_console_script_exit_code(tmp_path):
    """The installed entry point (python -m beamswarm) maps errors to status 2 too."""
    r = subprocess.run([sys.executable, "-m", "beamswarm", "solve", str(tmp_path / "missing.toml")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not found" in r.stderr
