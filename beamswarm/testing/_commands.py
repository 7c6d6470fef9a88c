"""The one command that reproduces a comparison or a sweep, computed from what the result holds."""

from __future__ import annotations

import os
import shlex

from ..comparison import BEST_RESPONSE
from ..defaults import default_save_every
from ..policy import POLICIES


def scenario_path(scenario) -> str | None:
    """The path of a scenario given as a path or a :class:`beamswarm.Scenario` (None if it has none)."""
    if scenario is None:
        return None
    if isinstance(scenario, (str, os.PathLike)):
        return os.fspath(scenario)
    path = getattr(scenario, "path", None)
    return None if path is None else os.fspath(path)


def _check_scenario(scenario, state_names):
    model = getattr(scenario, "model", None)
    if model is not None and tuple(model.state_names) != tuple(state_names):
        raise ValueError(f"scenario: its model has states {tuple(model.state_names)}, the result "
                         f"{tuple(state_names)}; pass the scenario the result was made of")


def reproduce_command(comparison, *, scenario=None, alpha=None) -> str:
    """The one command that reruns ``comparison`` bit for bit.

    With ``scenario`` (a path or a :class:`beamswarm.Scenario` whose model the comparison was
    made of) and a run the CLI can express, the ``beamswarm simulate`` line (``--alpha`` is
    ``alpha``, default the comparison's, so the CLI's verdict is the one
    verdict of :func:`beamswarm.testing.assert_consistent` at that level); otherwise the
    Python :func:`beamswarm.compare` call, ``model`` standing for the comparison's model.
    """
    res = comparison.simulation
    if res.seed is None:
        return "not reproducible from a seed: the run was driven by injected noise"
    alpha = comparison.alpha if alpha is None else float(alpha)
    best = comparison.label == BEST_RESPONSE
    path = scenario_path(scenario)
    if scenario is not None:
        _check_scenario(scenario, comparison.state_names)
    network = getattr(res, "network", None)
    cli_ok = (path is not None and res.save_every == default_save_every(res.steps)
              and res.replicate_offset == 0 and network is None
              and ((best and res.policy == "mfg") or (res.deviator is None and res.policy in POLICIES)))
    if cli_ok:
        words = ["beamswarm", "simulate", path, "--agents", res.n_agents, "--replicates", res.replicates,
                 "--steps", res.steps, "--seed", res.seed, "--policy", comparison.label]
        if res.coupling:
            words.append("--coupling")
        words += ["--alpha", f"{alpha:g}"]
        return shlex.join(str(w) for w in words)
    policy = repr(res.policy) if res.policy in POLICIES else "policy"
    args = [f"n_agents={res.n_agents}", f"replicates={res.replicates}", f"steps={res.steps}", f"rng={res.seed}"]
    if best:
        args.append(f"deviator={BEST_RESPONSE!r}")
    elif res.deviator is not None:
        args.append("deviator=deviator")
    if res.coupling:
        args.append("coupling=True")
    if network is not None:
        args.append("network=network")
    if res.save_every != default_save_every(res.steps):
        args.append(f"save_every={res.save_every}")
    args.append(f"alpha={alpha:g}")
    where = (f"the model of {path}" if path else "the model the comparison was made of")
    if network is not None:
        where += f"; network: the graph {network['label']} (seed {network['seed']})"
    return f"beamswarm.compare(model, {policy}, {', '.join(args)})  # model: {where}"


def sweep_command(result, *, scenario=None) -> str:
    """The one command that reruns an N-sweep: ``beamswarm sweep`` with a scenario path, else
    the Python :func:`beamswarm.sweep` call."""
    plan = result.plan
    path = scenario_path(scenario)
    if scenario is not None:
        _check_scenario(scenario, result.state_names)
    agents = ",".join(str(n) for n in plan.agents)
    if path is not None:
        words = ["beamswarm", "sweep", path, "--agents", agents, "--replicates", plan.replicates,
                 "--steps", plan.steps, "--seed", plan.seed, "--policy", plan.policy]
        if plan.batch_size != plan.replicates:
            words += ["--batch-size", plan.batch_size]
        words += ["--out", "OUT"]
        return shlex.join(str(w) for w in words)
    args = [f"n_agents={agents!r}", f"replicates={plan.replicates}", f"steps={plan.steps}", f"seed={plan.seed}"]
    if plan.batch_size != plan.replicates:
        args.append(f"batch_size={plan.batch_size}")
    return f"beamswarm.sweep(model, {plan.policy!r}, {', '.join(args)})  # model: the sweep's model"
