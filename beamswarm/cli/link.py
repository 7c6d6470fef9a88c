"""``beamswarm link SCENARIO``: optical link metrics of a policy, Monte Carlo beside exact values."""

from __future__ import annotations


from ..errors import SimulationError
from ..defaults import DEFAULT_ALPHA, POLICIES
from ._common import add_link_options, dump_json, figure_path, int_at_least, load, non_negative_int, positive_int, save_figure


def register(sub):
    p = sub.add_parser(
        "link", help="outage, bit-error rate, capacity and two-way link-up probability, Monte Carlo beside exact",
        description="Optical link metrics of the tracking error theta = C x under a mean field policy: power factor "
                    "h = exp(-2|theta|^2/div^2), outage P(h < tau), OOK bit-error rate E Q(h sqrt(snr)), ergodic "
                    "capacity E log2(1 + snr h^2), and for pairs of the complete graph the link-up probability "
                    "(both directions >= tau) and the round-trip factor; at T and averaged over [0, T], N-agent "
                    "Monte Carlo beside the exact Gaussian values at the same dt (each check pass, reject or not testable; "
                    "a joint Holm verdict).",
    )
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    add_link_options(p, required=True)
    p.add_argument("--policy", choices=POLICIES, default=None,
                   help="feedback every agent plays (default: the limit equilibrium)")
    p.add_argument("--agents", type=int_at_least(2, "an integer N >= 2"), default=None,
                   help="N >= 2 (default: the scenario's [run] agents)")
    p.add_argument("--replicates", type=int_at_least(2, "an integer R >= 2"), default=None,
                   help="R >= 2 replicates (default: the scenario's [run] replicates)")
    p.add_argument("--steps", type=positive_int, default=None, help="Euler steps K (default: the scenario's [run] steps)")
    p.add_argument("--time-points", type=int_at_least(2, "an integer >= 2"), default=None,
                   help="save times of the paths and time averages, 0 and T included, at most steps + 1 "
                        "(default 11, or every step when there are fewer)")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="integer seed (default: the scenario's [run] seed, else fresh entropy, printed)")
    p.add_argument("--threads", type=positive_int, default=None, help="engine threads (results do not depend on it)")
    p.add_argument("--alpha", type=float, default=DEFAULT_ALPHA,
                   help=f"family level of the joint test, Holm (default {DEFAULT_ALPHA:g})")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", default=None, metavar="PATH", help="write the metrics over time to this figure")
    p.set_defaults(func=run)


def _setting(value, scenario, key):
    value = value if value is not None else scenario.run.get(key)
    if value is None:
        raise SimulationError(f"--{key} is required (the scenario's [run] table has no '{key}')")
    return value


def run(args):
    from ..defaults import simulation_steps
    from ..link import link_report

    plot_path = figure_path(args.plot) if args.plot is not None else None
    scenario = load(args.scenario)
    if scenario.network is not None and scenario.network.kind != "complete":
        raise SimulationError(f"[network] {scenario.network.label}: the link metrics use the exact Gaussian law of "
                              f"theta and of pairs of the complete graph; not available on an interaction network "
                              f"(beamswarm simulate --threshold checks the outage on the complete graph too)")
    report = link_report(scenario.model, args.policy, n_agents=_setting(args.agents, scenario, "agents"),
                         replicates=_setting(args.replicates, scenario, "replicates"),
                         steps=simulation_steps(args.steps, scenario), tau=args.threshold, snr_db=args.snr_db,
                         time_points=args.time_points,
                         rng=args.seed if args.seed is not None else scenario.run.get("seed"),
                         threads=args.threads, alpha=args.alpha)
    written = None
    if plot_path is not None:
        import matplotlib

        matplotlib.use("Agg")
        written = save_figure(report.plot(), plot_path)
    if args.json:
        print(dump_json({**report.to_dict(), "plot": written}))
    else:
        print(report.summary())
        if written:
            print(f"figure written to {written}")
    return 0
