"""The sweep store: one writer at a time, atomic writes, checked reads, nothing dropped.

Real processes throughout: concurrent sweeps are two ``python -m beamswarm sweep`` processes
started together, and the crash test kills a real writer (``os._exit``) between writing a
batch and renaming it into place.
"""

import json
import os
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

from beamswarm.sweeps import SweepError, SweepWarning, open_sweep, run_sweep
from beamswarm.sweeps.store import Store, batch_path
from conftest import ROOT, scenario_model

SCALAR = ROOT / "scenarios" / "scalar.toml"
ARGS = ["--agents", "2,3", "--replicates", "6", "--steps", "5", "--seed", "4", "--batch-size", "3"]
KW = dict(n_agents=[2, 3], replicates=6, steps=5, rng=4, batch_size=3)


def sweep_cli(out, *extra, wait=True):
    cmd = [sys.executable, "-m", "beamswarm", "sweep", str(SCALAR), *ARGS, "--out", str(out), *extra]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    if not wait:
        return p
    out_, err = p.communicate(timeout=300)
    return p.returncode, out_, err


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    code, _, err = sweep_cli(out)
    assert code == 0, err
    return (out / "sweep.csv").read_bytes()


@pytest.mark.parametrize("attempts", [pytest.param(3, id="3"), pytest.param(20, id="20", marks=pytest.mark.slow)])
def test_two_writers_one_is_refused_cleanly(tmp_path, reference, attempts):
    """Two identical sweeps started together into one OUT, ``attempts`` times (3 in the default run,
    20 under -m slow, to meet more of the race's timings): each time both finish, or one finishes and
    the other is refused in one line naming the holder; the table is the single run's."""
    for attempt in range(attempts):
        out = tmp_path / f"try{attempt}"
        procs = [sweep_cli(out, wait=False) for _ in range(2)]
        results = [(p.wait(timeout=300), *p.communicate()) for p in procs]
        codes = sorted(r[0] for r in results)
        assert codes in ([0, 0], [0, 2]), f"try {attempt}: exit codes {codes}: {[r[2] for r in results]}"
        for code, _, err in results:
            if code == 2:
                lines = err.strip().splitlines()
                assert len(lines) == 1 and "in use by another sweep (pid" in lines[0], err
        assert (out / "sweep.csv").read_bytes() == reference, f"try {attempt}"
        assert not list(out.glob("points/.*.tmp")), f"try {attempt}: temporary files left"


def test_a_writer_killed_before_its_rename_loses_nothing(tmp_path, reference):
    """The writer dies between writing a batch's temporary file and renaming it: the rerun
    ignores the stray temporary file, recomputes that batch and ends with the identical table."""
    script = textwrap.dedent(f"""
        import os, sys
        real = os.replace
        count = [0]
        def replace(src, dst):
            if str(dst).endswith(".npz"):
                count[0] += 1
                if count[0] == 2:
                    os._exit(9)
            return real(src, dst)
        os.replace = replace
        from beamswarm.cli import main
        sys.exit(main(["sweep", {str(SCALAR)!r}, *{ARGS!r}, "--out", {str(tmp_path)!r}]))
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 9, p.stderr
    assert len(list((tmp_path / "points").glob("*.npz"))) == 1
    assert len(list((tmp_path / "points").glob(".*.tmp"))) == 1     # the killed writer's half
    code, _, err = sweep_cli(tmp_path)
    assert code == 0, err
    assert (tmp_path / "sweep.csv").read_bytes() == reference


def test_another_agents_list_keeps_every_finished_point(tmp_path):
    model = scenario_model("scalar")
    run_sweep(model, out=tmp_path, **KW)
    table = run_sweep(model, out=tmp_path, **{**KW, "n_agents": [5]}).table
    assert list(table["N"]) == [2, 3, 5]
    assert list(open_sweep(tmp_path).table["N"]) == [2, 3, 5]


def test_batches_of_other_settings_are_refused(tmp_path):
    """sweep.json gone and another seed: the seed-4 batches are not relabelled as seed 5."""
    model = scenario_model("scalar")
    run_sweep(model, out=tmp_path, **KW)
    (tmp_path / "sweep.json").unlink()
    with pytest.raises(SweepError, match=r"other settings: seed 4 \(this sweep: 5\)"):
        run_sweep(model, out=tmp_path, **{**KW, "rng": 5})


def test_batches_of_another_sampler_are_refused(tmp_path):
    """A batch drawn with the other normal sampler (here relabelled so) is not mixed into the table."""
    import json

    model = scenario_model("scalar")
    run_sweep(model, out=tmp_path, **KW)
    path = batch_path(tmp_path, 3, 1)
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(str(data["meta"]))
    assert meta["sampler"] == "lanes"
    data["meta"] = np.array(json.dumps({**meta, "sampler": "sfc64"}))
    with open(path, "wb") as f:
        np.savez(f, **data)
    with pytest.raises(SweepError, match=r"other settings: sampler 'sfc64' \(this sweep: 'lanes'\)"):
        run_sweep(model, out=tmp_path, **KW)


@pytest.mark.parametrize("damage", ["truncate", "empty", "keyless"])
def test_a_corrupt_batch_is_recomputed_with_a_warning(tmp_path, damage):
    model = scenario_model("scalar")
    whole = run_sweep(model, out=tmp_path, **KW).table
    path = batch_path(tmp_path, 3, 1)
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[:100])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        np.savez(path, nothing=np.zeros(1))
    with pytest.warns(SweepWarning, match="unreadable"):
        again = run_sweep(model, out=tmp_path, **KW).table
    assert again.equals(whole)


def test_plot_uses_the_stored_model_not_the_current_folder(tmp_path, monkeypatch):
    """plot reads model.json from OUT (checked against sweep.json's fingerprint), so another
    folder's scenario file of the same name cannot change the figure."""
    model = scenario_model("scalar")
    run_sweep(model, out=tmp_path / "s", **KW, scenario_path="scalar.toml", scenario_text=SCALAR.read_text())
    assert (tmp_path / "s" / "scenario.toml").read_text() == SCALAR.read_text()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scalar.toml").write_text("not a scenario")
    res = open_sweep(tmp_path / "s")
    assert res.paths[2].eta.shape == (6, 1)
    # a tampered model.json is refused
    data = json.loads((tmp_path / "s" / "model.json").read_text())
    data["x0"] = [9.0]
    (tmp_path / "s" / "model.json").write_text(json.dumps(data))
    with pytest.raises(SweepError, match="fingerprint"):
        open_sweep(tmp_path / "s")


def test_leftover_temporary_files_are_not_batches(tmp_path):
    model = scenario_model("scalar")
    run_sweep(model, out=tmp_path, **KW)
    stray = tmp_path / "points" / ".N0000002_b0000.npz.abc.tmp"
    stray.write_bytes(batch_path(tmp_path, 2, 0).read_bytes())
    res = open_sweep(tmp_path)
    assert res.paths[2].replicates == 6


def test_validated_before_anything_is_created(tmp_path):
    p = subprocess.run([sys.executable, "-m", "beamswarm", "sweep", str(SCALAR), "--agents", "2", "--replicates", "4",
                        "--seed", "-1", "--out", str(tmp_path / "new")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "--seed" in p.stderr and not (tmp_path / "new").exists(), p.stderr


@pytest.mark.parametrize("case", ["out-is-file", "points-is-file", "empty-manifest", "list-manifest", "readonly"])
def test_bad_folders_are_one_line_errors(tmp_path, case):
    out = tmp_path / "out"
    if case == "out-is-file":
        out.write_text("x")
    else:
        out.mkdir()
        if case == "points-is-file":
            (out / "points").write_text("x")
        elif case == "empty-manifest":
            (out / "sweep.json").write_text("")
        elif case == "list-manifest":
            (out / "sweep.json").write_text("[]")
        else:
            if os.geteuid() == 0:
                pytest.skip("root writes into read-only folders")
            out.chmod(0o500)
    code, _, err = sweep_cli(out)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_lock_is_held_by_one_store(tmp_path):
    with Store(tmp_path):
        with pytest.raises(SweepError, match="in use by another sweep"):
            with Store(tmp_path):
                pass
    with Store(tmp_path):     # released on exit
        pass


def test_no_warning_on_a_clean_resume(tmp_path):
    model = scenario_model("scalar")
    run_sweep(model, out=tmp_path, **KW)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run_sweep(model, out=tmp_path, **KW)


@pytest.mark.parametrize("damage", ["header-only", "no-manifest", "wrong-columns", "table-is-folder",
                                    "figure-is-folder"])
def test_plot_of_a_damaged_folder_is_one_line(tmp_path, damage):
    """plot on what a killed sweep leaves (a header-only table), a table without sweep.json, a
    table with other columns, a folder where the table or a figure goes: one line, exit 2."""
    import shutil

    model = scenario_model("scalar")
    out = tmp_path / "s"
    run_sweep(model, out=out, **KW)
    table = out / "sweep.csv"
    if damage == "header-only":
        table.write_text(table.read_text().splitlines()[0] + "\n")
    elif damage == "no-manifest":
        (out / "sweep.json").unlink()
    elif damage == "wrong-columns":
        table.write_text("a,b\n1,2\n")
    elif damage == "table-is-folder":
        table.unlink()
        table.mkdir()
    else:
        (out / "gap_vs_N.png").mkdir()
    p = subprocess.run([sys.executable, "-m", "beamswarm", "plot", str(out)], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
    shutil.rmtree(out)


def test_an_agents_list_with_an_empty_entry_is_refused(tmp_path):
    p = subprocess.run([sys.executable, "-m", "beamswarm", "sweep", str(SCALAR), "--agents", "2,,5",
                        "--replicates", "4", "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "no empty entry" in p.stderr and not (tmp_path / "o").exists(), p.stderr


# ---------------------------------------------------------------- issue 19: forged batches, modes, folders
@pytest.mark.parametrize("forge,why", [
    ("truncated", "cost has shape (2,), expected (3,)"), ("nan", "cost has non-finite values"),
    ("strings", "cost has dtype <U"), ("seed-float", "seed has dtype float64"),
])
def test_a_forged_batch_is_recomputed_with_a_warning(tmp_path, forge, why):
    """Arrays that np.load reads but that are not a batch's (truncated, NaN, a string dtype: a
    UFuncNoLoopError before) are recomputed, with one warning; the table is the clean run's."""
    model = scenario_model("scalar")
    whole = run_sweep(model, out=tmp_path, **KW).table
    path = batch_path(tmp_path, 3, 1)
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    if forge == "truncated":
        data["cost"] = data["cost"][:2]
    elif forge == "nan":
        data["cost"] = np.where(np.arange(3) == 1, np.nan, data["cost"])
    elif forge == "strings":
        data["cost"] = data["cost"].astype(str)
    else:
        data["seed"] = data["seed"].astype(float)
    np.savez(path, **data)
    with pytest.warns(SweepWarning, match="does not hold a batch's arrays") as record:
        again = run_sweep(model, out=tmp_path, **KW).table
    assert len(record) == 1 and why in str(record[0].message)
    assert again.equals(whole)


def test_a_corrupt_batch_warning_is_one_line_on_the_command_line(tmp_path):
    """The warning named the store's source line before (``warnings.warn(...)`` under it)."""
    out = tmp_path / "s"
    assert sweep_cli(out)[0] == 0
    batch_path(out, 3, 1).write_bytes(b"")
    code, _, err = sweep_cli(out)
    lines = err.strip().splitlines()
    assert code == 0 and len(lines) == 1, err
    assert lines[0].startswith("beamswarm sweep: warning: batch file ") and "computing it again" in lines[0]


def test_store_files_follow_the_umask(tmp_path):
    """mkstemp's private 0600 was kept by every store file; now each gets what open() would give."""
    model = scenario_model("scalar")
    old = os.umask(0o022)
    try:
        run_sweep(model, out=tmp_path / "a", **KW)
        files = [*(tmp_path / "a").iterdir(), batch_path(tmp_path / "a", 2, 0)]
        modes = {p.name: p.stat().st_mode & 0o777 for p in files if p.is_file() and p.name != ".lock"}
        os.umask(0o077)
        run_sweep(model, out=tmp_path / "b", **KW)
        private = (tmp_path / "b" / "sweep.csv").stat().st_mode & 0o777
    finally:
        os.umask(old)
    assert set(modes.values()) == {0o644}, modes
    assert {"sweep.csv", "sweep.json", "model.json"} <= set(modes) and private == 0o600


def test_a_failed_fresh_run_leaves_no_folder(tmp_path):
    """A run that fails before writing its settings removes the folders it made (an empty points/ and
    a .lock were left behind, e.g. by sweep on maneuver.toml); a folder that existed keeps what it had."""
    class Boom(Exception):
        pass

    with pytest.raises(Boom):
        with Store(tmp_path / "new" / "deeper"):
            raise Boom
    assert not (tmp_path / "new").exists()
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "notes.txt").write_text("mine")
    with pytest.raises(Boom):
        with Store(tmp_path / "old"):
            raise Boom
    assert sorted(p.name for p in (tmp_path / "old").iterdir()) == ["notes.txt"]


def test_sweeps_and_studies_keep_to_their_own_folders(tmp_path):
    """A sweep into a study's folder, or a study into a sweep's, mixed the two before."""
    model = scenario_model("scalar")
    run_sweep(model, out=tmp_path / "sweep", **KW)
    with pytest.raises(SweepError, match="holds a sweep .*sweep.json.* a study needs a folder of its own"):
        with Store(tmp_path / "sweep", kind="study"):
            pass
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "study.json").write_text("{}")
    with pytest.raises(SweepError, match="holds a study .*study.json"):
        run_sweep(model, out=tmp_path / "study", **KW)
    (tmp_path / "study" / "study.json").unlink()
    (tmp_path / "study" / "points" / "p000").mkdir(parents=True)
    with pytest.raises(SweepError, match="holds a study .*points/p<i>"):
        run_sweep(model, out=tmp_path / "study", **KW)


def test_a_non_numeric_cell_in_the_table_is_one_line(tmp_path):
    """A non-numeric cell in sweep.csv was a TypeError in plot."""
    model = scenario_model("scalar")
    out = tmp_path / "s"
    run_sweep(model, out=out, **KW)
    lines = (out / "sweep.csv").read_text().splitlines()
    cells = lines[2].split(",")
    cells[5] = "oops"
    lines[2] = ",".join(cells)
    (out / "sweep.csv").write_text("\n".join(lines) + "\n")
    p = subprocess.run([sys.executable, "-m", "beamswarm", "plot", str(out)], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "row 3, column cost_mean: expected a number, got 'oops'" in p.stderr


def test_a_time_varying_model_sweeps_stores_and_resumes(tmp_path):
    """sweep on maneuver.toml was 'LQModel is not JSON serializable' (and left .lock and points/): its
    schedules are stored in model.json, the fingerprint covers them, plot reads them back, and a
    resumed sweep gives the identical table."""
    from beamswarm.model import load_scenario
    from beamswarm.sweeps.core import model_fingerprint
    from beamswarm.sweeps.store import model_from_json

    model = load_scenario(ROOT / "scenarios" / "maneuver.toml").model
    kw = dict(n_agents=[2, 3], replicates=6, steps=6, rng=4, batch_size=3)
    whole = run_sweep(model, out=tmp_path / "a", **kw).table
    stored = model_from_json(json.loads((tmp_path / "a" / "model.json").read_text()))
    assert model_fingerprint(stored) == model_fingerprint(model) != model_fingerprint(model.base)
    assert set(stored.schedules) == {"A", "R"}
    batch_path(tmp_path / "a", 3, 1).unlink()
    assert run_sweep(model, out=tmp_path / "a", **kw).table.equals(whole)
    assert open_sweep(tmp_path / "a").paths[2].replicates == 6


def test_replicates_beyond_memory_are_refused_before_anything_is_created(tmp_path):
    """sweep --replicates 1e9 was accepted, every batch to be held in memory (48 GB per N)."""
    p = subprocess.run([sys.executable, "-m", "beamswarm", "sweep", str(SCALAR), "--agents", "2,3",
                        "--replicates", str(10 ** 10), "--steps", "5", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "--replicates 10000000000: the sweep's finished batches needs about" in p.stderr
    assert not (tmp_path / "o").exists()
