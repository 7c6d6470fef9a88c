"""``beamswarm sweep`` and ``beamswarm plot``: N-sweeps and their figures."""

from __future__ import annotations

from ..policy import POLICIES
from ._common import positive_int


def register(sub):
    p = sub.add_parser("sweep", help="Monte Carlo N-sweep beside exact finite-N theory (resumable)",
                       description="Run an N-sweep: for each N, coupled Monte Carlo (cost, variance-reduced "
                                   "gap J^N - J^inf, propagation of chaos) beside the exact finite-N values. "
                                   "Each finished point is written to OUT at once; rerunning resumes.")
    p.add_argument("scenario")
    p.add_argument("--agents", required=True, help="comma-separated agent counts, e.g. 2,5,10,100")
    p.add_argument("--replicates", type=positive_int, required=True, help="replicates per N")
    p.add_argument("--steps", type=positive_int, default=None, help="Euler steps (default: scenario [run] steps, else 100)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--policy", choices=POLICIES, default="mfg")
    p.add_argument("--batch-size", type=positive_int, default=None, help="replicates per unit of work (default: all)")
    p.add_argument("--threads", type=positive_int, default=1)
    p.add_argument("--out", required=True, help="output folder (sweep.csv, sweep.json, points/)")
    p.add_argument("--plot", action="store_true", help="also write the figures into OUT")
    p.set_defaults(func=run_sweep_cmd)

    q = sub.add_parser("plot", help="write the figures of a sweep folder", description="Write cost, gap, "
                       "exploitability, chaos and mean-over-time figures (PNG) of a sweep folder.")
    q.add_argument("folder")
    q.set_defaults(func=run_plot)


def run_sweep_cmd(args) -> int:
    from ..sweep import run_sweep

    table = run_sweep(args.scenario, agents=args.agents, replicates=args.replicates, out=args.out, steps=args.steps,
                      seed=args.seed, policy=args.policy, batch_size=args.batch_size, threads=args.threads)
    cols = ["N", "cost_mean", "cost_stderr", "cost_exact_discrete", "gap_mean", "gap_stderr", "gap_exact",
            "exploitability", "chaos"]
    print(table[cols].to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    print(f"table: {args.out}/sweep.csv")
    if args.plot:
        _plot(args.out)
    return 0


def _plot(folder):
    import matplotlib

    matplotlib.use("Agg")
    from ..plotting import plot_sweep_folder

    for path in plot_sweep_folder(folder):
        print(f"figure: {path}")


def run_plot(args) -> int:
    _plot(args.folder)
    return 0
