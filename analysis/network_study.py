"""Where does the finite-N gap go to 0 on a graph? J^N_G - J^inf against N for five families.

    python analysis/network_study.py SCENARIO OUT [--sizes 10,20,40,80,160,320] [--policy mfg]
        [--p 0.2] [--log-degree 2] [--ring-degree 4] [--radius 0.3] [--graph-seed 7]
        [--mc-replicates 0] [--mc-steps 50] [--seed 1] [--threads 1]

Families (each drawn at every N from (graph seed, N), isolated agents see themselves):

* ``complete``: today's model, ``J^N - J^inf ~ c/N``;
* ``erdos-renyi(p)``: fixed edge probability, mean degree ``p (N-1)``;
* ``erdos-renyi(log)``: mean degree ``log_degree * ln N``;
* ``ring(d)``: each agent sees its ``d/2`` nearest on each side, fixed degree;
* ``geometric(r)``: positions uniform in the unit square, edges within ``r`` (mean degree grows
  like ``pi r^2 N``).

For every family and N: the exact agent-averaged cost ``J^N_G`` (continuous time, modal
method, beamswarm.exact.graph_exact_cost), the spread over agents (max - min), the mean
degree, and the gap to the policy's mean field limit ``J^inf``; a power-law fit of the gap on
the upper half of the sizes. With ``--mc-replicates R > 0`` the Monte Carlo engine runs each
graph at ``--mc-steps`` beside the exact Euler expectation at that step
(:func:`beamswarm.compare` with ``network``: the mean over agents and, up to 100 agents, every
agent's cost in one joint test, Holm; ``mc_consistent`` its verdict).

Writes OUT/table.csv, OUT/gap_vs_N.png and OUT/report.md.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from beamswarm import load_scenario  # noqa: E402
from beamswarm.exact import exact_cost, graph_exact_cost  # noqa: E402
from beamswarm.network import NetworkSpec  # noqa: E402
from beamswarm.stats import fit_power_law, z_quantile  # noqa: E402


def families(*, p, log_degree, ring_degree, radius, seed):
    """The five families of the study, by label."""
    common = dict(seed=seed, isolated="self")
    return {
        "complete": NetworkSpec(kind="complete"),
        f"erdos-renyi(p={p:g})": NetworkSpec(kind="erdos-renyi", p=p, **common),
        f"erdos-renyi({log_degree:g} ln N)": NetworkSpec(kind="erdos-renyi", log_degree=log_degree, **common),
        f"ring(degree={ring_degree})": NetworkSpec(kind="ring", degree=ring_degree, seed=seed),
        f"geometric(r={radius:g})": NetworkSpec(kind="geometric", radius=radius, **common),
    }


def run_study(scenario, *, sizes, policy="mfg", p=0.2, log_degree=2.0, ring_degree=4, radius=0.3, graph_seed=7,
              mc_replicates=0, mc_steps=50, seed=1, threads=1) -> pd.DataFrame:
    """One row per (family, N): exact gap (continuous), optional Monte Carlo beside the Euler expectation."""
    model = load_scenario(scenario).model
    J_inf = exact_cost(model, policy, n_agents=math.inf).J_population
    J_inf_d = exact_cost(model, policy, n_agents=math.inf, steps=mc_steps).J_population if mc_replicates else np.nan
    rows = []
    for label, spec in families(p=p, log_degree=log_degree, ring_degree=ring_degree, radius=radius,
                                seed=graph_seed).items():
        for N in sizes:
            t0 = time.perf_counter()
            net = spec.build(N)
            ex = graph_exact_cost(model, policy, network=net, times=[0.0, model.T])
            row = {"family": label, "N": N, "mean_degree": net.mean_degree, "isolated": net.n_isolated,
                   "modes": ex.n_modes, "J": ex.J_population, "J_inf": J_inf, "gap": ex.J_population - J_inf,
                   "gap_x_degree": (ex.J_population - J_inf) * net.mean_degree,
                   "J_max": ex.J_max, "J_min": ex.J_min, "spread": ex.J_max - ex.J_min}
            if mc_replicates:
                from beamswarm.comparison import compare

                cmp = compare(model, policy, n_agents=N, replicates=mc_replicates, steps=mc_steps, rng=seed,
                              threads=threads, network=net, exploitability="none")
                res = cmp.simulation
                J_euler = cmp.reference.discrete.J_population   # the exact Euler expectation at mc_steps
                row.update({"gap_exact_euler": J_euler - J_inf_d, "mc_gap": res.cost_mean - J_inf_d,
                            "mc_stderr": res.cost_stderr, "mc_z": cmp.check("cost").z,
                            "mc_consistent": cmp.consistent})
            row["seconds"] = time.perf_counter() - t0
            rows.append(row)
    df = pd.DataFrame(rows)
    df.insert(0, "policy", policy)
    df.insert(0, "scenario", Path(scenario).stem)
    return df


def fits(df) -> pd.DataFrame:
    """Power law ``gap ~ c N^slope`` on the upper half of the sizes of each family."""
    out = []
    for label, g in df.groupby("family", sort=False):
        g = g.sort_values("N")
        upper = g.iloc[len(g) // 2:] if len(g) >= 6 else g
        y = upper["gap"].to_numpy()
        if len(upper) >= 3 and np.all(y > 0):
            f = fit_power_law(upper["N"].to_numpy(float), y)
            out.append({"family": label, "slope": f.slope, "slope_lo": f.slope_ci[0], "slope_hi": f.slope_ci[1],
                        "N_from": int(upper["N"].min()), "gap_last": float(g["gap"].iloc[-1]),
                        "ratio_last": float(g["gap"].iloc[-1] / g["gap"].iloc[-2])})
        else:
            out.append({"family": label, "slope": np.nan, "slope_lo": np.nan, "slope_hi": np.nan,
                        "N_from": int(upper["N"].min()), "gap_last": float(g["gap"].iloc[-1]), "ratio_last": np.nan})
    return pd.DataFrame(out)


def verdict(row) -> str:
    s = row["slope"]
    if not np.isfinite(s):
        return "no power law (gap not positive)"
    if s > -0.15:
        return "does not go to 0 (flat: a graph limit other than J^inf)"
    if s > -0.6:
        return "goes to 0 slowly (like the inverse mean degree, ~1/ln N or slower)"
    return "goes to 0 like 1/N"


def figure(df, level=0.95):
    """The gap against N and against the mean degree, one line per graph family (the figure of
    docs/network_gap_vs_N.png); Monte Carlo points with their ``level`` CI when the table has them."""
    z = z_quantile(level)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    mc = "mc_gap" in df
    for label, g in df.groupby("family", sort=False):
        g = g.sort_values("N")
        line, = ax[0].loglog(g["N"], np.abs(g["gap"]), "o-", label=label)
        ax[1].loglog(g["mean_degree"], np.abs(g["gap"]), "o-", color=line.get_color(), label=label)
        if mc:
            ax[0].errorbar(g["N"], np.abs(g["mc_gap"]), yerr=z * g["mc_stderr"], fmt="x", color=line.get_color(),
                           alpha=0.6)
    ax[0].set_xlabel("number of agents N")
    ax[0].set_ylabel(r"$|J^N_G - J^\infty|$, exact, mean over agents [cost units]")
    ax[1].set_xlabel("mean degree of the graph (neighbours per agent)")
    ax[0].legend(fontsize=8, title="graph family" + (f" (x: Monte Carlo, {level:.0%} CI)" if mc else ""),
                 title_fontsize=8)
    ax[0].set_title("Finite-N gap on a graph, against N")
    ax[1].set_title("the same gaps against the mean degree")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def plot(df, path):
    fig = figure(df)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(df, fit, args) -> str:
    lines = [f"# Finite-N gap on interaction graphs ({Path(args.scenario).name}, policy {args.policy})", "",
             f"J^inf = {df['J_inf'].iloc[0]:.10g} (the policy's mean field limit). Exact J^N_G: agent average, "
             "continuous time, modal method (beamswarm.exact.graph_exact_cost). Graphs drawn at every N from "
             f"(graph seed {args.graph_seed}, N); isolated agents see themselves.", "",
             "| family | N range | gap at largest N | slope (upper half) | 95% CI | verdict |", "|---|---|---|---|---|---|"]
    for _, r in fit.iterrows():
        g = df[df.family == r.family]
        lines.append(f"| {r.family} | {g.N.min()}..{g.N.max()} | {r.gap_last:.4g} | {r.slope:.3f} | "
                     f"[{r.slope_lo:.3f}, {r.slope_hi:.3f}] | {verdict(r)} |")
    big = df[df.mean_degree >= 8]
    if len(big):
        c = big["gap_x_degree"]
        lines += ["", f"Across all families with mean degree >= 8, gap x mean degree = {c.median():.4g} (median; "
                  f"range {c.min():.4g}..{c.max():.4g}): the gap is about c / (mean degree) whatever the graph, so it "
                  "vanishes exactly when the degree grows, at the rate the degree grows (1/N for a fixed p or a fixed "
                  "radius, 1/ln N for a logarithmic degree), and stays put on a ring of fixed degree."]
    lines += ["", "## Table", "", df.drop(columns=["scenario", "policy"]).to_markdown(index=False, floatfmt=".6g")
              if _has_tabulate() else df.to_string(index=False), ""]
    return "\n".join(lines)


def _has_tabulate():
    try:
        import tabulate  # noqa: F401
    except ImportError:
        return False
    return True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("out")
    ap.add_argument("--sizes", default="10,20,40,80,160,320")
    ap.add_argument("--policy", default="mfg")
    ap.add_argument("--p", type=float, default=0.2)
    ap.add_argument("--log-degree", type=float, default=2.0)
    ap.add_argument("--ring-degree", type=int, default=4)
    ap.add_argument("--radius", type=float, default=0.3)
    ap.add_argument("--graph-seed", type=int, default=7)
    ap.add_argument("--mc-replicates", type=int, default=0)
    ap.add_argument("--mc-steps", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    df = run_study(args.scenario, sizes=sizes, policy=args.policy, p=args.p, log_degree=args.log_degree,
                   ring_degree=args.ring_degree, radius=args.radius, graph_seed=args.graph_seed,
                   mc_replicates=args.mc_replicates, mc_steps=args.mc_steps, seed=args.seed, threads=args.threads)
    fit = fits(df)
    df.to_csv(out / "table.csv", index=False, float_format="%.17g")
    plot(df, out / "gap_vs_N.png")
    (out / "report.md").write_text(report(df, fit, args))
    print(fit.assign(verdict=[verdict(r) for _, r in fit.iterrows()]).to_string(index=False))
    print(f"wrote {out / 'report.md'}, {out / 'table.csv'}, {out / 'gap_vs_N.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
