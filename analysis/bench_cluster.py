"""Benchmark: a sweep serially and on a local dask cluster of 2 workers, and one large point.

    python analysis/bench_cluster.py scenarios/paper.toml [--workers 2] [--skip-large]

1. The same sweep (paper scenario: N = 2..1000, 4000 replicates in batches of 500, 200 steps)
   serially in this process and with ``--workers`` single-threaded worker processes; prints both
   wall times (the cluster's including its start-up and numba warm-up), the ratio, and checks
   that the two tables are identical.
2. One point N = 10^5, 1000 replicates (4 batches of 250), 100 steps on the workers: its wall
   time, and the 95% CI half-width of the gap against the exact gap (the target is under 20%).

Not part of the test suite (minutes of CPU). The load average before and after is printed: on
a shared machine other processes slow both runs and the ratio.
"""

from __future__ import annotations

import argparse
import os
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--agents", default="2,5,10,20,50,100,200,500,1000")
    ap.add_argument("--replicates", type=int, default=4000)
    ap.add_argument("--batch-size", type=int, default=500)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--large-agents", type=int, default=100_000)
    ap.add_argument("--skip-large", action="store_true")
    args = ap.parse_args(argv)

    from beamswarm import load_scenario
    from beamswarm.stats import z_quantile
    from beamswarm.sweeps import sweep
    from beamswarm.sweeps.cluster import connect

    model = load_scenario(args.scenario).model
    kw = dict(n_agents=args.agents, replicates=args.replicates, steps=args.steps, rng=1, batch_size=args.batch_size)
    print(f"load average before: {os.getloadavg()[0]:.2f} (cores: {os.cpu_count()})", flush=True)
    sweep(model, n_agents=[2], replicates=2, steps=2)          # compile here first (the workers warm up too)
    t0 = time.perf_counter()
    serial = sweep(model, **kw).table
    t_serial = time.perf_counter() - t0
    print(f"serial:    {t_serial:7.1f} s  ({len(serial)} points, {args.replicates} replicates, {args.steps} steps)",
          flush=True)
    t0 = time.perf_counter()
    with connect(workers=args.workers) as client:
        t_up = time.perf_counter() - t0
        t1 = time.perf_counter()
        parallel = sweep(model, client=client, **kw).table
        t_run = time.perf_counter() - t1
        t_total = time.perf_counter() - t0
        print(f"{args.workers} workers: {t_total:7.1f} s  (start-up {t_up:.1f} s, sweep {t_run:.1f} s)", flush=True)
        print(f"speed-up:  {t_serial / t_total:.2f}x including start-up, {t_serial / t_run:.2f}x excluding; "
              f"tables identical: {parallel.equals(serial)}", flush=True)
        if not args.skip_large:
            t0 = time.perf_counter()
            big = sweep(model, client=client, n_agents=[args.large_agents], replicates=1000, steps=100, rng=1,
                        batch_size=250).table.iloc[0]
            t_big = time.perf_counter() - t0
            half = z_quantile(0.95) * big["gap_stderr"]
            print(f"N = {args.large_agents}: {t_big:.1f} s on {args.workers} workers; gap {big['gap_mean']:.4g} "
                  f"+- {half:.2g} (95%), exact {big['gap_exact']:.4g}: half-width "
                  f"{100 * half / abs(big['gap_exact']):.1f}% of the exact gap", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
