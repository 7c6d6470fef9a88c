"""N-sweeps in memory: coupled Monte Carlo beside exact finite-N theory, one row per N.

A sweep is a set of *units of work* ``(N, b)``: batch ``b`` of ``batch_size`` replicates at
``N`` agents, run with synchronous coupling and the engine seed :func:`point_seed` ``(seed, N,
b)``. A unit's numbers are a pure function of (model, policy, N, b, seed, steps), so they do not
depend on which other units ran, in what order, or where; a point's row is built from its
batches in batch order. :func:`beamswarm.sweeps.sweep` runs the units (here, on an executor or
on a dask cluster: :mod:`beamswarm.sweeps.execute`) and returns a :class:`SweepResult`;
:mod:`beamswarm.sweeps.store` wraps the same units with a folder that keeps each finished batch
(resume, plots).

Batch size
----------
Unless ``batch_size`` is given, it is a function of the command alone
(:func:`default_batch_size`): all replicates in one batch when their per-replicate save-grid
paths fit the memory budget :data:`PATH_BUDGET` (``R (K + 1) (2 n + 3)`` values at most
:data:`beamswarm.budget.PATH_VALUES`, the engine's own rule for keeping the paths that the gap's control variate needs), else the fewest
equal batches that fit. Seeds derive from the batch index, so the batch size is part of the
sweep's settings (recorded in ``sweep.json``); the same command gives the same batches, the
same seeds and the same table on any machine.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field, fields

import numpy as np

from ..budget import PATH_VALUES
from ..defaults import SAMPLER, SAMPLERS
from ..errors import BeamswarmError
from ..policy import NASH_POLICIES, POLICIES, resolve_policy
from ..stats import fit_power_law, stderr, z_quantile
from ..tables import LongTable
from .gap import gap_control_variate

#: The columns of a sweep's table, in order (one row per N).
COLUMNS = [
    "N", "replicates", "steps", "seed", "policy",
    "cost_mean", "cost_stderr", "cost_exact_discrete", "cost_exact_finite_n", "cost_mean_field",
    "gap_mean", "gap_stderr", "gap_exact", "gap_exact_continuous",
    "gap_naive_mean", "gap_naive_stderr", "gap_method",
    "exploitability",
    "chaos", "chaos_stderr",
    "mean_error_T", "mean_error_T_stderr", "mean_error_T_exact",
    # the N-player game beside its limit, whatever the policy (beamswarm.nash.scan.NASH_COLUMNS;
    # "exploitability" above is the sweep policy's, "mean_field_exploitability" the mean field policy's)
    "cost_nash_exact", "cost_nash_open_loop_exact", "cost_social_exact", "cost_mean_field_policy",
    "mean_field_exploitability", "cost_mfg", "cost_mfc", "nash_gap", "nash_open_loop_gap", "mean_field_policy_gap",
    "mean_field_excess", "poa_nash",
]
#: The Nash columns' names in beamswarm.nash.scan.NASH_COLUMNS where they differ.
NASH_RENAMED = {"exploitability": "mean_field_exploitability"}
#: How the gap column is estimated: the pathwise difference minus the control variate of gap.py.
GAP_METHOD = "control-variate"
#: On an interaction network (no mean field twins there): each replicate's cost minus the exact
#: limit cost at the same dt, ``J^inf_dt`` (unbiased for the same gap, without variance reduction).
GRAPH_GAP_METHOD = "cost-minus-exact-limit"
#: Per-replicate arrays of one batch that a point's row is built from.
BATCH_KEYS = ("cost", "twin_cost", "control_variate", "chaos_T", "mean_T", "mean_avg", "mean_second",
              "save_times", "seed", "gap_method")
#: The same on an interaction network (no twins: no twin cost, control variate or chaos).
GRAPH_BATCH_KEYS = ("cost", "mean_T", "mean_avg", "mean_second", "save_times", "seed", "gap_method")


#: Values of per-replicate save-grid paths one batch may keep: ``R * (steps + 1) * (2 n + 3)``.
#: The engine keeps a run's paths only within this same budget, and the gap's control variate
#: needs them: both read :data:`beamswarm.budget.PATH_VALUES`.
PATH_BUDGET = PATH_VALUES


class SweepError(BeamswarmError, ValueError):
    """A sweep was given bad settings, or its folder holds other settings."""


def path_values(replicates: int, steps: int, n_states: int) -> int:
    """Save-grid values a batch of ``replicates`` keeps: ``R (K + 1) (2 n + 3)`` (``save_every = 1``)."""
    return int(replicates) * (int(steps) + 1) * (2 * int(n_states) + 3)


def default_batch_size(replicates: int, steps: int, n_states: int) -> int:
    """Replicates per batch when none is given: all of them if their paths fit :data:`PATH_BUDGET`,
    else the fewest equal batches that fit.

    With ``cap = floor(PATH_BUDGET / ((K + 1)(2 n + 3)))`` replicates per batch at most, the batch
    count is ``k = ceil(R / cap)`` and the size ``ceil(R / k) <= cap`` (the last batch may be
    smaller). E.g. the paper model (n = 2), K = 2000, R = 1000: cap = 299, k = 4, size 250.
    """
    R = int(replicates)
    cap = PATH_BUDGET // path_values(1, steps, n_states)
    if R <= cap:
        return R
    if cap < 2:
        raise SweepError(f"steps: {steps} steps are too many to keep two replicates' mean paths "
                         f"(budget {PATH_BUDGET} values of (steps + 1) x {2 * int(n_states) + 3}); give fewer steps")
    k = -(-R // cap)
    return -(-R // k)


def point_seed(seed: int, n_agents: int, batch: int) -> int:
    """Engine seed of batch ``batch`` at ``n_agents`` agents: a function of these three only."""
    words = np.random.SeedSequence([int(seed), int(n_agents), int(batch)]).generate_state(2, dtype=np.uint32)
    return int((int(words[0]) << 31) ^ int(words[1]))


def parse_agents(agents) -> tuple:
    """Agent counts from an iterable or a comma-separated string; each ``>= 2``, no duplicates."""
    if isinstance(agents, str):
        parts = agents.split(",")
        if any(not a.strip() for a in parts):
            raise SweepError(f"agents: expected a comma-separated list of integers with no empty entry, got {agents!r}")
        try:
            agents = [int(a) for a in parts]
        except ValueError:
            raise SweepError(f"agents: expected a comma-separated list of integers, got {agents!r}") from None
    agents = tuple(int(a) for a in agents)
    if not agents or min(agents) < 2:
        raise SweepError(f"agents: expected agent counts >= 2, got {agents!r}")
    if len(set(agents)) != len(agents):
        raise SweepError(f"agents: duplicate agent counts in {agents!r}")
    return agents


@dataclass(frozen=True)
class SweepPlan:
    """What a sweep runs: agent counts, replicates per N and how they split into batches, and the
    interaction graph (``network``: a :class:`~beamswarm.network.NetworkSpec` drawn at each N, a
    :class:`~beamswarm.network.Network` of one N, or None for the complete graph)."""

    agents: tuple
    replicates: int
    batch_size: int
    steps: int
    seed: int
    policy: str
    network: object = None
    sampler: str = SAMPLER

    @classmethod
    def make(cls, *, agents, replicates, steps, rng, policy, batch_size=None, n_states=None,
             network=None, sampler=SAMPLER) -> "SweepPlan":
        """A validated plan; ``batch_size=None`` takes :func:`default_batch_size` (which needs the
        model's state dimension ``n_states``). A given batch size whose paths exceed the budget
        is refused when ``n_states`` is known. ``network``: see the class; a complete graph is None.
        ``rng``: an int or a SeedSequence (:func:`beamswarm.seeding.resolve_seed` with ``keyed``:
        a Generator is refused), kept as the plan's integer ``seed``; ``sampler``: the engine's."""
        from ..seeding import resolve_seed

        seed = resolve_seed(rng, keyed=True, error=SweepError)
        if sampler not in SAMPLERS:
            raise SweepError(f"sampler: expected one of {', '.join(map(repr, SAMPLERS))}, got {sampler!r}")
        if policy not in POLICIES + NASH_POLICIES:
            raise SweepError(f"policy: expected one of {', '.join(POLICIES + NASH_POLICIES)}, got {policy!r}")
        replicates = int(replicates)
        if replicates < 2:
            raise SweepError(f"replicates: expected at least 2 (standard errors need two), got {replicates}")
        if int(steps) < 1:
            raise SweepError(f"steps: expected a positive integer, got {steps}")
        if batch_size is None:
            if n_states is None:
                raise TypeError("SweepPlan.make: give batch_size, or n_states for the default batch size")
            batch = default_batch_size(replicates, steps, n_states)
        else:
            batch = int(batch_size)
        if batch < 2:
            raise SweepError(f"batch_size: expected at least 2, got {batch}")
        if n_states is not None and path_values(min(batch, replicates), steps, n_states) > PATH_BUDGET:
            cap = PATH_BUDGET // path_values(1, steps, n_states)
            raise SweepError(f"batch_size: {batch} replicates x {int(steps) + 1} steps are too many to keep the mean "
                             f"paths; give a --batch-size of at most {cap}" if cap >= 2 else
                             f"steps: {steps} steps are too many to keep two replicates' mean paths; give fewer steps")
        return cls(agents=parse_agents(agents), replicates=replicates, batch_size=batch, steps=int(steps),
                   seed=seed, policy=policy, network=sweep_network(network), sampler=sampler)

    @property
    def on_graph(self) -> bool:
        """The agents interact on a network that is not the complete graph."""
        return self.network is not None

    def network_at(self, N: int):
        """The :class:`~beamswarm.network.Network` at ``N`` agents (None: the complete graph)."""
        if self.network is None:
            return None
        from ..network import as_network

        net = as_network(self.network, N)
        return None if net.all_to_all else net

    def network_record(self) -> dict | None:
        """The network as recorded in a store's settings and batches (None: the complete graph)."""
        if self.network is None:
            return None
        from ..network import Network

        if isinstance(self.network, Network):
            d = self.network.to_dict()
            W = self.network.weights
            h = hashlib.sha256()
            for a in (W.indptr, W.indices, W.data):
                h.update(np.ascontiguousarray(a).tobytes())
            return {**{k: d[k] for k in ("kind", "label", "n_agents", "seed", "isolated", "edges", "symmetric")},
                    "weights_sha256": h.hexdigest()}
        return self.network.to_dict()

    @property
    def batches(self) -> int:
        return math.ceil(self.replicates / self.batch_size)

    def batch_replicates(self, b: int) -> int:
        return min(self.batch_size, self.replicates - b * self.batch_size)

    def units(self) -> list:
        """Every unit of work ``(N, b)``, in table order."""
        return [(N, b) for N in self.agents for b in range(self.batches)]


def sweep_network(network):
    """The network a sweep runs on: None for the complete graph (and for a ``complete`` family), a
    :class:`~beamswarm.network.NetworkSpec` as given, a file's edge list read once (a
    :class:`~beamswarm.network.Network`: its N is the file's), any other graph as a Network."""
    if network is None:
        return None
    from ..network import Network, NetworkSpec, as_network, read_edge_list

    if isinstance(network, NetworkSpec):
        if network.kind == "complete":
            return None
        if network.kind != "file":
            return network
        net = read_edge_list(network.file, directed=network.directed, isolated=network.isolated, seed=network.seed)
    else:
        net = network if isinstance(network, Network) else as_network(network)
    return None if net.all_to_all else net


def check_plan_size(model, plan: "SweepPlan") -> None:
    """Refuse, before anything is created, a sweep whose largest unit would not fit in memory, or whose
    finished batches would not: a sweep holds every batch's per-replicate numbers (cost, twin cost,
    control variate, chaos: 4, and the mean at T: n values per replicate) and each batch's save-grid
    averages (``(K + 1)(1 + n + n^2)`` values) until its table is built, and one N's concatenation
    beside them."""
    from .. import budget
    from ..engine import check_size
    from ..model.timevar import is_time_varying

    if plan.on_graph and plan.policy in NASH_POLICIES:
        raise SweepError(f"policy: {plan.policy!r} on an interaction network is not available in a sweep (the "
                         f"symmetric reduction needs the complete graph; nash_equilibrium(model, N, "
                         f"method='dense', network=...) solves small N from Python)")
    if plan.on_graph and is_time_varying(model):
        raise SweepError(f"network: time-varying coefficients ({', '.join(sorted(model.schedules))}) are not "
                         f"available on an interaction network (the engine's graph kernels and the graph's exact "
                         f"theory read constant matrices); use the complete graph, or constant coefficients")
    for N in plan.agents:
        check_size(model, n_agents=N, replicates=plan.batch_size, steps=plan.steps, coupling=True, save_every=1)
    n, points = model.n, len(plan.agents)
    budget.check("the sweep's finished batches", {
        "replicates": 8 * (points + 1) * plan.replicates * (4 + n),
        "batch_size": 8 * points * plan.batches * (plan.steps + 1) * (1 + n + n * n)},
        {"replicates": plan.replicates, "batch_size": plan.batch_size})


def run_batch(model, policy, plan: SweepPlan, N: int, b: int, *, threads: int | None = None) -> dict:
    """Simulate one unit ``(N, b)`` with synchronous coupling; the per-replicate numbers it keeps.

    On an interaction network (no mean field twins there) the unit runs without coupling and keeps
    the costs, the mean at ``T`` and the save-grid averages; its gap is ``cost - J^inf_dt``
    (:data:`GRAPH_GAP_METHOD`)."""
    from ..engine import simulate

    R = plan.batch_replicates(b)
    net = plan.network_at(N)
    if net is not None:
        res = simulate(model, policy, n_agents=N, replicates=R, steps=plan.steps, rng=point_seed(plan.seed, N, b),
                       threads=threads, save_every=1, network=net, sampler=plan.sampler)
        return {"cost": res.cost, "gap_method": np.array(GRAPH_GAP_METHOD), "mean_T": res.mean_T,
                "mean_avg": res.mean_avg, "mean_second": res.mean_second, "save_times": res.save_times,
                "seed": np.array(res.seed)}
    res = simulate(model, policy, n_agents=N, replicates=R, steps=plan.steps, rng=point_seed(plan.seed, N, b),
                   threads=threads, coupling=True, save_every=1, sampler=plan.sampler)
    if res.mean_paths is None:
        raise SweepError(f"batch_size: {R} replicates x {plan.steps + 1} steps are too many to keep the mean paths; "
                         f"give a smaller --batch-size")
    # the limit mean m the twins saw, per replicate (random under common noise)
    ell = gap_control_variate(model, policy, steps=plan.steps, mean_paths=res.mean_paths,
                              limit_paths=res.limit_paths)
    return {
        "cost": res.cost, "twin_cost": res.twin_cost, "control_variate": ell, "gap_method": np.array(GAP_METHOD),
        "chaos_T": res.chaos_T_replicates, "mean_T": res.mean_T,
        "mean_avg": res.mean_avg, "mean_second": res.mean_second, "save_times": res.save_times,
        "seed": np.array(res.seed),
    }


def model_fingerprint(model) -> str:
    """SHA-256 of the model's parameters (array bytes and labels): equal models, equal fingerprints.

    A time-varying model (:class:`~beamswarm.model.TimeVaryingLQModel`) hashes its base model and
    then every schedule's name, breakpoints, values and interpolation; a constant model hashes as
    it always did (its stores keep their fingerprints)."""
    from ..model.timevar import is_time_varying

    h = hashlib.sha256()
    base = model.base if is_time_varying(model) else model
    for f in fields(base):
        v = getattr(base, f.name)
        h.update(f.name.encode())
        if isinstance(v, np.ndarray):
            _hash_array(h, v)
        else:
            h.update(repr(v).encode())
    if is_time_varying(model):
        for name in sorted(model.schedules):
            s = model.schedules[name]
            h.update(f"schedule {name} {s.interpolation}".encode())
            _hash_array(h, s.times)
            _hash_array(h, s.values)
    return h.hexdigest()


def _hash_array(h, v) -> None:
    a = np.ascontiguousarray(v, dtype=float)
    h.update(repr(a.shape).encode())
    h.update(a.tobytes())


def unit_key(fingerprint: str, plan: SweepPlan, N: int, b: int) -> str:
    """A stable name for the unit ``(N, b)`` of ``plan`` on a model: the same unit, the same key, in
    any run; two sweeps of one model with other settings (seed, steps, ...) never share a key."""
    settings = (plan.policy, plan.seed, plan.steps, plan.batch_size, plan.replicates, plan.sampler)
    if plan.network is not None:
        settings += (repr(sorted(plan.network_record().items())),)
    settings = repr(settings).encode()
    return f"beamswarm-{fingerprint[:12]}-{hashlib.sha256(settings).hexdigest()[:8]}-N{N}-b{b}"


@dataclass(frozen=True)
class UnitDelay:
    """Test hook: sleep up to ``seconds`` before a unit (a fixed pseudo-random share per unit and
    ``seed``), so that units finish in another order than they were submitted. Numbers unchanged."""

    seconds: float
    seed: int = 0

    def __call__(self, N: int, b: int) -> None:
        u = np.random.default_rng([int(self.seed), int(N), int(b)]).random()
        time.sleep(self.seconds * u)


def compute_unit(model, policy, plan: SweepPlan, N: int, b: int, threads: int | None = None, delay=None) -> dict:
    """One unit of work, wherever it runs: :func:`run_batch` and its wall time, arrays only.

    Module-level and free of state so that a process pool or a dask worker can run it; the
    numbers depend on (model, policy, plan, N, b) only. ``policy`` is an ``AffinePolicy`` or a
    policy name; a name is resolved once per process and model (:func:`worker_policy`), so a
    worker receives a few small arrays, not the mean field solution (a Nash policy, at N).
    """
    if isinstance(policy, str):
        policy = worker_policy(model, policy, N)
    if delay is not None:
        delay(N, b)
    t0 = time.perf_counter()
    data = run_batch(model, policy, plan, N, b, threads=threads)
    data["wall_time"] = np.array(time.perf_counter() - t0)
    return data


_WORKER_POLICIES: dict = {}


def worker_policy(model, name: str, N=None):
    """``resolve_policy(model, name)``, kept per process for the few models it last saw (a worker
    runs many units of one model): the same function of the model as in the client, so the same
    gains to the last bit. A Nash policy (:data:`NASH_POLICIES`) is the equilibrium at ``N``."""
    N = N if name in NASH_POLICIES else None
    key = (model_fingerprint(model), name, N)
    if key not in _WORKER_POLICIES:
        if len(_WORKER_POLICIES) >= 8:
            _WORKER_POLICIES.pop(next(iter(_WORKER_POLICIES)))
        _WORKER_POLICIES[key] = resolve_policy(model, name, n_agents=N)
    return _WORKER_POLICIES[key]


class ExactColumns:
    """The exact columns of a sweep's rows, per N, computed once per N (and the limit once).

    ``policy`` is an ``AffinePolicy`` or a name; a Nash policy's name (:data:`NASH_POLICIES`) is the
    equilibrium at each N, with its own limit per N. The Nash columns (beamswarm.nash.scan) are the
    model's, whatever the policy, on the complete graph; on the ``network`` of a plan
    (:meth:`SweepPlan.network_at`) the graph's exact theory, and the Nash columns are NaN (the
    N-player equilibrium on a graph is ``nash_equilibrium(..., method="dense")``, small N only)."""

    def __init__(self, model, policy, steps: int, plan: SweepPlan | None = None):
        self.model, self.steps, self.plan = model, steps, plan
        self.per_n = isinstance(policy, str) and policy in NASH_POLICIES
        self.policy = policy if self.per_n else resolve_policy(model, policy)
        self._limits = {}
        if not self.per_n:
            self._limits[None] = self._limit(self.policy)
        self._cache = {}
        self._nash_limits = None

    def _limit(self, policy):
        from ..exact import exact_cost

        return exact_cost(self.model, policy, n_agents=math.inf, steps=self.steps), \
            exact_cost(self.model, policy, n_agents=math.inf)

    def policy_at(self, N):
        """The policy the agents play at ``N``."""
        return resolve_policy(self.model, self.policy, n_agents=N) if self.per_n else self.policy

    def limits(self, N):
        """``(limit_discrete, limit_continuous)``: the policy of ``N``'s own mean field limit."""
        key = N if self.per_n else None
        if key not in self._limits:
            self._limits[key] = self._limit(self.policy_at(N))
        return self._limits[key]

    @property
    def limit_discrete(self):
        return self.limits(None)[0]

    @property
    def limit_continuous(self):
        return self.limits(None)[1]

    def eta(self, N):
        """The limit mean on the Euler grid of the policy at ``N``."""
        return self.limits(N)[0].eta

    def nash(self, N, ref) -> dict:
        """The N-player columns at ``N`` (:func:`beamswarm.nash.scan.nash_columns`); the mean field
        policy's J^N and eps_N from ``ref`` when the sweep plays that policy."""
        from ..nash.scan import NASH_COLUMNS, Limits, nash_columns

        if self.plan is not None and self.plan.on_graph:
            return {NASH_RENAMED.get(k, k): math.nan for k in NASH_COLUMNS}
        if self._nash_limits is None:
            self._nash_limits = Limits(self.model)
        same = not self.per_n and self.policy.name == self._nash_limits.policy_name and ref.exploitability is not None
        known = (ref.continuous.J_population, ref.exploitability) if same else None
        cols = nash_columns(self.model, N, limits=self._nash_limits, mean_field=known)
        return {NASH_RENAMED.get(k, k): v for k, v in cols.items()}

    def precompute(self, agents) -> None:
        """The columns of every N not computed yet (a cluster's client does this while its workers run)."""
        for N in agents:
            self(N)

    def __call__(self, N: int) -> dict:
        if N not in self._cache:
            from ..comparison import exact_reference

            net = None if self.plan is None else self.plan.network_at(N)
            ref = exact_reference(self.model, self.policy_at(N), n_agents=N, steps=self.steps,
                                  exploitability="continuous", limit=self.limits(N), network=net)
            self._cache[N] = {**self.nash(N, ref),
                "cost_exact_discrete": ref.discrete.J_population, "cost_exact_finite_n": ref.continuous.J_population,
                "cost_mean_field": ref.limit_continuous.J_population,
                "gap_exact": ref.gap, "gap_exact_continuous": ref.gap_continuous,
                "exploitability": float("nan") if ref.exploitability is None else ref.exploitability,
                "mean_error_T_exact": float(ref.discrete.mean_error[-1]),
            }
        return self._cache[N]


@dataclass(frozen=True)
class PointPaths:
    """Replicate averages of the empirical mean on the save grid of one N, beside ``eta``."""

    N: int
    replicates: int
    save_times: np.ndarray
    mean_avg: np.ndarray
    mean_second: np.ndarray
    eta: np.ndarray


def summarize_point(N: int, batches: list, plan: SweepPlan, exact: ExactColumns):
    """The table row of ``N`` from its batches (in batch order), and its mean paths."""
    methods = {str(d["gap_method"]) for d in batches}
    ex = exact(N)
    eta = exact.eta(N)
    if plan.on_graph:
        cat = {k: np.concatenate([d[k] for d in batches]) for k in ("cost", "mean_T")}
        naive = gap = cat["cost"] - exact.limits(N)[0].J_population
        cat["chaos_T"] = np.full(cat["cost"].size, np.nan)       # no twins on a graph
    else:
        cat = {k: np.concatenate([d[k] for d in batches]) for k in ("cost", "twin_cost", "control_variate",
                                                                  "chaos_T", "mean_T")}
        naive = cat["cost"] - cat["twin_cost"]
        gap = naive - cat["control_variate"]
    merr = np.sum((cat["mean_T"] - eta[-1]) ** 2, axis=1)
    row = {
        "N": N, "replicates": cat["cost"].size, "steps": plan.steps, "seed": plan.seed, "policy": plan.policy,
        "cost_mean": float(np.mean(cat["cost"])), "cost_stderr": stderr(cat["cost"]),
        "cost_exact_discrete": ex["cost_exact_discrete"], "cost_exact_finite_n": ex["cost_exact_finite_n"],
        "cost_mean_field": ex["cost_mean_field"],
        "gap_mean": float(np.mean(gap)), "gap_stderr": stderr(gap),
        "gap_exact": ex["gap_exact"], "gap_exact_continuous": ex["gap_exact_continuous"],
        "gap_naive_mean": float(np.mean(naive)), "gap_naive_stderr": stderr(naive),
        "gap_method": "+".join(sorted(methods)),
        "exploitability": ex["exploitability"],
        "chaos": float(np.mean(cat["chaos_T"])), "chaos_stderr": stderr(cat["chaos_T"]),
        "mean_error_T": float(np.mean(merr)), "mean_error_T_stderr": stderr(merr),
        "mean_error_T_exact": ex["mean_error_T_exact"],
        **{c: ex[c] for c in COLUMNS[COLUMNS.index("cost_nash_exact"):]},
    }
    return row, pool_paths(N, batches, eta)


def pool_paths(N: int, batches: list, eta) -> PointPaths:
    """The replicate averages of N's batches pooled (weighted by their replicates)."""
    R = np.array([d["cost"].size for d in batches], dtype=float)
    return PointPaths(N=N, replicates=int(R.sum()), save_times=batches[0]["save_times"],
                      mean_avg=sum(d["mean_avg"] * r for d, r in zip(batches, R)) / R.sum(),
                      mean_second=sum(d["mean_second"] * r for d, r in zip(batches, R)) / R.sum(), eta=eta)


def joint_gap_test(table, *, alpha: float | None = None):
    """Every N's variance-reduced gap estimate against its exact gap, judged together.

    One :class:`beamswarm.checks.Check` per row (``quantity="gap"``, component ``"N=<N>"``):
    ``t = (gap_mean - gap_exact) / gap_stderr`` against Student's t with ``R - 1`` degrees of
    freedom (the standard error is the replicates' own; the normal law when the table has no
    ``replicates`` column); a row without a finite positive standard error is not testable. Holm
    at family level ``alpha`` (default :data:`beamswarm.checks.DEFAULT_ALPHA`); returns the
    :class:`beamswarm.checks.JointTest`.
    """
    from ..checks import DEFAULT_ALPHA, JointTest, family_level, statistic_check
    from ..stats import two_sided_test

    alpha = DEFAULT_ALPHA if alpha is None else alpha
    level = family_level(alpha, len(table))
    checks = []
    for _, r in table.iterrows():
        R = int(r["replicates"]) if "replicates" in r and np.isfinite(r["replicates"]) else 0
        z, p = two_sided_test(r["gap_mean"], r["gap_stderr"], r["gap_exact"], dof=R - 1 if R > 1 else None)
        method = f"t, {R - 1} dof, sample variance" if R > 1 else "z, sample variance"
        checks.append(statistic_check("gap", component=f"N={int(r['N'])}", statistic=z, p_value=p, method=method,
                                      estimate=r["gap_mean"], exact=r["gap_exact"], stderr=r["gap_stderr"],
                                      replicates=R, level=level,
                                      note="" if np.isfinite(p) else "no finite positive standard error"))
    return JointTest.of(checks, alpha)


@dataclass(frozen=True, repr=False)
class SweepResult:
    """An N-sweep: one row per finished N (:data:`COLUMNS`), the mean paths per N, and the fits.

    Attributes
    ----------
    table : pandas.DataFrame
        The wide table, one row per N in plan order (what ``sweep.csv`` holds).
    plan : SweepPlan
    state_names : tuple of str
    paths : dict
        ``N -> PointPaths`` for every finished N.
    level : float
        Confidence level of the fits' intervals.
    """

    table: object
    plan: SweepPlan
    state_names: tuple
    paths: dict = field(default_factory=dict)
    level: float = 0.95

    @property
    def gap_fit(self):
        """Weighted log-log fit of ``|gap| ~ c N^slope`` (None with fewer than 3 resolved points)."""
        t = self.table
        g, se = t["gap_mean"].to_numpy(), t["gap_stderr"].to_numpy()
        if len(t) < 3 or not np.all(np.abs(g) > z_quantile(self.level) * se):
            return None
        return fit_power_law(t["N"].to_numpy(dtype=float), g, se, level=self.level)

    @property
    def exploitability_fit(self):
        """Log-log least-squares fit of the exact ``eps_N`` (None for fewer than 3 positive values)."""
        t = self.table
        eps = t["exploitability"].to_numpy(dtype=float)
        ok = np.isfinite(eps) & (eps > 0)
        if ok.sum() < 3:
            return None
        return fit_power_law(t["N"].to_numpy(dtype=float)[ok], eps[ok], level=self.level)

    @property
    def nash_fits(self) -> dict:
        """``{column: PowerLawFit}``: the fitted order in N of the N-player gaps (``nash_gap``,
        ``nash_open_loop_gap``, ``mean_field_policy_gap``, ``mean_field_excess`` and the mean field
        policy's ``exploitability``; exact values, :func:`beamswarm.nash.scan.gap_fits`)."""
        from ..nash.scan import gap_fits

        return gap_fits(self.nash_table(), level=self.level)

    def nash_table(self):
        """The Nash columns under the names of :data:`beamswarm.nash.scan.NASH_COLUMNS` (with ``N``)."""
        back = {v: k for k, v in NASH_RENAMED.items()}
        cols = ["N"] + COLUMNS[COLUMNS.index("cost_nash_exact"):]
        return self.table[cols].rename(columns=back)

    def joint_gap_test(self, alpha: float | None = None):
        """:func:`joint_gap_test` of this sweep's table."""
        return joint_gap_test(self.table, alpha=alpha)

    def to_pandas(self):
        """Long format (:mod:`beamswarm.tables`) with the key column ``N`` first: per N every numeric
        column of the table as a scalar quantity, and the mean paths (``mean``, ``eta``) over time."""
        import pandas as pd

        frames = []
        numeric = [c for c in COLUMNS if c not in ("N", "policy", "gap_method")]
        for _, row in self.table.iterrows():
            N = int(row["N"])
            t = LongTable().scalars({c: row[c] for c in numeric})
            p = self.paths.get(N)
            if p is not None:
                t.series("mean", p.save_times, p.mean_avg, self.state_names)
                t.series("eta", p.save_times, p.eta, self.state_names)
            f = t.frame()
            f.insert(0, "N", N)
            frames.append(f)
        df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["N", "quantity", "component",
                                                                                       "time", "replicate", "value"])
        df.attrs.update(kind="sweep", policy=self.plan.policy, steps=self.plan.steps, seed=self.plan.seed)
        return df

    def plot(self):
        """The sweep figures (:func:`beamswarm.plotting.plot_sweep`): ``{name: Figure}`` (the N-player
        game against its limit in ``nash_vs_N``)."""
        from ..plotting import plot_sweep

        return plot_sweep(self)

    def __repr__(self) -> str:
        return (f"SweepResult(policy={self.plan.policy!r}, N={list(self.table['N'])}, "
                f"replicates={self.plan.replicates}, steps={self.plan.steps}, seed={self.plan.seed})")


def assemble(model, plan: SweepPlan, exact: ExactColumns, batches_of) -> SweepResult:
    """The result from the finished batches: ``batches_of(N)`` gives N's batches in order, or None."""
    points = {}
    for N in plan.agents:
        batches = batches_of(N)
        if batches is not None:
            points[N] = summarize_point(N, batches, plan, exact)
    return result_of(model, plan, points)


def result_of(model, plan: SweepPlan, points: dict) -> SweepResult:
    """The result from the finished points, ``points[N] = (row, PointPaths)`` (:func:`summarize_point`)."""
    import pandas as pd

    rows, paths = [], {}
    for N in sorted(plan.agents):
        if N in points:
            rows.append(points[N][0])
            paths[N] = points[N][1]
    return SweepResult(table=pd.DataFrame(rows, columns=COLUMNS), plan=plan, state_names=tuple(model.state_names),
                       paths=paths)


__all__ = ["SweepResult", "SweepPlan", "SweepError", "PointPaths", "COLUMNS", "GAP_METHOD", "PATH_BUDGET",
           "point_seed", "parse_agents", "default_batch_size", "path_values", "run_batch", "compute_unit", "unit_key",
           "model_fingerprint", "UnitDelay", "worker_policy", "ExactColumns", "summarize_point", "pool_paths", "assemble",
           "result_of",
           "joint_gap_test", "GRAPH_GAP_METHOD", "GRAPH_BATCH_KEYS", "sweep_network"]
