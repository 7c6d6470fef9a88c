"""Every code block of README.md and docs/*.md runs (docs/testing.md, "Docs that run").

The blocks are found with markdown-it-py, the CommonMark parser (fenced and indented blocks
alike, exactly as a Markdown renderer sees them), and run as a reader would run them, in a
copy of the repository (without the package, so the installed beamswarm is the one used), one
copy per Markdown file, the blocks of a file in document order. The info string after the
language says how (grammar in docs/testing.md):

    ```python                          a script (cwd = the copy, MPLBACKEND=Agg)
    ```python pytest                   a pytest module, run with python -m pytest
    ```bash / ```console               every command (console: the "$ " lines) in bash -e; an uncut
                                       console block must print the output it shows
    ```toml                            a scenario (fragment), loaded by the scenario loader
    ```LANG cut: --replicates 20       sizes cut: flags of commands, keywords of Python calls
    ```LANG sub: OLD => NEW; A => B    text replaced before running ({port}: a free local port)
    ```LANG slow                       run only under -m slow (CI's second step)
    ```bash ci                         the commands of .ci/run itself: checked to be there
    ```LANG norun: REASON              not run, and why
"""

from __future__ import annotations

import ast
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = ("README.md", *sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")))
LANGUAGES = ("python", "bash", "console", "toml", "text")
DIRECTIVES = ("cut", "sub", "norun")
FLAGS = ("slow", "pytest", "ci")
TIMEOUT_S = 600


@dataclass(frozen=True)
class Block:
    """One code block: where it is, its info string parsed, its text."""

    file: str
    line: int
    lang: str
    flags: frozenset
    cut: str | None
    sub: tuple          # ((old, new), ...)
    norun: str | None
    text: str

    @property
    def id(self) -> str:
        return f"{self.file}:{self.line}"


def parse_info(info: str, where: str) -> dict:
    """``LANG [FLAGS] [cut: ...] [sub: ...] [norun: ...]`` as a dict; an unknown word is an error."""
    lang, _, rest = info.strip().partition(" ")
    if lang not in LANGUAGES:
        raise ValueError(f"{where}: code block language {lang or '(none)'!r}; expected one of {', '.join(LANGUAGES)} "
                         f"(docs/testing.md)")
    parts = re.split(r"\b(cut|sub|norun):", rest)
    flags = parts[0].split()
    for f in flags:
        if f not in FLAGS:
            raise ValueError(f"{where}: unknown word {f!r} in the info string; flags: {', '.join(FLAGS)}; "
                             f"directives: {', '.join(d + ':' for d in DIRECTIVES)}")
    out = {"lang": lang, "flags": frozenset(flags), "cut": None, "sub": (), "norun": None}
    for key, value in zip(parts[1::2], parts[2::2]):
        value = value.strip()
        if not value:
            raise ValueError(f"{where}: '{key}:' without a value")
        if key == "sub":
            pairs = []
            for pair in value.split(";"):
                old, arrow, new = pair.partition("=>")
                if not arrow:
                    raise ValueError(f"{where}: sub: expected 'OLD => NEW; ...', got {pair!r}")
                pairs.append((old.strip(), new.strip()))
            out["sub"] = tuple(pairs)
        else:
            out[key] = value
    if lang == "text" and out["norun"] is None:
        raise ValueError(f"{where}: a text block must say why it does not run (```text norun: REASON```)")
    return out


def collect_blocks(files=DOC_FILES) -> tuple:
    """``(blocks, problems)``: every well-formed code block of ``files`` (relative to the
    repository root) in document order, and a line for each that is not."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark")
    blocks, problems = [], []
    for name in files:
        for tok in md.parse((ROOT / name).read_text()):
            if tok.type not in ("fence", "code_block"):
                continue
            line = tok.map[0] + 1
            if tok.type == "code_block":
                problems.append(f"{name}:{line}: an indented code block; fence it with a language and, if it does "
                                f"not run, 'norun: REASON' (docs/testing.md)")
                continue
            try:
                info = parse_info(tok.info, f"{name}:{line}")
            except ValueError as exc:
                problems.append(str(exc))
                continue
            blocks.append(Block(file=name, line=line, text=tok.content, **info))
    return blocks, problems


BLOCKS, PROBLEMS = collect_blocks()


def _params():
    for b in BLOCKS:
        marks = [pytest.mark.slow] if "slow" in b.flags else []
        yield pytest.param(b, id=f"{b.id}-{b.lang}", marks=marks)


# ---------------------------------------------------------------- shell commands
_OPERATORS = {"&&", "||", "|", "&", ";"}


def shell_commands(block: Block) -> list:
    """The logical commands of a bash block (every line) or a console block (the ``$ `` lines),
    continuation lines joined, comments dropped, ``sub:`` applied; each as a list of tokens."""
    text = block.text
    for old, new in block.sub:
        if old not in text:
            raise AssertionError(f"{block.id}: sub: {old!r} is not in the block")
        text = text.replace(old, new.replace("{port}", str(free_port())) if "{port}" in new else new)
    lines, commands, current = text.splitlines(), [], None
    for line in lines:
        if current is None:
            if block.lang == "console":
                if not line.startswith("$ "):
                    continue          # output
                line = line[2:]
            current = ""
        current += line
        if current.rstrip().endswith("\\"):
            current = current.rstrip()[:-1] + " "
            continue
        lex = shlex.shlex(current, posix=True, punctuation_chars=";&|")
        lex.whitespace_split, lex.commenters = True, "#"
        tokens = list(lex)
        if tokens:
            commands.append(tokens)
        current = None
    return commands


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (``{port}`` in a ``sub:``)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def apply_cut_flags(commands: list, cut: str, where: str) -> list:
    """Replace the value of every ``--flag`` of ``cut`` in every command that has it."""
    tokens = shlex.split(cut)
    if len(tokens) % 2 or not all(t.startswith("--") for t in tokens[::2]):
        raise AssertionError(f"{where}: cut: expected '--flag value' pairs, got {cut!r}")
    values, used = dict(zip(tokens[::2], tokens[1::2])), set()
    out = []
    for cmd in commands:
        cmd = list(cmd)
        for i, tok in enumerate(cmd[:-1]):
            if tok in values:
                cmd[i + 1] = values[tok]
                used.add(tok)
        out.append(cmd)
    if set(values) - used:
        raise AssertionError(f"{where}: cut: {sorted(set(values) - used)} in no command of the block (stale cut)")
    return out


def _join(tokens: list) -> str:
    return " ".join(t if t in _OPERATORS or t.startswith("~/") else shlex.quote(t) for t in tokens)


def _env() -> dict:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONHASHSEED="0")
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env.pop("PYTHONPATH", None)
    return env


def _run(args, cwd, where, *, shell_script=None):
    """Run in a new process group, output to a file (a background ``cmd &`` may keep a pipe open);
    whatever the block left running is ended with it."""
    log = Path(cwd) / f".doc_block_{os.getpid()}.log"
    with log.open("w") as fh:
        proc = subprocess.Popen(args, cwd=cwd, env=_env(), stdout=fh, stderr=subprocess.STDOUT, text=True,
                                start_new_session=True)
        try:
            proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        finally:
            try:
                os.killpg(proc.pid, signal.SIGTERM)   # the block's background processes
            except ProcessLookupError:
                pass
    out = log.read_text()
    log.unlink()
    shown = f"\n--- script ---\n{shell_script}" if shell_script else ""
    if proc.returncode != 0:
        what = f"still running after {TIMEOUT_S} s" if proc.returncode == -signal.SIGKILL else \
            f"exit status {proc.returncode}"
        raise AssertionError(f"{where}: {what}{shown}\n--- output ---\n{out[-6000:]}")
    return out


# ---------------------------------------------------------------- python
def apply_cut_keywords(source: str, cut: str, where: str):
    """The block's module with every keyword argument ``name=`` of ``cut`` replaced in every call."""
    tree = ast.parse(source, filename=where)
    keywords = re.sub(r",?\s+(?=[A-Za-z_]\w*=)", ", ", cut.strip())   # "a=1 b=[2, 3]" or "a=1, b=[2, 3]"
    try:
        given = ast.parse(f"f({keywords})", mode="eval").body.keywords
    except SyntaxError:
        raise AssertionError(f"{where}: cut: expected 'name=value' keywords, got {cut!r}") from None
    values, used = {k.arg: k.value for k in given}, set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            for kw in node.keywords:
                if kw.arg in values:
                    kw.value = ast.copy_location(values[kw.arg], kw.value)
                    used.add(kw.arg)
    if set(values) - used:
        raise AssertionError(f"{where}: cut: {sorted(set(values) - used)} in no call of the block (stale cut)")
    return ast.unparse(ast.fix_missing_locations(tree))


# ---------------------------------------------------------------- toml
def _merge(base: dict, fragment: dict) -> dict:
    out = dict(base)
    for key, value in fragment.items():
        out[key] = _merge(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return out


def load_toml_block(block: Block, cwd: Path) -> None:
    """A complete scenario (it has ``name``) loads as it is; a fragment is merged into
    scenarios/paper.toml ([optical] fragments) or scenarios/scalar.toml ([model] fragments)
    and must load; a study file (it has ``[[vary]]``) is written to scenarios/studies/ and
    loads with its scenario (every point validated)."""
    from beamswarm.model.scenario import scenario_from_data

    data = tomllib.loads(block.text)
    if "vary" in data:
        from beamswarm.sweeps.study import load_study

        path = cwd / "scenarios" / "studies" / f"doc_block_{block.line}.toml"
        path.write_text(block.text)
        load_study(path)
        return
    if "name" not in data:
        base = "scalar" if "model" in data else "paper"
        data = _merge(tomllib.loads((ROOT / "scenarios" / f"{base}.toml").read_text()), data)
        if "model" in data:
            data.pop("optical", None)
    scenario_from_data(data, f"{block.id} (toml block)")


# ---------------------------------------------------------------- the test
@pytest.fixture(scope="session")
def doc_copies(tmp_path_factory):
    """One copy of the repository per Markdown file (without the package and outputs)."""
    copies = {}

    def get(name):
        if name not in copies:
            dst = tmp_path_factory.mktemp(name.replace("/", "_").replace(".", "_"))
            shutil.copytree(ROOT, dst, dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns(".git", "beamswarm", "out", "results", "__pycache__",
                                                          "*.egg-info", ".pytest_cache", "build", "dist"))
            copies[name] = dst
        return copies[name]

    return get


@pytest.mark.parametrize("block", list(_params()))
def test_doc_block_runs(block, doc_copies):
    if block.norun is not None:
        assert len(block.norun.split()) >= 2, f"{block.id}: norun: give a reason, got {block.norun!r}"
        return
    cwd = doc_copies(block.file)
    if block.lang == "python":
        source = block.text if block.cut is None else apply_cut_keywords(block.text, block.cut, block.id)
        name = f"test_doc_block_{block.line}.py" if "pytest" in block.flags else f"doc_block_{block.line}.py"
        (cwd / name).write_text(f"# {block.id}\n{source}")
        args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", name] if "pytest" in block.flags \
            else [sys.executable, name]
        _run(args, cwd, block.id)
    elif block.lang in ("bash", "console"):
        commands = shell_commands(block)
        assert commands, f"{block.id}: no command in the block"
        if "ci" in block.flags:
            ci = {_normal(shlex.split(line, comments=True)) for line in (ROOT / ".ci" / "run").read_text().splitlines()}
            for cmd in commands:
                assert _normal(cmd) in ci, f"{block.id}: {_join(cmd)!r} is not a command of .ci/run"
            return
        if block.cut is not None:
            commands = apply_cut_flags(commands, block.cut, block.id)
        script = "set -euo pipefail\n" + "\n".join(_join(c) for c in commands) + "\n"
        out = _run(["bash", "-c", script], cwd, block.id, shell_script=script)
        if block.lang == "console" and block.cut is None and not block.sub:
            check_output(block, out)
    elif block.lang == "toml":
        load_toml_block(block, cwd)
    else:
        raise AssertionError(f"{block.id}: a {block.lang} block must say norun: REASON")


_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _same_token(shown: str, printed: str) -> bool:
    """Equal, or two numbers within two units of the shown number's last digit (another machine's
    last bits may round the other way), or both below 1e-6 (residuals at round-off level)."""
    if shown == printed:
        return True
    m = _NUMBER.match(shown)
    if m and _NUMBER.match(printed):
        x, y = float(shown), float(printed)
        if abs(x) < 1e-6 and abs(y) < 1e-6:
            return True
        decimals = len(m.group(1).partition(".")[2])
        unit = 10.0 ** (-decimals + (int(m.group(2)[1:]) if m.group(2) else 0))
        return abs(x - y) <= 2 * unit
    return False


def check_output(block: Block, out: str) -> None:
    """A console block run at its own sizes prints what it shows: every shown output line is a line
    of the output (in order), word for word, numbers to 1e-6 relative (machines' last digits)."""
    shown, lines = [], block.text.splitlines()
    command = False
    for line in lines:
        if line.startswith("$ "):
            command = line.rstrip().endswith("\\")
            continue
        if command:
            command = line.rstrip().endswith("\\")
            continue
        if line.strip() and line.strip() != "...":
            shown.append(line.split())
    produced = [line.split() for line in out.splitlines()]
    i = 0
    for want in shown:
        while i < len(produced) and not (len(produced[i]) == len(want) and
                                         all(_same_token(a, b) for a, b in zip(want, produced[i]))):
            i += 1
        assert i < len(produced), f"{block.id}: the block shows {' '.join(want)!r}; the command printed:\n{out}"
        i += 1


def _normal(tokens) -> tuple:
    """A command without a leading ``python -m`` (``pip`` and ``python -m pip`` are one command)."""
    tokens = list(tokens)
    if tokens[:2] == ["python", "-m"]:
        tokens = tokens[2:]
    return tuple(tokens)


def test_every_doc_block_is_fenced_and_marked():
    """Every code block is fenced, with a known language and a well-formed info string (a block
    that does not run says why); only those are run above."""
    assert not PROBLEMS, "\n".join(PROBLEMS)
    assert len(BLOCKS) > 20


# ---------------------------------------------------------------- the scenario reference
def reference_keys(section: str) -> dict:
    """``{key: type cell}`` of the reference tables in the ``## section`` of docs/scenarios.md."""
    text = (ROOT / "docs" / "scenarios.md").read_text()
    parts = re.split(r"^## (.+)$", text, flags=re.M)
    body = dict(zip(parts[1::2], parts[2::2]))[section]
    rows = {}
    for line in body.splitlines():
        m = re.match(r"^\| `([\w.]+)` \| ([^|]*(?:\\\|[^|]*)*) \|", line)
        if m:
            assert m.group(1) not in rows, f"docs/scenarios.md: {m.group(1)} twice"
            rows[m.group(1)] = m.group(2)
    return rows


def test_scenario_reference_lists_every_key_the_loader_accepts():
    from beamswarm.model.scenario import KEYS, SCHEDULABLE

    accepted = {f"{path}.{key}" if path else key for path, (req, opt) in KEYS.items() for key in req + opt}
    documented = reference_keys("Scenario files")
    assert not accepted - set(documented), f"keys the loader accepts that docs/scenarios.md does not list: " \
                                           f"{sorted(accepted - set(documented))}"
    assert not set(documented) - accepted, f"keys docs/scenarios.md lists that the loader refuses: " \
                                           f"{sorted(set(documented) - accepted)}"
    for key, kind in documented.items():
        path, _, leaf = key.rpartition(".")
        schedulable = leaf in SCHEDULABLE.get(path, ())
        assert schedulable == ("breakpoints" in kind), \
            f"docs/scenarios.md: {key} may{'' if schedulable else ' not'} be a table of breakpoints; its type says {kind!r}"


def test_schedule_and_study_references_list_every_key():
    from beamswarm.model.timevar import SCHEDULE_KEYS
    from beamswarm.sweeps.study import KEYS

    assert set(reference_keys("Tables of breakpoints")) == set(SCHEDULE_KEYS)
    study = {f"{path}.{key}" if path else key for path, (req, opt) in KEYS.items() for key in req + opt}
    assert set(reference_keys("Study files")) == study


def test_every_study_file_loads():
    """The committed study files load (docs blocks may run them on a cut copy)."""
    from beamswarm.sweeps.study import load_study

    files = sorted((ROOT / "scenarios" / "studies").glob("*.toml"))
    assert files
    for f in files:
        assert load_study(f).points()


# ---------------------------------------------------------------- the table schema the docs state
def test_collections_prepend_their_keys_to_the_long_schema():
    """README / docs/architecture.md / beamswarm/tables.py: a StudyResult's table is ``point``, the
    varied fields, ``N``, then the five long columns; a BenchResult's ``model, network, N``, then
    the same five; the PoA table says J_mfg / J_mfc."""
    import pandas as pd

    from beamswarm.engine.bench import BenchResult
    from beamswarm.sweeps.study import STUDY_COLUMNS, StudyResult, load_study
    from beamswarm.tables import LONG_COLUMNS

    study = load_study(ROOT / "tests" / "data" / "study_tiny.toml")
    rows = [{"point": i, **{v.column: x for v, x in zip(study.vary, values)}, "N": N,
             **{c: float(10 * i + j) for j, c in enumerate(STUDY_COLUMNS[1:])}}
            for i, values in enumerate(study.points()) for N in study.agents]
    table = pd.DataFrame(rows)
    df = StudyResult(table=table, study=study, sweeps=()).to_pandas()
    keys = ["point", "cost.Qbar (scale)", "T", "N"]
    assert list(df.columns) == keys + list(LONG_COLUMNS)
    assert len(df) == len(table) * (len(STUDY_COLUMNS) - 1)
    back = df.pivot_table(index=keys, columns="quantity", values="value").reset_index()
    assert np.array_equal(back.sort_values(["point", "N"])["PoA"].to_numpy(), table["PoA"].to_numpy())
    assert df["replicate"].isna().all() and df["time"].isna().all() and (df["component"] == "").all()

    row = {"model": "paper", "network": "complete", "mean_degree": 9.0, "n_agents": 10, "steps": 4, "threads": 1,
           "engine_agent_steps_per_s": 1e8, "sampler": "lanes", "engine_over_engine_sfc64": None}
    small = {"model": "paper", "n_agents": 2, "replicates": 100, "steps": 4, "threads": 1, "agent_steps_per_s": 1e7,
             "large_n": 10}
    bench = BenchResult(rows=[row], threads=1, steps=4, numpy_steps=4, compile_s=0.1, compile_source="cache",
                        peak_rss_mb=1.0, cpu_count=2, startup={"import beamswarm": 0.04}, first_call={1000: 0.1},
                        small=[small])
    df = bench.to_pandas()
    assert list(df.columns) == ["model", "network", "N"] + list(LONG_COLUMNS)
    got = {(q, c, None if pd.isna(n) else int(n)): v for q, c, n, v in
           zip(df["quantity"], df["component"], df["N"], df["value"])}
    assert got[("engine_agent_steps_per_s", "", 10)] == 1e8 and got[("mean_degree", "", 10)] == 9.0
    assert np.isnan(got[("engine_over_engine_sfc64", "", 10)])
    assert got[("agent_steps_per_s", "many replicates", 2)] == 1e7
    assert got[("startup_s", "import beamswarm", None)] == 0.04 and got[("first_call_s", "", 1000)] == 0.1
    assert df.attrs["threads"] == 1 and df.attrs["sampler"] == "lanes"


def test_price_of_anarchy_table_names_the_costs_as_the_cli():
    from beamswarm import load_scenario, price_of_anarchy

    p = price_of_anarchy(load_scenario(ROOT / "scenarios" / "scalar.toml").model, steps=200)
    df = p.to_pandas()
    whole = df[df.component == ""].set_index("quantity")["value"]
    assert set(whole.index) == {"poa", "J_mfg", "J_mfc"}
    assert whole["J_mfg"] == p.J_mfg and whole["J_mfc"] == p.J_mfc and whole["poa"] == p.poa
