"""The N-player game's own Nash equilibrium against its mean field limit: which finite-N error is large.

    python analysis/nplayer_study.py OUT [SCENARIO ...] [--agents 2,3,5,...] [--fit-from 10]
        [--figure FILE]

For each scenario (default: the paper's transceivers with their own LoS, the shared LoS, and the
Carmona-Fouque-Sun systemic-risk model, whose N-player equilibrium has a closed form) and each N,
exactly (no Monte Carlo; beamswarm.nash.nash_scan, docs/nash.md):

* the Nash gap ``J^N_Nash - J_MFG``, closed- and open-loop: how far the limit is from the value N
  players reach in their own equilibrium;
* the mean field policy's gap ``J^N(mf) - J_MFG``: what the limit policy costs among N players;
* its exploitability ``eps_N``: what one player gains by best responding;
* how far the equilibrium gains are from the mean field feedback, ``max_t |K_self - R^{-1}B'phi|``
  and ``max_t |K_others - R^{-1}B'K|`` relative to the mean field gains.

Each is fitted as ``c N^order`` on ``N >= --fit-from`` (exact values: least squares on log-log axes,
Student's t interval from the residuals; the leading constant also as ``N^|order| x`` the value at
the largest N). Writes OUT/nplayer_study.csv (one row per scenario and N), OUT/fits.csv,
OUT/report.md and the figure (OUT/nplayer_gap_vs_N.png, or --figure).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from beamswarm import load_scenario  # noqa: E402
from beamswarm.nash import nash_equilibrium, nash_scan  # noqa: E402
from beamswarm.nash.scan import gap_fits  # noqa: E402
from beamswarm.plotting import plot_nash_vs_n  # noqa: E402
from beamswarm.sweeps.core import parse_agents  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIOS = [ROOT / "scenarios" / f"{name}.toml" for name in ("paper", "shared_los", "systemic_risk")]
DEFAULT_AGENTS = "2,3,5,10,20,50,100,200,500,1000,10000,100000"


def gain_distances(model, N) -> dict:
    """``max_t |K - K_limit| / max_t |K_limit|`` of both gains, closed and open loop."""
    out = {}
    for info, tag in (("closed-loop", ""), ("open-loop", "_open_loop")):
        eq = nash_equilibrium(model, N, information=info)
        for key in ("self", "others"):
            K, KL = getattr(eq, f"K_{key}"), getattr(eq, f"K_{key}_limit")
            out[f"gain_{key}{tag}"] = float(np.max(np.abs(K - KL)) / max(np.max(np.abs(KL)), 1e-300))
    return out


def study(path, agents, fit_from):
    scenario = load_scenario(path)
    model = scenario.model
    scan = nash_scan(model, agents, scenario=scenario.name)
    table = scan.table.copy()
    gains = pd.DataFrame([gain_distances(model, int(N)) for N in table["N"]])
    table = pd.concat([table, gains], axis=1)
    table.insert(0, "scenario", scenario.name)
    tail = table[table["N"] >= fit_from]
    fits = gap_fits(tail)
    for col in ("gain_self", "gain_others"):
        y = tail[col].to_numpy(dtype=float)
        if np.sum(np.isfinite(y) & (y > 0)) >= 3:
            fits[col] = gap_fits(tail.assign(exploitability=tail[col]))["exploitability"]
    rows = []
    N_max = float(tail["N"].max())
    for col, fit in fits.items():
        last = float(tail.loc[tail["N"] == N_max, col].iloc[0])
        rows.append({"scenario": scenario.name, "quantity": col, "order": fit.slope, "order_ci_low": fit.slope_ci[0],
                     "order_ci_high": fit.slope_ci[1], "constant_fit": float(fit.predict(1.0)),
                     "N_max": N_max, "N_times_value_at_N_max": last * N_max, "N2_times_value_at_N_max": last * N_max ** 2,
                     "fit_from_N": fit_from, "points": fit.n_points})
    return scenario, scan, table, pd.DataFrame(rows), fits


def figure(results, fit_from):
    fig, axes = plt.subplots(2, len(results), figsize=(5.4 * len(results), 8.2), squeeze=False)
    for j, (scenario, scan, table, _, fits) in enumerate(results):
        plot_nash_vs_n(scan.table, axes[:, j], fits=fits, title=scenario.name)
        axes[1, j].set_title(f"{scenario.name}: the finite-N errors (orders fitted on N >= {fit_from})", fontsize=10)
        for ax in axes[:, j]:
            for t in ax.get_legend().get_texts():
                t.set_fontsize(6.5)
    fig.tight_layout()
    return fig


def _row(table, N, col):
    r = table[table["N"] == N]
    return float(r[col].iloc[0]) if len(r) else math.nan


def report(results, fits, agents, fit_from, figure_path) -> str:
    lines = ["# The N-player Nash equilibrium against its mean field limit", "",
             f"Exact theory (beamswarm.nash, docs/nash.md); N = {', '.join(str(a) for a in agents)}; orders fitted on "
             f"N >= {fit_from}.", "", f"![costs and finite-N errors against N]({figure_path.name})", ""]
    for scenario, scan, table, _, _ in results:
        f = fits[fits["scenario"] == scenario.name].set_index("quantity")
        lines += [f"## {scenario.name}", "",
                  f"J_MFG = {scan.table['cost_mfg'].iloc[0]:.10g}, J_MFC = {scan.table['cost_mfc'].iloc[0]:.10g}, "
                  f"PoA = {scan.poa_limit:.6f}; mean field policy `{scan.policy}`.", "",
                  "| N | J^N_Nash - J_MFG (CL) | (OL) | J^N(mf) - J_MFG | eps_N(mf) | J^N(mf) - J^N_Nash | PoA_N | "
                  "gain K_self vs mf | K_others vs mf |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for _, r in table.iterrows():
            lines.append(f"| {int(r['N'])} | {r['nash_gap']:.5g} | {r['nash_open_loop_gap']:.5g} | "
                         f"{r['mean_field_policy_gap']:.5g} | {r['exploitability']:.4g} | {r['mean_field_excess']:.5g} | "
                         f"{r['poa_nash']:.6f} | {r['gain_self']:.3g} | {r['gain_others']:.3g} |")
        lines += ["", f"| quantity | fitted order [95% CI] | c of c N^order | N x value at N = {f['N_max'].iloc[0]:g} | "
                      f"N^2 x value there |", "|---|---|---|---|---|"]
        for q, r in f.iterrows():
            lines.append(f"| {q} | {r['order']:.4f} [{r['order_ci_low']:.4f}, {r['order_ci_high']:.4f}] | "
                         f"{r['constant_fit']:.5g} | {r['N_times_value_at_N_max']:.5g} | {r['N2_times_value_at_N_max']:.5g} |")
        lines.append("")
        for N in (10, 100):
            g, mf, eps = (_row(table, N, c) for c in ("nash_gap", "mean_field_policy_gap", "exploitability"))
            if math.isfinite(g):
                lines.append(f"At N = {N}: |Nash gap| = {abs(g):.4g}, {abs(g) / abs(mf):.3g} x the mean field "
                             f"policy's |J^N - J_MFG| ({abs(mf):.4g}) and {abs(g) / eps:.3g} x eps_N ({eps:.4g}).")
        lines.append("")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", help="output folder")
    ap.add_argument("scenarios", nargs="*", help="scenario files (default: paper, shared_los, systemic_risk)")
    ap.add_argument("--agents", default=DEFAULT_AGENTS, help=f"agent counts (default {DEFAULT_AGENTS})")
    ap.add_argument("--fit-from", type=int, default=10, help="fit the orders on N >= this (default 10)")
    ap.add_argument("--figure", default=None, help="where to write the figure (default OUT/nplayer_gap_vs_N.png)")
    args = ap.parse_args(argv)
    agents = parse_agents(args.agents)
    if sum(a >= args.fit_from for a in agents) < 3:
        ap.error(f"--fit-from {args.fit_from}: fewer than 3 agent counts to fit")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = [study(p, agents, args.fit_from) for p in (args.scenarios or DEFAULT_SCENARIOS)]
    tables = pd.concat([r[2] for r in results], ignore_index=True)
    fits = pd.concat([r[3] for r in results], ignore_index=True)
    tables.to_csv(out / "nplayer_study.csv", index=False, float_format="%.17g")
    fits.to_csv(out / "fits.csv", index=False, float_format="%.17g")
    fig_path = Path(args.figure) if args.figure else out / "nplayer_gap_vs_N.png"
    fig = figure(results, args.fit_from)
    fig.savefig(fig_path, dpi=90)
    plt.close(fig)
    text = report(results, fits, agents, args.fit_from, fig_path)
    (out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
