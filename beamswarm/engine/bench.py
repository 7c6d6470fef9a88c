"""Benchmark of the Monte Carlo engine against the obvious alternatives.

For each population size ``N`` and each model (the paper scenario, and its shared line-of-sight
variant, which needs half the normals), in one process:

(a) the engine (:func:`beamswarm.engine.simulate`, one replicate, ``threads`` threads);
(b) a straightforward vectorized numpy Euler-Maruyama of the same model and policy, written as a
    user would write it: ``x`` an ``(N, n)`` array, ``x @ A.T``, ``rng.standard_normal`` every
    step, the same costs and save-time statistics at the same share of the steps (the engine's
    default save grid, :func:`beamswarm.defaults.default_save_every`; timed on fewer steps: its
    rate per step is constant);
(c) an RNG-only loop drawing the engine's number of normals per step with each of the engine's
    samplers (:data:`beamswarm.engine._normal.SAMPLERS`: the default ``"lanes"`` and the
    original ``"sfc64"``, states and :func:`beamswarm.engine._normal.fill_standard_normal` into
    buffers) on as many threads as the engine, and the default on one thread for reference. The
    numpy baseline (b) keeps numpy's ``Generator``, as a user would.

Beside the rows: the start-up a person waits for (wall time of fresh processes, best of
:data:`REPEAT`: ``python -c "import beamswarm"``, ``beamswarm --help``, ``beamswarm solve`` of
the paper scenario, and the extra cost of a process's first ``simulate`` call over its second),
and the small-population rates (``N = 2, 10, 100``, many replicates, agent-steps per second)
beside the large-N rate of the first row.

On interaction graphs (rows with ``network`` not ``complete``: a ring of degree 10 and an
Erdos-Renyi graph of mean degree 20 at ``N = 10^5`` by default) the engine runs its graph path
(``O(N x degree)`` per step) and the numpy baseline takes the neighbour means as one
``scipy.sparse`` product ``W @ x`` per step; the graph is drawn before the clock starts.

Rates are agent-steps per second and normals per second. Memory: the peak of numpy allocations
during the run (``tracemalloc``: the engine's states and buffers are numpy arrays), and the
process's peak resident set (``ru_maxrss``, an upper bound that includes numba and LLVM).
Numba's first-call time (compilation, or loading the on-disk cache) is measured on a tiny run
before anything else and reported separately.
"""

from __future__ import annotations

import math
import os
import resource
import subprocess
import sys
import time
import tracemalloc
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..defaults import BENCH_AGENTS, BENCH_STEPS, SAMPLER, default_save_every
from ..network import NetworkSpec
from ..policy import build_policy
from . import _kernels, _normal
from ._normal import fill_standard_normal, lanes_state, sfc64_state
from ._rng import CHUNK
from .simulation import resolve_threads, simulate

DEFAULT_AGENTS = BENCH_AGENTS
#: Interaction graphs benchmarked beside the complete graph, and at which N.
DEFAULT_NETWORKS = {"ring(10)": NetworkSpec(kind="ring", degree=10),
                    "erdos-renyi(20)": NetworkSpec(kind="erdos-renyi", mean_degree=20.0, seed=1, isolated="self")}
DEFAULT_NETWORK_AGENTS = (100_000,)
DEFAULT_STEPS = BENCH_STEPS
#: Steps of the (slow) numpy baseline; its per-step cost does not depend on the step.
NUMPY_STEPS = 20
#: Timed runs of every measurement (the fastest counts: the least disturbed by the machine).
REPEAT = 3
#: Small populations timed with many replicates, and the agent-steps of each measurement.
SMALL_AGENTS = (2, 10, 100)
SMALL_AGENT_STEPS = 2 * 10 ** 7


def paper_models():
    """The paper scenario and its shared-LoS variant: from ``scenarios/*.toml`` when present."""
    root = Path(__file__).resolve().parents[2] / "scenarios"
    try:
        from ..model.scenario import load_scenario

        return {"paper": load_scenario(root / "paper.toml").model,
                "shared_los": load_scenario(root / "shared_los.toml").model}
    except Exception:  # noqa: BLE001 - fall back to the numbers of the paper
        from ..model import LQModel

        base = dict(A=np.diag([1.5, 1.0]), B=[[1.0], [0.0]], Gamma=np.eye(2), D=math.sqrt(0.5) * np.eye(2),
                    D0=np.zeros((2, 0)), Q=np.diag([90.0, 30.0]), Qbar=np.diag([10.0, 5.0]), Q_T=np.eye(2),
                    Qbar_T=np.diag([4.5, 2.5]), R=[[130.0]], S=np.eye(2), S_T=np.eye(2), x0=[40.0, 20.0],
                    Sigma0=np.zeros((2, 2)), T=1.0, C=[[1.0, -1.0]], divergence=10.0, name="paper")
        shared = dict(base, D=[[math.sqrt(0.5)], [0.0]], D0=[[0.0], [math.sqrt(0.5)]], shared=(False, True),
                      name="shared_los")
        return {"paper": LQModel(**base), "shared_los": LQModel(**shared)}


def numpy_euler(model, policy, *, n_agents, steps, rng, save_every, weights=None):
    """The same Monte Carlo as the engine, written with plain vectorized numpy (one replicate);
    ``weights`` (scipy.sparse ``W``) for the neighbour means on a graph, else the leave-one-out mean.

    Returns the per-agent average cost and the power factor at ``T``.
    """
    def others_mean(x):
        return (x.sum(axis=0) - x) / (N - 1) if weights is None else weights @ x

    N, dt = n_agents, model.T / steps
    Kg, Lg, kg = policy.sample(np.arange(steps) * dt)
    A, B, G, D, D0, C = model.A, model.B, model.Gamma, model.D, model.D0, model.C
    Q, R, Qb, S = model.Q, model.R, model.Qbar, model.S
    lam, V = np.linalg.eigh(model.Sigma0)
    root = V * np.sqrt(np.clip(lam, 0.0, None))
    x = model.x0 + rng.standard_normal((N, model.n)) @ root.T
    cost = np.zeros(N)
    power = []
    for i in range(steps):
        xbar = others_mean(x)
        u = -x @ Kg[i].T - xbar @ Lg[i].T - kg[i]
        dev = x - xbar @ S.T
        cost += 0.5 * dt * (np.sum((x @ Q) * x, axis=1) + np.sum((u @ R) * u, axis=1)
                            + np.sum((dev @ Qb) * dev, axis=1))
        if i % save_every == 0:
            theta = x @ C.T
            power.append(np.mean(np.exp(-2.0 * np.sum(theta ** 2, axis=1) / model.divergence ** 2)))
        dW = rng.standard_normal((N, model.q)) * math.sqrt(dt)
        dW0 = rng.standard_normal(model.q0) * math.sqrt(dt)
        x = x + (x @ A.T + u @ B.T + xbar @ G.T) * dt + dW @ D.T + dW0 @ D0.T
    xbar = others_mean(x)
    dev = x - xbar @ model.S_T.T
    cost += 0.5 * (np.sum((x @ model.Q_T) * x, axis=1) + np.sum((dev @ model.Qbar_T) * dev, axis=1))
    theta = x @ C.T
    power.append(np.mean(np.exp(-2.0 * np.sum(theta ** 2, axis=1) / model.divergence ** 2)))
    return float(np.mean(cost)), float(power[-1])


def rng_only(normals_per_step, steps, seed, threads=1, sampler=SAMPLER):
    """Seconds to draw ``steps`` times ``normals_per_step`` normals with one of the engine's samplers.

    ``threads`` threads draw in parallel, each from its own stream into its own buffer, each
    ``normals_per_step / threads`` normals per step (no barrier between steps: an upper bound of
    the rate an engine on as many threads could draw at).
    """
    share = [normals_per_step * (w + 1) // threads - normals_per_step * w // threads for w in range(threads)]
    make = lanes_state if sampler == "lanes" else sfc64_state
    states = [make(np.random.SeedSequence(seed, spawn_key=(w,))) for w in range(threads)]
    bufs = [np.empty(max(1, min(count, 2 ** 17))) for count in share]
    fill_standard_normal(states[0], bufs[0][:1])  # compiled (or loaded) before the clock starts

    def draw(w):
        buf, state = bufs[w], states[w]
        full, rest = divmod(share[w], buf.size)
        for _ in range(steps):
            for _ in range(full):
                fill_standard_normal(state, buf)
            if rest:
                fill_standard_normal(state, buf[:rest])

    t = time.perf_counter()
    if threads == 1:
        draw(0)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(draw, range(threads)))
    return time.perf_counter() - t


def startup_times(repeat=REPEAT) -> dict:
    """Wall seconds of fresh processes a person waits for (best of ``repeat``): the import, the
    CLI's help and the paper scenario's solve (from the repository's ``scenarios/``, if present)."""
    root = Path(__file__).resolve().parents[2]
    commands = {"import beamswarm": [sys.executable, "-c", "import beamswarm"],
                "beamswarm --help": [sys.executable, "-m", "beamswarm", "--help"]}
    scenario = root / "scenarios" / "paper.toml"
    if scenario.is_file():
        commands["beamswarm solve scenarios/paper.toml"] = [sys.executable, "-m", "beamswarm", "solve", str(scenario)]
    out = {}
    for name, command in commands.items():
        best = math.inf
        for _ in range(repeat):
            t = time.perf_counter()
            subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, cwd=root)
            best = min(best, time.perf_counter() - t)
        out[name] = best
    return out


_FIRST_CALL = """
import sys, time
import numpy as np
from beamswarm.engine import simulate
from beamswarm.engine.bench import paper_models
from beamswarm.policy import build_policy
model = paper_models()["paper"]
policy = build_policy(model, "mfg")
N, threads = int(sys.argv[1]), int(sys.argv[2])
times = []
for _ in range(2):
    t = time.perf_counter()
    simulate(model, policy, n_agents=N, replicates=1, steps=20, rng=0, threads=threads)
    times.append(time.perf_counter() - t)
print(times[0] - times[1])
"""


def first_call_overhead(n_agents, threads, repeat=REPEAT) -> float:
    """Seconds a fresh process's first ``simulate`` call (paper model, ``n_agents``, 20 steps)
    takes beyond its second (loading the compiled kernels), best of ``repeat`` processes; the
    kernels must be compiled (cached) already."""
    best = math.inf
    for _ in range(repeat):
        done = subprocess.run([sys.executable, "-c", _FIRST_CALL, str(n_agents), str(threads)], capture_output=True,
                              text=True, check=True)
        best = min(best, float(done.stdout.split()[-1]))
    return best


@dataclass(frozen=True)
class BenchResult:
    """Rows of the benchmark (one per model and N) and how it was run."""

    rows: list
    threads: int
    steps: int
    numpy_steps: int
    compile_s: float
    compile_source: str
    peak_rss_mb: float
    cpu_count: int
    notes: list = field(default_factory=list)
    #: fresh-process wall seconds (:func:`startup_times`) and first-call overheads by N
    startup: dict = field(default_factory=dict)
    first_call: dict = field(default_factory=dict)
    #: small-population rows: N, replicates, agent-steps/s, cost per agent-step over the large-N one
    small: list = field(default_factory=list)

    def to_pandas(self):
        """Long format (:mod:`beamswarm.tables`): key columns ``model``, ``network``, ``N``, then
        ``quantity, component, time, replicate, value``. One row per measured number: every
        numeric field of a benchmark row (``engine_agent_steps_per_s``, ...), the small-population
        rows (component ``"many replicates"``), the first-call overheads (``first_call_s``) and the
        start-up times (``startup_s``, component the command, ``N`` missing). How it ran
        (threads, steps, compile time, CPUs, peak RSS, sampler) is in ``attrs``."""
        import pandas as pd

        from ..tables import keyed_long

        keys = ["model", "network", "N"]
        frames = []
        for rows, component, drop in ((self.rows, "", ("steps", "threads")),
                                      (self.small, "many replicates", ("steps", "threads", "large_n"))):
            if rows:
                wide = pd.DataFrame(rows).rename(columns={"n_agents": "N"})
                wide["network"] = wide.get("network", "complete")
                quantities = [c for c in wide.columns if c not in (*keys, *drop, "sampler")]
                frames.append(keyed_long(wide, keys, quantities, components=[component] * len(wide)))
        for quantity, seconds, key, component in (
                ("first_call_s", self.first_call, lambda N: ("paper", "complete", N), lambda N: ""),
                ("startup_s", self.startup, lambda c: ("", "", pd.NA), lambda c: c)):
            if seconds:
                wide = pd.DataFrame([(*key(k), v) for k, v in seconds.items()], columns=[*keys, quantity])
                frames.append(keyed_long(wide, keys, [quantity], components=[component(k) for k in seconds]))
        df = pd.concat(frames, ignore_index=True) if frames else keyed_long(pd.DataFrame(columns=keys), keys, [])
        df["N"] = df["N"].astype("Int64")
        df.attrs.update(kind="bench", threads=self.threads, steps=self.steps, numpy_steps=self.numpy_steps,
                        compile_s=self.compile_s, compile_source=self.compile_source, peak_rss_mb=self.peak_rss_mb,
                        cpu_count=self.cpu_count, sampler=self.rows[0].get("sampler") if self.rows else None)
        return df

    def to_dict(self) -> dict:
        return {"threads": self.threads, "steps": self.steps, "numpy_steps": self.numpy_steps,
                "compile_s": self.compile_s, "compile_source": self.compile_source,
                "peak_rss_mb": self.peak_rss_mb, "cpu_count": self.cpu_count, "rows": self.rows,
                "notes": self.notes, "startup_s": self.startup, "first_call_s": self.first_call,
                "small": self.small}

    def summary(self) -> str:
        lines = [
            f"engine benchmark: {self.steps} steps (numpy baseline {self.numpy_steps}), {self.threads} thread(s), "
            f"{self.cpu_count} CPUs",
            f"numba first call {self.compile_s:.2f} s slower than the second ({self.compile_source}); peak RSS "
            f"{self.peak_rss_mb:.0f} MB (ru_maxrss)",
            f"{'model':<11} {'network':<15} {'N':>9} {'engine':>10} {'numpy':>10} {'rng-only':>10} {'rng-only':>10} "
            f"{'eng/np':>7} {'eng/rng':>8} {'eng/eng':>8} {'peak MB':>8}",
            f"{'':<11} {'':<15} {'':>9} {'steps/s':>10} {'steps/s':>10} {'lanes':>10} {'sfc64':>10} {'':>7} "
            f"{'normals':>8} {'sfc64':>8} {'(traced)':>8}",
        ]
        for r in self.rows:
            vs = r.get("engine_over_engine_sfc64")
            lines.append(
                f"{r['model']:<11} {r['network']:<15} {r['n_agents']:>9d} {r['engine_agent_steps_per_s']:>10.3g} "
                f"{r['numpy_agent_steps_per_s']:>10.3g} {r['rng_normals_per_s']:>10.3g} "
                f"{r['rng_sfc64_normals_per_s']:>10.3g} {r['engine_over_numpy']:>7.1f} {r['engine_over_rng']:>8.2f} "
                f"{'' if vs is None else f'{vs:.2f}':>8} {r['engine_peak_mb']:>8.1f}"
            )
        if self.small:
            lines.append("small populations (paper model, many replicates, same threads): "
                         + "; ".join(f"N={s['n_agents']}: {s['agent_steps_per_s']:.3g} agent-steps/s, "
                                     f"{s['cost_over_large']:.1f}x the cost per agent-step at N={s['large_n']}"
                                     for s in self.small))
        if self.first_call:
            lines.append("first simulate call of a fresh process, beyond its second: "
                         + ", ".join(f"N={n}: {s:.3f} s" for n, s in self.first_call.items()))
        if self.startup:
            lines.append("fresh-process wall time: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.startup.items()))
        lines.extend(self.notes)
        return "\n".join(lines)


def _compile_source():
    kernels = (_kernels.run_block, _kernels.run_chunked, _kernels.init_chunked, _normal.fill_normals)
    hits = sum(sum(k.stats.cache_hits.values()) for k in kernels)
    misses = sum(sum(k.stats.cache_misses.values()) for k in kernels)
    if misses:
        return "compiled"
    return "loaded from numba's cache" if hits else "already in memory"


def run_bench(*, agents=DEFAULT_AGENTS, steps=DEFAULT_STEPS, threads=None, numpy_steps=NUMPY_STEPS,
              models=None, seed=0, progress=None, repeat=REPEAT, networks=None,
              network_agents=DEFAULT_NETWORK_AGENTS, small_agents=SMALL_AGENTS, startup=True) -> BenchResult:
    """Time the engine, the numpy baseline and the RNG-only loop (see the module docstring).

    Parameters
    ----------
    agents : sequence of int
        Population sizes.
    steps : int
        Euler steps of the engine and of the RNG-only loop.
    threads : int, optional
        Engine threads (default: the number of CPUs).
    numpy_steps : int
        Steps of the numpy baseline (rates are per step, so fewer steps suffice).
    models : dict of name -> LQModel, optional
        Default: :func:`paper_models`.
    seed : int
        Seed of every run.
    progress : callable, optional
        Called with a line of text after each measurement.
    repeat : int
        Every measurement (engine, numpy, RNG-only) is timed ``repeat`` times; the fastest counts.
    networks : dict of label -> NetworkSpec, optional
        Interaction graphs timed beside the complete graph (default :data:`DEFAULT_NETWORKS`;
        ``{}`` for none), each at the sizes ``network_agents``.
    network_agents : sequence of int
        Population sizes of the graph rows.
    small_agents : sequence of int
        Small populations timed with many replicates (paper model; ``()`` for none).
    startup : bool
        Also time fresh processes (:func:`startup_times`, :func:`first_call_overhead`).
    """
    threads = resolve_threads(threads)
    models = paper_models() if models is None else models
    networks = DEFAULT_NETWORKS if networks is None else networks
    say = progress or (lambda text: None)
    # numba: the same tiny runs twice; the first call compiles (or loads the cache)
    def tiny():
        t = time.perf_counter()
        for model in models.values():
            simulate(model, "mfg", n_agents=3, replicates=2, steps=2, rng=seed, threads=1)
            simulate(model, "mfg", n_agents=3, replicates=1, steps=2, rng=seed, threads=1, coupling=True)
            # the chunk-parallel driver (and numba's thread pool)
            simulate(model, "mfg", n_agents=CHUNK + 2, replicates=1, steps=2, rng=seed, threads=threads)
            if networks:   # the graph path's two drivers
                simulate(model, "mfg", n_agents=6, replicates=2, steps=2, rng=seed, threads=1, network=ring)
                simulate(model, "mfg", n_agents=CHUNK + 2, replicates=1, steps=2, rng=seed, threads=threads,
                         network=ring)
        return time.perf_counter() - t

    ring = NetworkSpec(kind="ring", degree=2)

    first = tiny()
    compile_s = first - tiny()
    source = _compile_source()
    say(f"numba first call: {compile_s:.2f} s more than the second ({source})")
    first_call, startup_s = {}, {}
    if startup:
        for N in (1000, CHUNK + 2):
            first_call[N] = first_call_overhead(N, threads, repeat)
        startup_s = startup_times(repeat)
        say("first simulate call of a fresh process: " + ", ".join(f"N={n} +{s:.3f} s" for n, s in first_call.items())
            + "; " + ", ".join(f"{k} {v:.2f} s" for k, v in startup_s.items()))
    rows = []
    cases = [("complete", None, N) for N in agents] + [(label, spec, N) for label, spec in networks.items()
                                                         for N in network_agents]
    for name, model in models.items():
        policy = build_policy(model, "mfg")
        for label, spec, N in cases:
            net = None if spec is None else spec.build(N)   # drawn before the clock starts
            W = None if net is None else net.weights
            save_every = default_save_every(steps)
            res = min((simulate(model, policy, n_agents=N, replicates=1, steps=steps, rng=seed, threads=threads,
                                save_every=save_every, network=net) for _ in range(repeat)),
                      key=lambda r: r.wall_time)
            eng_rate = res.agent_steps_per_s
            eng_sfc64 = None
            if net is None:   # the engine with the original sampler, for the sampler's share
                eng_sfc64 = min(simulate(model, policy, n_agents=N, replicates=1, steps=steps, rng=seed,
                                         threads=threads, save_every=save_every, sampler="sfc64").wall_time
                                for _ in range(repeat))
                eng_sfc64 = N * steps / eng_sfc64
            eng_normals = res.normals / res.wall_time
            tracemalloc.start()
            simulate(model, policy, n_agents=N, replicates=1, steps=min(steps, 10), rng=seed, threads=threads,
                     save_every=save_every, network=net)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            np_s = math.inf
            for _ in range(repeat):
                t = time.perf_counter()
                np_cost, _ = numpy_euler(model, policy, n_agents=N, steps=numpy_steps,
                                         rng=np.random.default_rng(seed), save_every=save_every, weights=W)
                np_s = min(np_s, time.perf_counter() - t)
            np_rate = N * numpy_steps / np_s
            per_step = (res.normals - N * _init_normals(model)) // steps
            rng_s = min(rng_only(per_step, steps, seed, threads) for _ in range(repeat))
            rng_rate = per_step * steps / rng_s
            rng_sfc64 = per_step * steps / min(rng_only(per_step, steps, seed, threads, "sfc64") for _ in range(repeat))
            rng_1 = per_step * steps / (rng_s if threads == 1 else min(rng_only(per_step, steps, seed, 1)
                                                                        for _ in range(repeat)))
            row = {
                "model": name, "network": label, "mean_degree": N - 1.0 if net is None else net.mean_degree,
                "n_agents": N, "steps": steps, "threads": threads,
                "normals_per_agent_step": per_step / N,
                "engine_s": res.wall_time, "engine_agent_steps_per_s": eng_rate,
                "engine_normals_per_s": eng_normals, "engine_peak_mb": peak / 2 ** 20,
                "numpy_agent_steps_per_s": np_rate, "rng_s": rng_s, "rng_normals_per_s": rng_rate,
                "rng_1thread_normals_per_s": rng_1, "rng_sfc64_normals_per_s": rng_sfc64,
                "sampler": res.sampler, "engine_sfc64_agent_steps_per_s": eng_sfc64,
                "engine_over_engine_sfc64": None if eng_sfc64 is None else eng_rate / eng_sfc64,
                "engine_over_numpy": eng_rate / np_rate, "engine_over_rng": eng_normals / rng_rate,
                "engine_cost": res.cost_mean, "numpy_cost": np_cost,
            }
            rows.append(row)
            say(f"{name} {label} N={N}: engine {eng_rate:.3g} agent-steps/s ({eng_normals:.3g} normals/s), numpy "
                f"{np_rate:.3g}, rng-only {rng_rate:.3g} normals/s")
    small = []
    if small_agents and rows:
        name = "paper" if "paper" in models else next(iter(models))
        model, policy = models[name], build_policy(models[name], "mfg")
        large = next(r for r in rows if r["model"] == name and r["network"] == "complete")
        for N in small_agents:
            R = max(1, min(10 ** 5, SMALL_AGENT_STEPS // (N * steps)))
            wall = min(simulate(model, policy, n_agents=N, replicates=R, steps=steps, rng=seed, threads=threads).wall_time
                       for _ in range(repeat))
            rate = N * R * steps / wall
            small.append({"model": name, "n_agents": N, "replicates": R, "steps": steps, "threads": threads,
                          "agent_steps_per_s": rate, "ns_per_agent_step": 1e9 / rate, "large_n": large["n_agents"],
                          "cost_over_large": large["engine_agent_steps_per_s"] / rate})
            say(f"{name} N={N} x {R} replicates: {rate:.3g} agent-steps/s "
                f"({large['engine_agent_steps_per_s'] / rate:.1f}x the cost per agent-step at N={large['n_agents']})")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    notes = [f"engine/numpy: ratio of agent-steps/s; engine/rng: ratio of normals/s, rng-only on the engine's "
             f"{threads} thread(s) (the engine's samplers: lanes, its default, 16 vectorised SFC64 lanes + ziggurat; "
             "sfc64, the original scalar one; the numpy baseline draws with numpy's Generator); eng/eng sfc64: the "
             "engine's rate over its rate with the sfc64 sampler.",
             "peak MB (traced): tracemalloc peak of numpy allocations during an engine run.",
             "network: complete is the O(N) leave-one-out path; other rows the graph path, O(N x degree) per step "
             "(the numpy baseline: one scipy.sparse W @ x per step)."]
    return BenchResult(rows=rows, threads=threads, steps=steps, numpy_steps=numpy_steps, compile_s=compile_s,
                       compile_source=source, peak_rss_mb=rss, cpu_count=os.cpu_count() or 1, notes=notes,
                       startup=startup_s, first_call=first_call, small=small)


def _init_normals(model) -> int:
    """Normals per agent for the initial state (the rank of Sigma0 on the own block)."""
    own = ~np.array(model.shared, dtype=bool)
    lam = np.linalg.eigvalsh(model.Sigma0[np.ix_(own, own)]) if own.any() else np.zeros(0)
    return int(np.sum(lam > 1e-14 * max(1.0, float(lam.max(initial=0.0)))))
