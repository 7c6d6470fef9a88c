"""``beamswarm simulate SCENARIO``: N-agent Monte Carlo of a mean field policy."""

from __future__ import annotations

import os

import numpy as np

from ..errors import SimulationError
from ..policy import POLICIES
from ._common import dump_json, load, non_negative_int, positive_int


def register(sub):
    p = sub.add_parser(
        "simulate", help="Monte Carlo of N agents playing a mean field policy",
        description="Simulate N agents playing a mean field policy (Euler-Maruyama, R independent replicates) "
                    "and compare the realized cost per agent with the mean field value.",
    )
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    p.add_argument("--agents", type=positive_int, default=None, help="N (default: the scenario's [run] agents)")
    p.add_argument("--replicates", type=positive_int, default=None,
                   help="R independent replicates (default: the scenario's [run] replicates)")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="Euler steps K (default: the scenario's [run] steps, else 1000)")
    p.add_argument("--seed", type=non_negative_int, default=None, help="integer seed (default: the scenario's [run] seed, "
                                                            "else fresh entropy, printed)")
    p.add_argument("--policy", choices=POLICIES + ("best-response",), default="mfg",
                   help="feedback every agent plays (default: mfg); best-response: the others play mfg and "
                        "agent 0 its exact best response at this dt")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="worker threads (default: all CPUs; results do not depend on it)")
    p.add_argument("--coupling", action="store_true",
                   help="also simulate each agent's mean field twin: chaos E|x_T - y_T|^2 and the pathwise cost gap")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _setting(args_value, scenario, key, name):
    value = args_value if args_value is not None else scenario.run.get(key)
    if value is None:
        raise SimulationError(f"--{name} is required (the scenario's [run] table has no '{key}')")
    return value


def reference_cost(model, policy: str):
    """The mean field value the per-agent cost approaches, and a note on its meaning."""
    from ..meanfield._continuous import dense

    concept = "mfg" if policy.startswith("mfg") else "mfc"
    J = dense(model, concept).J
    note = None
    if model.has_common_noise and not policy.endswith("feedback"):
        note = (f"the model has common noise: J covers the measured-mean feedback ({concept}-feedback); "
                f"the deterministic-offset policy '{policy}' is compared with it as the reference")
    return J, note


def run(args):
    from ..engine import simulate

    scenario = load(args.scenario)
    model = scenario.model
    agents = _setting(args.agents, scenario, "agents", "agents")
    replicates = _setting(args.replicates, scenario, "replicates", "replicates")
    steps = args.steps if args.steps is not None else scenario.run.get("steps")
    seed = args.seed if args.seed is not None else scenario.run.get("seed")
    threads = args.threads or os.cpu_count() or 1
    from ..engine.simulate import DEFAULT_STEPS
    from ..exact import best_response, exact_cost

    K = int(steps) if steps is not None else DEFAULT_STEPS
    population = "mfg" if args.policy == "best-response" else args.policy
    deviator = None
    br = None
    if args.policy == "best-response":
        br = best_response(model, population, n_agents=agents, steps=K)   # the Euler best response at this dt
        deviator = br.policy
    res = simulate(model, population, n_agents=agents, replicates=replicates, steps=K, rng=seed,
                   threads=threads, coupling=args.coupling, deviator=deviator, progress=True)
    J, note = reference_cost(model, population)
    exact_cont = exact_cost(model, population, n_agents=agents, deviator=deviator)
    exact_disc = exact_cost(model, population, n_agents=agents, deviator=deviator, steps=K)
    out = {
        "scenario": scenario.name,
        "n_agents": res.n_agents,
        "replicates": res.replicates,
        "steps": res.steps,
        "dt": res.dt,
        "seed": res.seed,
        "policy": args.policy,
        "population_policy": res.policy,
        "deviator": res.deviator,
        "threads": res.threads,
        "cost_mean": res.cost_mean,
        "cost_stderr": res.cost_stderr,
        "cost_mean_field": J,
        "cost_mean_field_note": note,
        "cost_exact_finite_n": exact_cont.J_population,
        "cost_exact_discrete": exact_disc.J_population,
        "cost_agent0_mean": res.cost_agent0_mean,
        "cost_agent0_stderr": res.cost_agent0_stderr,
        "cost_agent0_exact_discrete": exact_disc.J_agent0,
        "mean_T": np.mean(res.mean_T, axis=0),
        "theta_sq_T": res.theta_sq_mean[-1],
        "power_T": res.power_mean[-1],
        "normals": res.normals,
        "wall_time_s": res.wall_time,
        "agent_steps_per_s": res.agent_steps_per_s,
    }
    if population.startswith("mfg"):
        from ..exact import exploitability

        out["exploitability"] = exploitability(model, population, n_agents=agents)
        out["exploitability_discrete"] = br.epsilon if br is not None else exploitability(
            model, population, n_agents=agents, steps=K)
    if res.coupling:
        gap = res.cost_gap
        out.update({
            "chaos_T": res.chaos_T,
            "cost_gap_mean": float(np.mean(gap)),
            "cost_gap_stderr": float(np.std(gap, ddof=1) / np.sqrt(gap.size)) if gap.size > 1 else None,
        })
    if args.json:
        print(dump_json(out))
        return 0
    print(f"scenario {scenario.name}")
    print(res.summary())
    diff = res.cost_mean - J
    z = diff / res.cost_stderr if np.isfinite(res.cost_stderr) and res.cost_stderr > 0 else float("nan")
    print(f"mean field value  {J:.6g}  (MC - J = {diff:.4g}, {z:.2f} s.e.; includes the O(dt) and O(1/N) bias)")
    zd = (res.cost_mean - exact_disc.J_population) / res.cost_stderr if res.cost_stderr > 0 else float("nan")
    print(f"exact J^N         {exact_cont.J_population:.8g} (continuous), {exact_disc.J_population:.8g} "
          f"(expectation of this estimator at dt = {res.dt:.3g}; MC is {zd:.2f} s.e. from it)")
    if "exploitability" in out:
        print(f"exploitability    {out['exploitability']:.6g} (eps_N, continuous), {out['exploitability_discrete']:.6g} (at dt)")
    if note:
        print(f"note: {note}")
    return 0
