"""``beamswarm simulate SCENARIO``: N-agent Monte Carlo of a mean field policy beside exact theory."""

from __future__ import annotations


from ..errors import SimulationError
from ..defaults import DEFAULT_ALPHA, NASH_POLICIES, POLICIES
from ._common import add_link_options, add_sampler_option, dump_json, int_at_least, load, network_spec, non_negative_int, positive_int


def register(sub):
    p = sub.add_parser(
        "simulate", help="Monte Carlo of N agents playing a mean field policy, beside exact theory",
        description="Simulate N agents playing a mean field policy (Euler-Maruyama, R independent replicates) "
                    "and compare the realized cost per agent, the mean and the tracking error with their exact "
                    "values at the same dt: one check per quantity (pass, reject, or not testable at this R, with the R "
                    "it needs) and a joint Holm verdict (CONSISTENT / INCONSISTENT, with k not testable).",
    )
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    p.add_argument("--agents", type=int_at_least(2, "an integer N >= 2"), default=None,
                   help="N >= 2 (default: the scenario's [run] agents)")
    p.add_argument("--replicates", type=positive_int, default=None,
                   help="R independent replicates (default: the scenario's [run] replicates)")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="Euler steps K (default: the scenario's [run] steps, else 1000)")
    p.add_argument("--seed", type=non_negative_int, default=None, help="integer seed (default: the scenario's [run] seed, "
                                                            "else fresh entropy, printed)")
    p.add_argument("--policy", choices=POLICIES + NASH_POLICIES + ("best-response",), default=None,
                   help="feedback every agent plays (default: the limit equilibrium, mfg-feedback when the "
                        "model has common noise, else mfg); nash, nash-open-loop: the N-player game's own "
                        "equilibrium at this N; best-response: the others play the limit equilibrium "
                        "and agent 0 its exact best response at this dt")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="worker threads (default: all CPUs; results do not depend on it)")
    p.add_argument("--coupling", action="store_true",
                   help="also simulate each agent's mean field twin: chaos E|x_T - y_T|^2 and the pathwise cost gap")
    p.add_argument("--alpha", type=float, default=None,
                   help=f"family level of the joint test, Holm (default {DEFAULT_ALPHA:g})")
    add_link_options(p, required=False)
    p.add_argument("--network", type=network_spec, default=None, metavar="KIND[:k=v,...]",
                   help="interaction graph, overriding the scenario's [network] (drawn at N), e.g. ring:degree=4, "
                        "erdos-renyi:p=0.2,seed=3, geometric:radius=0.3,isolated=self, complete")
    add_sampler_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _setting(args_value, scenario, key, name):
    value = args_value if args_value is not None else scenario.run.get(key)
    if value is None:
        raise SimulationError(f"--{name} is required (the scenario's [run] table has no '{key}')")
    return value


def run(args):
    from ..comparison import BEST_RESPONSE, compare, default_policy
    from ..defaults import simulation_steps

    scenario = load(args.scenario)
    best = args.policy == BEST_RESPONSE
    chosen = args.policy is None or best
    policy = default_policy(scenario.model) if chosen else args.policy
    note = None
    if chosen:
        note = (f"population policy {policy}: the mean field equilibrium in the limit"
                + (" (the model has common noise: feedback on the measured mean)" if scenario.model.has_common_noise
                   else ""))
    cmp = compare(scenario.model, policy,
                  n_agents=_setting(args.agents, scenario, "agents", "agents"),
                  replicates=_setting(args.replicates, scenario, "replicates", "replicates"),
                  steps=simulation_steps(args.steps, scenario),
                  rng=args.seed if args.seed is not None else scenario.run.get("seed"),
                  deviator=BEST_RESPONSE if best else None, coupling=args.coupling,
                  threads=args.threads,
                  alpha=DEFAULT_ALPHA if args.alpha is None else args.alpha, progress=True, tau=args.threshold,
                  snr_db=args.snr_db, network=args.network if args.network is not None else scenario.network,
                  sampler=args.sampler)
    if args.json:
        print(dump_json({"scenario": scenario.name, **cmp.to_dict(), "policy_note": note}))
    else:
        print(f"scenario {scenario.name}")
        print(cmp.summary())
        if note:
            print(f"note: {note}")
    return 0
