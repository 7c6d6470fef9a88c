"""``beamswarm nash SCENARIO``: the N-player game's exact Nash equilibria beside the mean field limit."""

from __future__ import annotations

from ._common import dump_json, figure_path, load

INFORMATION = ("closed-loop", "open-loop", "both")


def register(sub):
    p = sub.add_parser(
        "nash", help="exact Nash equilibria of the N-player game, beside the mean field limit",
        description="Solve the N-player game's exact Nash equilibrium (closed-loop: feedback on every state; "
                    "open-loop: Pontryagin) at each N and print, per N, its cost J^N_Nash, the mean field "
                    "policy's J^N and exploitability eps_N, the finite-N social optimum, the gaps to the limit "
                    "J_MFG and their fitted orders in N (exact theory, no Monte Carlo; docs/nash.md).",
    )
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/paper.toml")
    p.add_argument("--agents", default="2,5,10,100,1000",
                   help="comma-separated agent counts N >= 2 (default 2,5,10,100,1000)")
    p.add_argument("--information", choices=INFORMATION, default="both",
                   help="which equilibrium (default: both)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PATH", help="write the costs and gaps against N to this figure (PNG)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..nash import nash_scan
    from ..sweeps.core import parse_agents

    scenario = load(args.scenario)
    agents = parse_agents(args.agents)
    plot_path = figure_path(args.plot) if args.plot else None
    information = ("closed-loop", "open-loop") if args.information == "both" else (args.information,)
    scan = nash_scan(scenario.model, agents, information=information, network=scenario.network,
                     scenario=scenario.name)
    if plot_path is not None:
        import matplotlib

        matplotlib.use("Agg")
        from ._common import save_figure

        save_figure(scan.plot(), plot_path)
    t = scan.table
    if args.json:
        print(dump_json({
            "scenario": scenario.name, "information": list(information), "mean_field_policy": scan.policy,
            "poa_limit": scan.poa_limit, "rows": t.to_dict(orient="records"), "notes": list(scan.notes),
            "fits": {k: {"slope": f.slope, "slope_ci": list(f.slope_ci), "constant": float(f.predict(1.0))}
                     for k, f in scan.fits.items()},
            "plot": None if plot_path is None else str(plot_path),
        }))
        return 0
    J_mfg, J_mfc = float(t["cost_mfg"].iloc[0]), float(t["cost_mfc"].iloc[0])
    print(f"scenario  {scenario.name}  ({args.scenario})")
    print(f"limit     J_MFG {J_mfg:.10g}   J_MFC {J_mfc:.10g}   PoA {scan.poa_limit:.6f}   "
          f"(mean field policy: {scan.policy})")
    cols = [("N", "N", "d")]
    if "closed-loop" in information:
        cols += [("cost_nash_exact", "J^N_Nash(CL)", ".10g"), ("nash_gap", "CL - J_MFG", ".4g")]
    if "open-loop" in information:
        cols += [("cost_nash_open_loop_exact", "J^N_Nash(OL)", ".10g"), ("nash_open_loop_gap", "OL - J_MFG", ".4g")]
    cols += [("cost_mean_field_policy", "J^N(mf)", ".10g"), ("mean_field_policy_gap", "mf - J_MFG", ".4g"),
             ("exploitability", "eps_N(mf)", ".4g"), ("cost_social_exact", "J^N_soc", ".10g")]
    if "closed-loop" in information:
        cols += [("mean_field_excess", "mf - Nash", ".4g"), ("poa_nash", "PoA_N", ".6f")]
    rows = [[label for _, label, _ in cols]]
    for _, r in t.iterrows():
        rows.append([format(int(r[c]) if f == "d" else float(r[c]), f) for c, _, f in cols])
    widths = [max(len(row[j]) for row in rows) for j in range(len(cols))]
    for row in rows:
        print("  ".join(v.rjust(w) for v, w in zip(row, widths)))
    for name, fit in scan.fits.items():
        lo, hi = fit.slope_ci
        print(f"order     {name:<22} {fit.slope:+.3f}  [{lo:+.3f}, {hi:+.3f}]  (|{name}| ~ {float(fit.predict(1.0)):.4g} "
              f"N^{fit.slope:.3f}, {fit.n_points} points)")
    for note in scan.notes:
        print(f"note      {note}")
    if plot_path is not None:
        print(f"plot      {plot_path}")
    return 0
