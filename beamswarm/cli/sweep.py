"""``beamswarm sweep`` and ``beamswarm plot``: N-sweeps into a folder, and their figures."""

from __future__ import annotations

from ..budget import PATH_VALUES
from ..defaults import NASH_POLICIES, POLICIES
from ..errors import BeamswarmError
from ._common import add_sampler_option, out_folder, load, non_negative_int, positive_int

SUMMARY_COLUMNS = ["N", "cost_mean", "cost_stderr", "cost_exact_discrete", "gap_mean", "gap_stderr", "gap_exact",
                   "exploitability", "chaos"]


def register(sub):
    p = sub.add_parser("sweep", help="Monte Carlo N-sweep beside exact finite-N theory (resumable)",
                       description="Run an N-sweep: for each N, coupled Monte Carlo (cost, variance-reduced "
                                   "gap J^N - J^inf, propagation of chaos) beside the exact finite-N values. "
                                   "Each finished batch is written to OUT at once; rerunning resumes.")
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    p.add_argument("--agents", required=True, help="comma-separated agent counts, e.g. 2,5,10,100")
    p.add_argument("--replicates", type=positive_int, required=True, help="replicates per N")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="Euler steps (default: the scenario's [run] steps, else 1000)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="base seed (default 0)")
    p.add_argument("--policy", choices=POLICIES + NASH_POLICIES, default=None,
                   help="policy every agent plays (default: the limit equilibrium, mfg-feedback when the model has "
                        "common noise, else mfg; nash, nash-open-loop: the N-player equilibrium at each N)")
    p.add_argument("--batch-size", type=positive_int, default=None,
                   help=f"replicates per unit of work (default: all of them if their mean paths fit "
                        f"{PATH_VALUES} values, R (steps+1)(2n+3), else the fewest equal batches that fit; part of "
                        f"the settings)")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="engine threads per unit (default: all CPUs, the units one after the other; 1 per unit on a "
                        "cluster, units side by side); results do not depend on it")
    p.add_argument("--out", type=out_folder, required=True, help="output folder (sweep.csv, sweep.json, points/)")
    add_sampler_option(p)
    p.add_argument("--figures", action="store_true", help="also write the figures into OUT (as beamswarm plot OUT)")
    add_cluster_arguments(p)
    p.set_defaults(func=run_sweep_cmd)

    q = sub.add_parser("plot", help="write the figures of a sweep folder", description="Write cost, gap, "
                       "exploitability, chaos and mean-over-time figures (PNG) of a sweep folder.")
    q.add_argument("folder", help="a sweep's output folder (the --out of beamswarm sweep)")
    q.set_defaults(func=run_plot)


def add_cluster_arguments(p) -> None:
    """``--workers | --scheduler | --scheduler-file``, ``--retries``, ``--connect-timeout``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=positive_int, default=None,
                   help="run the batches on a local dask cluster of W single-threaded worker processes")
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the batches on a running dask cluster (its scheduler's address)")
    g.add_argument("--scheduler-file", default=None, metavar="FILE",
                   help="run the batches on a running dask cluster (the file its scheduler wrote)")
    p.add_argument("--retries", type=non_negative_int, default=2,
                   help="further attempts of a batch that fails (default 2)")
    p.add_argument("--connect-timeout", type=positive_int, default=20, metavar="SECONDS",
                   help="give up on a scheduler that does not answer within this time (default 20)")


def cluster_client(args):
    """A context manager: a dask client as the flags ask, or None (run here)."""
    import contextlib

    if args.workers is None and args.scheduler is None and args.scheduler_file is None:
        return contextlib.nullcontext(None)
    flag = "--workers" if args.workers is not None else "--scheduler" if args.scheduler is not None else \
        "--scheduler-file"
    try:
        import dask  # noqa: F401
        import distributed  # noqa: F401
    except ImportError as exc:
        raise BeamswarmError(f"{flag} needs dask.distributed, which is not installed ({exc.name} is missing): "
                             f"install the extra, pip install 'beamswarm[distributed]'") from None
    from ..sweeps.cluster import connect

    return connect(workers=args.workers, scheduler=args.scheduler, scheduler_file=args.scheduler_file,
                   threads=args.threads or 1, timeout=args.connect_timeout)


def run_sweep_cmd(args) -> int:
    from ..defaults import simulation_steps
    from ..sweeps import run_sweep

    scenario = load(args.scenario)
    with cluster_client(args) as client:
        result = run_sweep(scenario.model, n_agents=args.agents, replicates=args.replicates, out=args.out,
                           steps=simulation_steps(args.steps, scenario), rng=args.seed, policy=args.policy,
                           batch_size=args.batch_size, threads=args.threads, scenario_path=args.scenario,
                           scenario_text=scenario.text, client=client, retries=args.retries,
                           network=scenario.network, sampler=args.sampler)
    joint = result.joint_gap_test()
    shown = result.table[SUMMARY_COLUMNS].assign(gap_check=[c.status for c in joint.checks])
    print(shown.to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    print(joint.summary("gap J^N - J^inf, Monte Carlo vs exact"))
    print(f"table: {args.out / 'sweep.csv'}")
    if args.figures:
        _plot(result, args.out)
    return 0


def _plot(result, folder):
    import matplotlib

    matplotlib.use("Agg")
    from ..sweeps import write_figures

    for path in write_figures(result, folder):
        print(f"figure: {path}")


def run_plot(args) -> int:
    from ..sweeps import open_sweep

    _plot(open_sweep(args.folder), args.folder)
    return 0
