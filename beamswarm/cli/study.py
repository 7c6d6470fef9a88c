"""``beamswarm study``: N-sweeps over a grid of scenario parameters, with the price of anarchy."""

from __future__ import annotations

from ._common import out_folder, positive_int
from .sweep import add_cluster_arguments, cluster_client

SUMMARY_COLUMNS = ["point", "N", "PoA", "gap_mean", "gap_stderr", "gap_exact", "gap_status", "gap_slope",
                   "exploitability"]


def register(sub):
    p = sub.add_parser("study", help="N-sweeps over a grid of scenario parameters (resumable)",
                       description="Run a parameter study: for every point of the grid of [[vary]] values in "
                                   "STUDY (a TOML file naming a scenario), an N-sweep into DIR/points/p<i> and "
                                   "the price of anarchy; one row per (point, N) in DIR/study.csv, and figures "
                                   "of PoA and of the gap slope against each varied field. Rerunning resumes.")
    p.add_argument("study", help="study TOML file naming a scenario and its [[vary]] grid, e.g. "
                                 "tests/data/study_tiny.toml")
    p.add_argument("--out", type=out_folder, required=True,
                   help="output folder (study.csv, study.json, points/, figures)")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="engine threads per unit (default: all CPUs, the units one after the other; 1 per unit on a "
                        "cluster, units side by side); results do not depend on it")
    p.add_argument("--figures", action="store_true", help="also write the figures into OUT (as sweep --figures)")
    add_cluster_arguments(p)
    p.set_defaults(func=run_study_cmd)


def run_study_cmd(args) -> int:
    from ..sweeps.study import load_study, run_study, write_study_figures

    study = load_study(args.study)
    with cluster_client(args) as client:
        result = run_study(study, args.out, client=client, retries=args.retries, threads=args.threads)
    columns = ["point", *(v.column for v in study.vary), *SUMMARY_COLUMNS[1:]]
    print(result.table[columns].to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    print(result.joint_test().summary("gap J^N - J^inf over the study, Monte Carlo vs exact"))
    print(f"table: {args.out / 'study.csv'}")
    if args.figures:
        import matplotlib

        matplotlib.use("Agg")
        for path in write_study_figures(result, args.out):
            print(f"figure: {path}")
    return 0
