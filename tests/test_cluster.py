"""Sweeps on a real dask cluster: identical tables for any worker count and completion order, a
worker killed mid-run loses nothing, failures and unreachable schedulers are one-line errors,
resume works across modes, and ``import beamswarm`` never imports dask.

The module's cluster is a real scheduler and two real workers, each its own process
(``python -m distributed.cli.dask_scheduler`` / ``dask_worker``, each worker under a nanny that
restarts it if it dies), over tcp on 127.0.0.1, started by the fixture and stopped after it
(every wait bounded). Workers import this checkout's beamswarm (``PYTHONPATH``), checked once.
"""

import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from beamswarm.sweeps import run_sweep, sweep
from beamswarm.sweeps.core import SweepPlan, UnitDelay
from conftest import ROOT, scenario_model

distributed = pytest.importorskip("distributed")

SCALAR = ROOT / "scenarios" / "scalar.toml"
KW = dict(n_agents=[2, 3, 5], replicates=12, steps=10, rng=3, batch_size=6)
ARGS = ["--agents", "2,3,5", "--replicates", "12", "--steps", "10", "--seed", "3", "--batch-size", "6"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc, timeout=20):
    """Stop a process this module started, and its children (its own session), by its id."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=timeout)
        except ProcessLookupError:
            pass


class Cluster:
    def __init__(self, folder):
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.scheduler_file = folder / "scheduler.json"
        self.logs = folder
        self.procs = []

    def _start(self, name, *args):
        log = open(self.logs / f"{name}.log", "w")
        p = subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=ENV, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def start(self, workers=2):
        from distributed import Client

        self._start("scheduler", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                    "--no-dashboard", "--scheduler-file", str(self.scheduler_file))
        for i in range(workers):
            self._start(f"worker{i}", "distributed.cli.dask_worker", self.address, "--nthreads", "1",
                        "--nworkers", "1", "--no-dashboard", "--name", f"w{i}")
        self.client = Client(self.address, timeout=30)
        self.client.wait_for_workers(workers, timeout=60)
        return self

    def worker_pids(self):
        return self.client.run(os.getpid)

    def stop(self):
        try:
            self.client.close(timeout=10)
        finally:
            for p in reversed(self.procs):
                _stop(p)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        yield c.start()
    finally:
        c.stop()
    assert all(p.poll() is not None for p in c.procs), "a cluster process outlived the fixture"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The serial sweep's sweep.csv bytes (this process, no executor)."""
    out = tmp_path_factory.mktemp("serial")
    run_sweep(scenario_model("scalar"), out=out, **KW)
    return (out / "sweep.csv").read_bytes()


def cli(*args, timeout=180):
    p = subprocess.run([sys.executable, "-W", "ignore::RuntimeWarning", "-m", "beamswarm", *args], cwd=ROOT,
                       env=ENV, capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def _shuffling_delay(plan, seconds=0.6):
    """A delay whose first unit waits 0.3 s longer than the second: with two workers the second
    unit submitted finishes first."""
    units = plan.units()
    for seed in range(200):
        u = [np.random.default_rng([seed, N, b]).random() for N, b in units[:2]]
        if u[0] - u[1] > 0.5:
            return UnitDelay(seconds, seed)
    raise AssertionError("no seed found")


def test_workers_import_this_checkout(cluster):
    files = cluster.client.run(lambda: __import__("beamswarm").__file__)
    assert len(files) == 2 and all(f == str(ROOT / "beamswarm" / "__init__.py") for f in files.values()), files


def test_two_workers_identical_to_serial_in_any_completion_order(cluster, reference, tmp_path):
    """2 workers over tcp, units delayed so they finish out of order: sweep.csv byte-identical to
    the serial one; the in-memory sweep on the client and on Client.get_executor() agree too."""
    model = scenario_model("scalar")
    plan = SweepPlan.make(agents=KW["n_agents"], replicates=12, steps=10, rng=3, policy="mfg", batch_size=6)
    order = []
    run_sweep(model, out=tmp_path / "c", client=cluster.client, _delay=_shuffling_delay(plan),
              _after_batch=lambda N, b: order.append((N, b)), **KW)
    assert sorted(order) == plan.units() and order != plan.units(), order
    assert (tmp_path / "c" / "sweep.csv").read_bytes() == reference
    serial = sweep(model, **KW).table
    assert sweep(model, client=cluster.client, **KW).table.equals(serial)
    assert sweep(model, executor=cluster.client.get_executor(), **KW).table.equals(serial)


def test_cli_one_local_worker_and_the_running_scheduler(cluster, reference, tmp_path):
    """``--workers 1`` (a LocalCluster) and ``--scheduler`` / ``--scheduler-file`` (this module's
    cluster): the same bytes as the serial table."""
    for name, flags in (("one", ["--workers", "1"]), ("addr", ["--scheduler", cluster.address]),
                        ("file", ["--scheduler-file", str(cluster.scheduler_file)])):
        code, _, err = cli("sweep", str(SCALAR), *ARGS, "--out", str(tmp_path / name), *flags)
        assert code == 0, err
        assert (tmp_path / name / "sweep.csv").read_bytes() == reference, name


def test_a_worker_killed_mid_run_loses_nothing(cluster, reference, tmp_path):
    """SIGKILL the worker process that is running a unit as soon as the first result arrives: its
    units run again (on the other worker or the nanny's replacement) and the table is unchanged."""
    model = scenario_model("scalar")
    killed = []

    def kill_one(N, b):
        if killed:
            return
        busy = [w for w, tasks in cluster.client.processing().items() if tasks]
        pids = cluster.worker_pids()
        victim = busy[0] if busy else next(iter(pids))
        os.kill(pids[victim], signal.SIGKILL)
        killed.append(victim)

    run_sweep(model, out=tmp_path / "k", client=cluster.client, _delay=UnitDelay(1.0, 7), _after_batch=kill_one, **KW)
    assert killed
    assert (tmp_path / "k" / "sweep.csv").read_bytes() == reference
    cluster.client.wait_for_workers(2, timeout=60)     # the nanny brought a replacement


def test_a_model_that_blows_up_is_one_line_after_its_retries(cluster, tmp_path):
    """An open loop so unstable that the explicit step is (A = 1000, 300 steps: |1 + dt (A - B K)|
    ~ 2.3): each unit fails the same way on every attempt; the run ends after 1 + --retries
    attempts, exit 2, one line. (A non-stiff model: its exact theory takes a second.)"""
    bad = tmp_path / "blowup.toml"
    bad.write_text(SCALAR.read_text().replace("A = 0.5\n", "A = 1000.0\n").replace('name = "scalar"', 'name = "blowup"'))
    t0 = time.monotonic()
    code, _, err = cli("sweep", str(bad), "--agents", "2,3", "--replicates", "4", "--steps", "300", "--out",
                       str(tmp_path / "o"), "--scheduler", cluster.address, "--retries", "1")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "failed after 2 attempts: SimulationError: " in lines[0] and "unstable at this step" in lines[0], err
    assert time.monotonic() - t0 < 120


def test_unreachable_scheduler_is_one_line(tmp_path):
    t0 = time.monotonic()
    code, _, err = cli("sweep", str(SCALAR), *ARGS, "--out", str(tmp_path / "o"), "--scheduler",
                       f"tcp://127.0.0.1:{_free_port()}", "--connect-timeout", "2")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "cannot reach the dask scheduler" in lines[0], err
    assert time.monotonic() - t0 < 60
    code, _, err = cli("sweep", str(SCALAR), *ARGS, "--out", str(tmp_path / "o"), "--scheduler-file",
                       str(tmp_path / "none.json"))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "no such file" in err, err


def test_resume_across_modes(reference, tmp_path):
    """A serial sweep stopped after its first point (N = 2, both batches), resumed by the CLI with
    ``--workers 2``: the identical table."""
    class Stop(Exception):
        pass

    def stop(N, b):
        if (N, b) == (2, 1):
            raise Stop

    with pytest.raises(Stop):
        run_sweep(scenario_model("scalar"), out=tmp_path, _after_batch=stop, **KW)
    assert list(np.loadtxt(tmp_path / "sweep.csv", delimiter=",", skiprows=1, usecols=0, ndmin=1)) == [2]
    code, _, err = cli("sweep", str(SCALAR), *ARGS, "--out", str(tmp_path), "--workers", "2")
    assert code == 0, err
    assert (tmp_path / "sweep.csv").read_bytes() == reference


def test_a_process_pool_gives_the_same_table():
    from concurrent.futures import ProcessPoolExecutor

    model = scenario_model("scalar")
    with ProcessPoolExecutor(2) as pool:
        assert sweep(model, executor=pool, **KW).table.equals(sweep(model, **KW).table)


def test_import_beamswarm_does_not_import_dask():
    code = ("import sys, beamswarm, beamswarm.sweeps, beamswarm.cli, beamswarm.sweeps.store;"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed'));"
            "assert not bad, bad")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


@pytest.mark.slow
def test_bench_script_smoke(tmp_path):
    """analysis/bench_cluster.py on a tiny size (1 worker): it runs and its two tables agree (slow: a
    local cluster of its own; the cluster's tables are the fixture tests' above)."""
    p = subprocess.run([sys.executable, str(ROOT / "analysis" / "bench_cluster.py"), str(ROOT / "scenarios" / "paper.toml"),
                        "--agents", "2,3", "--replicates", "4", "--batch-size", "2", "--steps", "5", "--workers", "1",
                        "--large-agents", "20"], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    assert "tables identical: True" in p.stdout and "half-width" in p.stdout, p.stdout
