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


# ---------------------------------------------------------------- issue 19: one-line errors everywhere
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
SCALAR = ROOT / "scenarios" / "scalar.toml"
MANEUVER = ROOT / "scenarios" / "maneuver.toml"


def one_line(code, err, *words, status=2):
    """Exit ``status`` and one line on stderr holding ``words``, no traceback."""
    lines = err.strip().splitlines()
    assert code == status and len(lines) == 1, (code, err)
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def run_main(capsys, *argv):
    """``main(argv)`` in this process; (exit status, stdout, stderr). A usage error is status 2 too."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def cli(*args, timeout=120, env=None, pre=""):
    """The real console entry point in a fresh process (``pre``: Python run before it)."""
    code = pre + "import sys; from beamswarm.cli import main; sys.exit(main(sys.argv[1:]))"
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                       timeout=timeout, env=env)
    return p.returncode, p.stdout, p.stderr


def test_an_internal_error_is_one_line_and_debug_shows_the_traceback(monkeypatch, capsys):
    """An unexpected exception (a bug) is one line "internal error" pointing at --debug, exit 1; with
    --debug (before or after the command) it propagates with its traceback."""
    import beamswarm.cli.solve as solve_cmd

    def broken(args):
        raise RuntimeError("a bug\nover two lines")

    monkeypatch.setattr(solve_cmd, "run", broken)
    code, _, err = run_main(capsys, "solve", PAPER)
    line = one_line(code, err, "internal error: RuntimeError: a bug over two lines", "rerun with --debug", status=1)
    assert line.startswith("beamswarm solve: ")
    for argv in (["--debug", "solve", str(PAPER)], ["solve", str(PAPER), "--debug"]):
        with pytest.raises(RuntimeError, match="a bug"):
            main(argv)


def test_a_closed_stdout_pipe_exits_silently(tmp_path):
    """``beamswarm ... | true``: no BrokenPipeError, nothing on stderr, status 141 (128 + SIGPIPE)."""
    p = subprocess.run(["bash", "-c", f"'{sys.executable}' -m beamswarm solve '{PAPER}' | true; "
                                      "echo \"status ${PIPESTATUS[0]}\" >&2"], capture_output=True, text=True,
                       timeout=120)
    assert p.stderr.strip() == "status 141", p.stderr


def test_usage_errors_are_one_line(capsys):
    code, _, err = run_main(capsys, "solve", PAPER, "--steps", "many")
    one_line(code, err, "beamswarm solve: error: argument --steps", "see beamswarm solve --help")


@pytest.mark.parametrize("argv,words", [
    (("bench", "--agents", "2,,3"), ["--agents", "no empty entry"]),
    (("bench", "--small-agents", "1e9"), ["--small-agents", "integers"]),
    (("bench", "--small-agents", 10 ** 12), ["--small-agents 1000000000000", "of memory"]),
    (("bench", "--network-agents", 10 ** 12), ["--network-agents 1000000000000", "of memory"]),
])
def test_bench_sizes_name_their_own_flag(capsys, argv, words):
    code, _, err = run_main(capsys, *argv)
    line = one_line(code, err, *words)
    assert "--agents" not in line.replace(words[0], "") or words[0] == "--agents", line


@pytest.mark.parametrize("argv,words", [
    (("sweep", PAPER, "--agents", "3", "--replicates", 4, "--steps", 5, "--out", ""), ["--out", "folder name"]),
    (("study", ROOT / "scenarios" / "studies" / "paper_coupling_horizon.toml", "--out", ""), ["--out", "folder"]),
    (("solve", PAPER, "--plot", ""), ["--plot", "file name"]),
    (("link", PAPER, "--snr-db", 10, "--threshold", 0.5, "--agents", 3, "--replicates", 4, "--steps", 5, "--plot",
      ""), ["--plot", "file name"]),
])
def test_empty_paths_are_refused(capsys, tmp_path, monkeypatch, argv, words):
    """``--out ''`` used to write the store into the working directory (``table: /sweep.csv``);
    ``--plot ''`` was ignored."""
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(capsys, *argv)
    one_line(code, err, *words)
    assert list(tmp_path.iterdir()) == []


def test_a_figure_format_that_needs_latex_is_refused_before_the_work(capsys, tmp_path, monkeypatch):
    """``solve --plot x.pgf`` without LaTeX: one line naming the missing program (it was an 85-line
    RuntimeError after the solve, and the numbers were never printed); a figure that fails at
    write time comes after the printed numbers."""
    import shutil

    import matplotlib

    monkeypatch.setattr(shutil, "which", lambda name: None)     # as on a machine without LaTeX
    code, out, err = run_main(capsys, "solve", PAPER, "--plot", tmp_path / "x.pgf")
    one_line(code, err, "--plot", "x.pgf", matplotlib.rcParams["pgf.texsystem"], "not installed")
    assert out == ""
    from beamswarm.cli import _common

    def fails(self, *a, **k):
        raise RuntimeError("backend needs a tool")

    import matplotlib.figure

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", fails)
    code, out, err = run_main(capsys, "solve", PAPER, "--plot", tmp_path / "x.png")
    one_line(code, err, "--plot", "cannot write this figure", "backend needs a tool")
    assert "PoA" in out and _common.figure_path(tmp_path / "x.png") == tmp_path / "x.png"


@pytest.mark.parametrize("extra,words", [
    (("--snr-db", "1e6"), ["--snr-db 1e+06", "double precision"]),
    (("--snr-db=-1e6",), ["--snr-db -1e+06", "double precision"]),
    (("--snr-db", 10, "--agents", 10 ** 9), ["--agents 1000000000", "of memory"]),
    (("--snr-db", 10, "--steps", 10 ** 9), ["--steps 1000000000", "of memory"]),
    (("--snr-db", 10, "--replicates", 10 ** 9), ["--replicates 1000000000", "of memory"]),
    (("--snr-db", 10, "--time-points", 10 ** 9), ["--time-points 1000000000", "at most steps + 1 = 6"]),
])
def test_link_sizes_and_snr_are_one_line(capsys, extra, words):
    """link --snr-db 1e6 was an OverflowError; --agents/--steps 1e9 an _ArrayMemoryError;
    --replicates 1e9 spawned 1e9 seed sequences (5.9 GB); --time-points 1e9 was silently clamped."""
    base = {"--agents": 3, "--replicates": 4, "--steps": 5}
    flags = [e for e in extra if "=" in str(e)]
    pairs = [e for e in extra if "=" not in str(e)]
    for flag, value in zip(pairs[::2], pairs[1::2]):
        base[flag] = value
    argv = ["link", PAPER, "--threshold", 0.5, *flags] + [x for kv in base.items() for x in kv]
    code, _, err = run_main(capsys, *argv)
    one_line(code, err, *words)


def test_link_streams_are_the_spawned_children():
    """Replicate r draws from SeedSequence(seed).spawn(R)[r], built one at a time: the same numbers."""
    import numpy as np

    from beamswarm.link import monte_carlo_states
    from beamswarm.model import load_scenario

    model = load_scenario(PAPER).model
    _, states, _ = monte_carlo_states(model, "mfg", n_agents=3, replicates=3, steps=4, save_steps=[0, 4], rng=11)
    children = np.random.SeedSequence(11).spawn(3)
    lam, V = np.linalg.eigh(model.Sigma0)
    for r in range(3):
        g = np.random.default_rng(children[r])
        g.standard_normal((4, 3, model.q))
        g.standard_normal((4, 0))
        x_init = model.x0 + g.standard_normal((3, model.n)) @ (V * np.sqrt(np.clip(lam, 0, None))).T
        np.testing.assert_array_equal(states[r, 0], x_init)


@pytest.mark.parametrize("content,words", [
    ("not json", ["not the JSON", "JSONDecodeError"]), ("", ["it is empty"]), ("[1, 2]", ["got list"]),
    ('{"address": 5}', ["got address 5"]), (None, ["not a regular file"]),
])
def test_malformed_scheduler_files_are_one_line(capsys, tmp_path, content, words):
    """Non-JSON, empty, a list, a non-string address (AssertionError or TypeError before), /dev/zero
    ("no such file" before); nothing is created."""
    path = "/dev/zero" if content is None else tmp_path / "sched.json"
    if content is not None:
        path.write_text(content)
    code, _, err = run_main(capsys, "sweep", PAPER, "--agents", 3, "--replicates", 4, "--steps", 5, "--out",
                            tmp_path / "out", "--scheduler-file", path)
    one_line(code, err, "--scheduler-file", *words)
    assert not (tmp_path / "out").exists()


def test_workers_are_at_most_the_cores(capsys, tmp_path):
    import os

    n = (os.cpu_count() or 1) + 1
    code, _, err = run_main(capsys, "sweep", PAPER, "--agents", 3, "--replicates", 4, "--steps", 5, "--out",
                            tmp_path / "out", "--workers", n)
    one_line(code, err, f"--workers {n}", "CPUs", "--scheduler")


@pytest.mark.parametrize("flag, value", [("--workers", 1), ("--scheduler", "tcp://127.0.0.1:1")])
def test_the_missing_distributed_extra_is_named(tmp_path, flag, value):
    """Without dask.distributed installed, --workers and --scheduler are one line naming the extra
    (a ModuleNotFoundError before)."""
    code, _, err = cli("sweep", PAPER, "--agents", 3, "--replicates", 4, "--steps", 5, "--out", tmp_path / "o",
                       flag, value, pre="import sys; sys.modules['distributed'] = None; ")
    one_line(code, err, flag, "beamswarm[distributed]")


def test_a_tiny_divergence_is_refused_at_the_model(capsys, tmp_path):
    """divergence = 1e-300: 2/div^2 overflows (a ZeroDivisionError under --threshold before)."""
    path = edited_paper(ROOT, tmp_path, "divergence = 10.0", "divergence = 1e-300")
    code, _, err = run_main(capsys, "simulate", path, "--agents", 3, "--replicates", 4, "--steps", 5, "--threshold",
                            0.5)
    one_line(code, err, "field 'divergence'", "1e-300")


def test_a_given_matrix_of_another_size_names_the_first_field_it_disagrees_with(capsys, tmp_path):
    """A = 2 x 2 in the scalar model: the message names B (the first field after A), with the n that
    A gives (it named D before)."""
    text = SCALAR.read_text()
    path = tmp_path / "a2.toml"
    path.write_text(text.replace("A = 0.5", "A = [[0.5, 0.0], [0.0, 0.5]]", 1))
    code, _, err = run_main(capsys, "solve", path)
    one_line(code, err, "field 'B'", "n = 2 states, from A")


@pytest.mark.parametrize("t", ['["a", 0.4, 0.5, 0.7, 1.0]', '"abc"', "[[0.0], [0.4], [0.5], [0.7], [1.0]]"])
def test_a_schedule_with_non_numeric_times_names_t(capsys, tmp_path, t):
    text = MANEUVER.read_text()
    old = "A = { t = [0.0, 0.4, 0.5, 0.7, 1.0]"
    assert old in text
    path = tmp_path / "t.toml"
    path.write_text(text.replace(old, f"A = {{ t = {t}", 1))
    code, _, err = run_main(capsys, "solve", path)
    one_line(code, err, "optical.los.A.t", "list of numbers")


def test_newton_does_not_claim_no_solution_where_decoupling_solves(capsys, tmp_path):
    """R = 1e-4 makes the Riccati equation stiff: Newton's explicit-Euler start blows up at 2000
    steps, but the equation has a solution (decoupling solves it); the message says so."""
    path = tmp_path / "stiff.toml"
    path.write_text(SCALAR.read_text().replace("R = 1.0", "R = 1e-4", 1))
    assert run_main(capsys, "solve", path)[0] == 0
    code, _, err = run_main(capsys, "solve", path, "--method", "newton", "--steps", 2000)
    line = one_line(code, err, "stiff", "has a solution on [0, T]", "more steps")
    assert "no solution" not in line
