"""N-sweep convergence study of one scenario: table, figures and a short markdown report.

    python analysis/convergence_study.py scenarios/paper.toml OUT [--agents 2,5,...] [--replicates R]
    python analysis/convergence_study.py scenarios/consensus.toml OUT     # large finite-N effects

Runs (or resumes) ``beamswarm sweep`` into OUT, writes its figures, fits the orders of
J^N - J^inf and of the exploitability eps_N in N on the exact values, and checks the Monte
Carlo gaps against the exact ones in a joint test (Holm) at family level 0.05.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from beamswarm import load_scenario  # noqa: E402
from beamswarm.defaults import simulation_steps  # noqa: E402
from beamswarm.stats import fit_power_law  # noqa: E402
from beamswarm.sweeps import joint_gap_test, run_sweep, write_figures  # noqa: E402

DEFAULT_AGENTS = "2,5,10,20,50,100,200,500,1000"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("out")
    ap.add_argument("--agents", default=DEFAULT_AGENTS)
    ap.add_argument("--replicates", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--policy", default="mfg")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    out = Path(args.out)
    t0 = time.perf_counter()
    scenario = load_scenario(args.scenario)
    result = run_sweep(scenario.model, n_agents=args.agents, replicates=args.replicates, out=out,
                       steps=simulation_steps(args.steps, scenario), rng=args.seed, policy=args.policy,
                       threads=args.threads, scenario_path=args.scenario, scenario_text=scenario.text)
    wall = time.perf_counter() - t0
    table = result.table
    figures = write_figures(result, out)
    N = table["N"].to_numpy(dtype=float)
    lines = [f"# Convergence study: {args.scenario}", "",
             f"{len(table)} values of N, {args.replicates} replicates each, {int(table['steps'].iloc[0])} Euler steps, "
             f"seed {args.seed}, policy {args.policy}; {wall:.1f} s on this machine.", ""]
    if len(table) >= 3:
        gap_fit = fit_power_law(N, table["gap_exact"])
        lines.append(f"* exact J^N - J^inf ~ N^{gap_fit.slope:.3f} (fit over N = {int(N.min())}..{int(N.max())})")
        eps = table["exploitability"].to_numpy()
        if np.all(np.isfinite(eps)) and np.all(eps > 0):
            eps_fit = fit_power_law(N, eps)
            lines.append(f"* exact exploitability eps_N ~ N^{eps_fit.slope:.3f}")
        hw = 1.96 * table["gap_stderr"] / table["gap_exact"].abs()
        lines.append(f"* 95% CI half-width of the Monte Carlo gap: {hw.min():.1%} to {hw.max():.1%} of the exact gap")
        joint = joint_gap_test(table, alpha=0.05)
        z = [abs(c.statistic) for c in joint.tested]
        lines.append(f"* joint test of the gaps (Holm, family level 0.05): {joint.verdict_line}"
                     + (f"; max |t| = {max(z):.2f}" if z else ""))
    lines += ["", "| N | cost (MC) | cost exact (dt) | gap (MC) | gap exact | eps_N | chaos |", "|---|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append(f"| {int(r.N)} | {r.cost_mean:.6g} ± {r.cost_stderr:.2g} | {r.cost_exact_discrete:.6g} | "
                     f"{r.gap_mean:.4g} ± {r.gap_stderr:.2g} | {r.gap_exact:.4g} | {r.exploitability:.4g} | {r.chaos:.3g} |")
    lines += ["", "Figures: " + ", ".join(p.name for p in figures), ""]
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
