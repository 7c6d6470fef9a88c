"""N-sweeps: Monte Carlo beside exact finite-N theory, written point by point, resumable.

Every unit of work is one *point batch* ``(N, b)``: ``batch_size`` replicates at ``N`` agents
with the engine seed derived from ``(seed, N, b)`` alone (:func:`point_seed`), so its numbers
do not depend on which other points ran, in what order, or where. Each finished batch is
written atomically to ``DIR/points/N<N>_b<b>.npz`` (numpy's own exact binary format); the
table ``DIR/sweep.csv`` is rebuilt from all finished batches after each one. CSV because
it is plain text that pandas, spreadsheets and diff read without extra dependencies; floats
are written with 17 significant digits, so they read back bit for bit. Rerunning the same
command skips the finished batches and ends with exactly the table of an uninterrupted run.
``DIR/sweep.json`` records the settings; a rerun with other settings is refused.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import BeamswarmError
from ..policy import POLICIES, build_policy
from .gap import gap_control_variate
from .stats import z_quantile

COLUMNS = [
    "N", "replicates", "steps", "seed", "policy",
    "cost_mean", "cost_stderr", "cost_exact_discrete", "cost_exact_finite_n", "cost_mean_field",
    "gap_mean", "gap_stderr", "gap_exact", "gap_exact_continuous",
    "gap_naive_mean", "gap_naive_stderr", "gap_method",
    "exploitability",
    "chaos", "chaos_stderr",
    "mean_error_T", "mean_error_T_stderr", "mean_error_T_exact",
]
FLOAT_FORMAT = "%.17g"


class SweepError(BeamswarmError, ValueError):
    """A sweep folder holds other settings, or the sweep was given bad settings."""


def point_seed(seed: int, n_agents: int, batch: int) -> int:
    """Engine seed of batch ``batch`` at ``n_agents`` agents: a function of these three only."""
    words = np.random.SeedSequence([int(seed), int(n_agents), int(batch)]).generate_state(2, dtype=np.uint32)
    return int((int(words[0]) << 31) ^ int(words[1]))


@dataclass(frozen=True)
class SweepSpec:
    """Settings of a sweep (what ``DIR/sweep.json`` records)."""

    scenario: str
    scenario_sha256: str
    agents: tuple
    replicates: int
    batch_size: int
    steps: int
    seed: int
    policy: str

    @property
    def batches(self) -> int:
        return math.ceil(self.replicates / self.batch_size)

    def batch_replicates(self, b: int) -> int:
        return min(self.batch_size, self.replicates - b * self.batch_size)


def _parse_agents(agents) -> tuple:
    if isinstance(agents, str):
        try:
            agents = [int(a) for a in agents.split(",") if a.strip()]
        except ValueError:
            raise SweepError(f"agents: expected a comma-separated list of integers, got {agents!r}") from None
    agents = tuple(int(a) for a in agents)
    if not agents or min(agents) < 2:
        raise SweepError(f"agents: expected agent counts >= 2, got {agents!r}")
    if len(set(agents)) != len(agents):
        raise SweepError(f"agents: duplicate agent counts in {agents!r}")
    return agents


def make_spec(scenario_path, *, agents, replicates, steps, seed, policy, batch_size=None) -> SweepSpec:
    path = Path(scenario_path)
    if not path.is_file():
        raise SweepError(f"scenario file not found: {path}")
    if policy not in POLICIES:
        raise SweepError(f"policy: expected one of {', '.join(POLICIES)}, got {policy!r}")
    replicates = int(replicates)
    if replicates < 2:
        raise SweepError(f"replicates: expected at least 2 (standard errors need two), got {replicates}")
    batch = replicates if batch_size is None else int(batch_size)
    if batch < 2:
        raise SweepError(f"batch_size: expected at least 2, got {batch}")
    if int(steps) < 1:
        raise SweepError(f"steps: expected a positive integer, got {steps}")
    return SweepSpec(scenario=str(path), scenario_sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
                     agents=_parse_agents(agents), replicates=replicates, batch_size=batch, steps=int(steps),
                     seed=int(seed), policy=policy)


def _check_manifest(out: Path, spec: SweepSpec) -> None:
    manifest = out / "sweep.json"
    mine = asdict(spec)
    mine["agents"] = list(spec.agents)
    if manifest.exists():
        theirs = json.loads(manifest.read_text())
        keys = [k for k in mine if k not in ("agents", "scenario") and theirs.get(k) != mine[k]]
        if keys:
            raise SweepError(f"{out} holds a sweep with other settings ({', '.join(f'{k}: {theirs.get(k)!r} != {mine[k]!r}' for k in keys)}); "
                             f"use another --out folder")
        mine["agents"] = sorted(set(theirs.get("agents", [])) | set(spec.agents))
    _atomic_write_text(manifest, json.dumps(mine, indent=2))


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


#: How the gap column is estimated: the pathwise difference minus the control variate of gap.py.
GAP_METHOD = "control-variate"


def _batch_path(out: Path, N: int, b: int) -> Path:
    return out / "points" / f"N{N:07d}_b{b:04d}.npz"


def run_batch(model, policy, spec: SweepSpec, N: int, b: int, *, threads: int = 1) -> dict:
    """Simulate one point batch with synchronous coupling; the per-replicate numbers it keeps."""
    from ..engine import simulate

    R = spec.batch_replicates(b)
    res = simulate(model, policy, n_agents=N, replicates=R, steps=spec.steps, rng=point_seed(spec.seed, N, b),
                   threads=threads, coupling=True, save_every=1)
    if res.mean_paths is None:
        raise SweepError(f"batch_size: {R} replicates x {spec.steps + 1} steps are too many to keep the mean paths; "
                         f"give a smaller --batch-size")
    # the limit mean m the twins saw, per replicate (random under common noise)
    ell = gap_control_variate(model, policy, steps=spec.steps, mean_paths=res.mean_paths,
                              limit_paths=res.limit_paths)
    return {
        "cost": res.cost, "twin_cost": res.twin_cost, "control_variate": ell, "gap_method": np.array(GAP_METHOD),
        "chaos_T": res.chaos_T_replicates, "mean_T": res.mean_T,
        "mean_avg": res.mean_avg, "mean_second": res.mean_second, "save_times": res.save_times,
        "seed": np.array(res.seed),
    }


class _Exact:
    """Exact columns per N, computed once per process."""

    def __init__(self, model, policy_name, steps):
        from ..exact import exact_cost

        self.model, self.policy, self.steps = model, policy_name, steps
        self._exact_cost = exact_cost
        self.inf_discrete = exact_cost(model, policy_name, n_agents=math.inf, steps=steps)
        self.inf_continuous = exact_cost(model, policy_name, n_agents=math.inf).J_population
        self.cache = {}

    def __call__(self, N):
        if N not in self.cache:
            from ..exact import exploitability

            disc = self._exact_cost(self.model, self.policy, n_agents=N, steps=self.steps)
            cont = self._exact_cost(self.model, self.policy, n_agents=N).J_population
            eps = exploitability(self.model, self.policy, n_agents=N) if self.policy.startswith("mfg") else float("nan")
            self.cache[N] = {
                "cost_exact_discrete": disc.J_population, "cost_exact_finite_n": cont,
                "cost_mean_field": self.inf_continuous,
                "gap_exact": disc.J_population - self.inf_discrete.J_population,
                "gap_exact_continuous": cont - self.inf_continuous,
                "exploitability": eps, "mean_error_T_exact": float(disc.mean_error[-1]),
                "eta_T": self.inf_discrete.eta[-1],
            }
        return self.cache[N]


def _stderr(v):
    v = np.asarray(v, dtype=float)
    return float(np.std(v, ddof=1) / np.sqrt(v.size))


def build_table(out: Path, spec: SweepSpec, exact: _Exact):
    """The sweep table from the finished batches: one row per N whose batches are all done."""
    import pandas as pd

    rows = []
    for N in sorted(spec.agents):
        paths = [_batch_path(out, N, b) for b in range(spec.batches)]
        if not all(p.exists() for p in paths):
            continue
        data = [dict(np.load(p)) for p in paths]
        # batches written before the engine reported m had no control variate under common noise
        old = "pathwise" if exact.model.has_common_noise else GAP_METHOD
        methods = {str(d["gap_method"]) if "gap_method" in d else old for d in data}
        cat = {k: np.concatenate([d[k] for d in data]) for k in ("cost", "twin_cost", "control_variate", "chaos_T", "mean_T")}
        ex = exact(N)
        naive = cat["cost"] - cat["twin_cost"]
        gap = naive - cat["control_variate"]
        merr = np.sum((cat["mean_T"] - ex["eta_T"]) ** 2, axis=1)
        rows.append({
            "N": N, "replicates": cat["cost"].size, "steps": spec.steps, "seed": spec.seed, "policy": spec.policy,
            "cost_mean": float(np.mean(cat["cost"])), "cost_stderr": _stderr(cat["cost"]),
            "cost_exact_discrete": ex["cost_exact_discrete"], "cost_exact_finite_n": ex["cost_exact_finite_n"],
            "cost_mean_field": ex["cost_mean_field"],
            "gap_mean": float(np.mean(gap)), "gap_stderr": _stderr(gap),
            "gap_exact": ex["gap_exact"], "gap_exact_continuous": ex["gap_exact_continuous"],
            "gap_naive_mean": float(np.mean(naive)), "gap_naive_stderr": _stderr(naive),
            "gap_method": "+".join(sorted(methods)),
            "exploitability": ex["exploitability"],
            "chaos": float(np.mean(cat["chaos_T"])), "chaos_stderr": _stderr(cat["chaos_T"]),
            "mean_error_T": float(np.mean(merr)), "mean_error_T_stderr": _stderr(merr),
            "mean_error_T_exact": ex["mean_error_T_exact"],
        })
    return pd.DataFrame(rows, columns=COLUMNS)


def write_table(out: Path, table) -> None:
    _atomic_write_text(out / "sweep.csv", table.to_csv(index=False, float_format=FLOAT_FORMAT))


def run_sweep(scenario_path, *, agents, replicates, out, steps=None, seed=0, policy="mfg", batch_size=None,
              threads=1, progress=None, _after_batch=None):
    """Run (or resume) an N-sweep and return its table (a pandas DataFrame, also in ``out/sweep.csv``).

    Parameters
    ----------
    scenario_path : path
    agents : iterable of int or str
        Agent counts, e.g. ``[2, 5, 10]`` or ``"2,5,10"``.
    replicates : int
        Replicates per N.
    out : path
        Output folder (created).
    steps : int, optional
        Euler steps (default: the scenario's ``[run] steps``, else 100).
    seed : int
        Base seed; batch ``b`` of ``N`` runs with :func:`point_seed` ``(seed, N, b)``.
    policy : str
        One of :data:`beamswarm.policy.POLICIES`.
    batch_size : int, optional
        Replicates per unit of work (default: all of them).
    threads : int
        Engine threads (results do not depend on it).
    progress : bool, optional
        Progress bar; default: only when stderr is a terminal.
    """
    from tqdm.auto import tqdm

    from ..model import load_scenario

    sc = load_scenario(scenario_path)
    steps = int(steps or sc.run.get("steps", 100))
    spec = make_spec(scenario_path, agents=agents, replicates=replicates, steps=steps, seed=seed, policy=policy,
                     batch_size=batch_size)
    out = Path(out)
    (out / "points").mkdir(parents=True, exist_ok=True)
    _check_manifest(out, spec)
    model = sc.model
    pol = build_policy(model, policy)
    exact = _Exact(model, policy, steps)
    work = [(N, b) for N in spec.agents for b in range(spec.batches) if not _batch_path(out, N, b).exists()]
    show = sys.stderr.isatty() if progress is None else bool(progress)
    bar = tqdm(total=len(work), disable=not show, desc="sweep", unit="batch")
    table = build_table(out, spec, exact)
    write_table(out, table)
    for N, b in work:
        bar.set_postfix_str(f"N={N} batch {b + 1}/{spec.batches}")
        t0 = time.perf_counter()
        data = run_batch(model, pol, spec, N, b, threads=threads)
        data["wall_time"] = np.array(time.perf_counter() - t0)
        path = _batch_path(out, N, b)
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez(tmp, **data)
        os.replace(tmp, path)
        table = build_table(out, spec, exact)
        write_table(out, table)
        bar.update(1)
        if _after_batch is not None:
            _after_batch(N, b)
    bar.close()
    return table


def load_sweep(out):
    """The table of a sweep folder as a DataFrame."""
    import pandas as pd

    path = Path(out) / "sweep.csv"
    if not path.exists():
        raise SweepError(f"no sweep table in {out} (expected {path})")
    return pd.read_csv(path)


def joint_gap_test(table, *, alpha: float = 0.05):
    """Bonferroni joint test that every gap estimate agrees with the exact gap.

    Each point passes if ``|gap_mean - gap_exact| <= z_{1 - alpha/(2m)} gap_stderr`` with
    ``m`` points; the family-wise false-rejection probability is then at most ``alpha``.
    Returns ``(passed, z_crit, z_scores)``.
    """
    m = len(table)
    z_crit = z_quantile(1.0 - alpha / m)
    z = (table["gap_mean"] - table["gap_exact"]) / table["gap_stderr"]
    return bool(np.all(np.abs(z) <= z_crit)), z_crit, z.to_numpy()
