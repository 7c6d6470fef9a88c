"""Deterministic-eta versus measured-mean feedback when the line of sight is shared.

    python analysis/shared_los_study.py scenarios/azel.toml OUT [--agents N] [--replicates R]
        [--steps K] [--seed S] [--threshold TAU] [--policies mfg,mfg-feedback,mfc,mfc-feedback]
        [--angle-unit mrad] [--time-unit s] [--threads 1]

With a shared line of sight (LoS) the LoS noise is common noise ``W^0``: the population mean
``xbar_t`` is random. The paper's feedback ``mfg``, ``u = -R^{-1}B'(phi x + chi_t)`` with the
deterministic ``chi_t = K_t eta_t``, is compared with ``mfg-feedback``, whose offset
``K_t xbar^{-k}_t`` uses the measured mean of the others (the equilibrium with common noise),
and likewise ``mfc`` with ``mfc-feedback``.

For each policy: expected cost per agent, RMS tracking error ``sqrt(E|theta|^2)`` of
``theta = C x`` (at ``T`` and over ``[0, T]``), mean received-power factor
``E exp(-2|theta|^2/divergence^2)`` (at ``T`` and over ``[0, T]``) and the outage
probability ``P(power_T < tau) = P(|theta_T|^2 > -divergence^2 ln(tau)/2)``. Monte Carlo
(Euler-Maruyama, ``K`` steps, all policies driven by the same random numbers) stands beside
the exact expectation of that Euler estimator (``beamswarm.exact.exact_cost(..., steps=K)``,
no dt bias) and, for the outage, the exact Gaussian tail (``beamswarm.link``: Imhof's formula
for ``p > 1``, two normal tails for ``p = 1``). Standard errors come from per-replicate values: agents
of one replicate share the LoS, so they are correlated and are not independent samples.

The study is ``beamswarm.link.link_study``; the report's prose is in shared_los_study.md.in.
Writes OUT/report.md, OUT/table.csv, OUT/power_over_time.png and OUT/rms_over_time.png.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from beamswarm import POLICIES, load_scenario  # noqa: E402
from beamswarm.exact import offset_error  # noqa: E402
from beamswarm.defaults import DEFAULT_ALPHA  # noqa: E402
from beamswarm.link import STUDY_QUANTITIES, link_study  # noqa: E402
from beamswarm.plotting import plot_levels_and_differences  # noqa: E402

DEFAULT_POLICIES = "mfg,mfg-feedback,mfc,mfc-feedback"
#: Family level of the joint (Holm) test of Monte Carlo against exact values.
ALPHA = DEFAULT_ALPHA
QUANTITIES = STUDY_QUANTITIES
#: The report's prose, in named blocks (see the file's first line).
TEMPLATE = Path(__file__).with_name("shared_los_study.md.in")


def text_blocks(path=TEMPLATE, max_bytes=1 << 16) -> dict:
    """``{name: text}`` of the blocks ``<!-- name -->`` of the template (each without its last newline)."""
    if path.stat().st_size > max_bytes:
        raise ValueError(f"{path}: larger than {max_bytes} bytes")
    parts = re.split(r"^<!-- (\w+) -->\n", path.read_text(encoding="utf-8"), flags=re.M)
    return {name: text[:-1] for name, text in zip(parts[1::2], parts[2::2])}


def named_lines(block, **fields) -> dict:
    """``{key: text}`` of a block of ``key: text`` lines, each text formatted with ``fields``."""
    return dict((k, v.format(**fields)) for k, v in (line.split(": ", 1) for line in block.splitlines()))


def markdown_table(header, rows) -> list:
    """Lines of a markdown table: ``header`` (cell texts) and ``rows`` (lists of cell texts)."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def _fmt(v, digits=6):
    return "" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}g}"


def _table_rows(df, labels, policies, digits=6):
    """Report rows ``quantity | policy | MC ± s.e. | exact | z | continuous`` of ``policies``, by quantity."""
    rows = df.set_index(["policy", "quantity"])
    return [[labels[q], p, f"{_fmt(r.mc, digits)} ± {_fmt(r.mc_stderr, 2)}", _fmt(r.exact, digits),
             f"{r.statistic:+.2f}" if np.isfinite(r.statistic) else "-", r.status, _fmt(r.exact_continuous, digits)]
            for q in QUANTITIES for p in policies for r in [rows.loc[(p, q)]]]


def _verdict(v, short):
    """One clause: is policy ``a`` better or worse on ``v.quantity``, and does Monte Carlo resolve it."""
    mc = f"Monte Carlo: {v.mc.value:+.3g} ± {v.mc.stderr:.2g}"
    if v.worse is None:
        return f"{short[v.quantity]} equal ({mc})"
    return (f"{short[v.quantity]} {'worse' if v.worse else 'better'} by {abs(v.exact):.3g} "
            f"({'resolved' if v.resolved else 'not resolved'} by {mc})")


def discussion(study, blocks) -> list:
    """The report's bullets on each pair and on ``mfg``; every number in them comes from this run."""
    out, short = [], named_lines(blocks["short"])
    for a, b in study.pairs():
        verdicts = study.pair_verdicts(a, b)
        out.append(blocks["pair_bullet"].format(
            a=a, b=b, verdicts="; ".join(_verdict(v, short) for v in verdicts),
            rel=abs(verdicts[0].exact) / study.exact_values[b]["cost"]))
    if ("mfg", "mfg-feedback") not in study.pairs():
        return out
    if study.eps_N:
        eq = study.eps_inf["mfg"] <= 1e-9 * abs(study.continuous_values["mfg"]["cost"])
        out.append(blocks["exploitability_bullet"].format_map(
            {**vars(study), "conclusion": blocks["equilibrium_at_inf" if eq else "not_equilibrium"]}))
    off = offset_error(study.model, study.exact["mfg"])
    out.append(blocks["size_bullet"].format(rms=off.rms, mean_gain=off.mean_gain, state_gain=off.state_gain,
                                            gain_ratio=off.mean_gain / off.state_gain))
    dt_bias = study.exact_values["mfg"]["cost"] - study.continuous_values["mfg"]["cost"]
    gap = abs(study.exact_values["mfg"]["cost"] - study.exact_values["mfg-feedback"]["cost"])
    se = study.mc["mfg"]["cost"].stderr
    if gap > 0:
        out.append(blocks["scale_bullet"].format(steps=study.steps, dt_bias=dt_bias, bias_ratio=abs(dt_bias) / gap,
                                                 gap=gap, se=se, se_ratio=se / gap))
    return out


def report(scenario, study, df, *, angle_unit, time_unit, figures) -> str:
    """The markdown report: the prose of :data:`TEMPLATE` around the tables of ``df``."""
    blocks, model = text_blocks(), study.model
    labels = named_lines(blocks["labels"], unit=angle_unit, tau=study.tau)
    check = study.joint_test(ALPHA)
    untested = check.not_testable
    left_out = blocks["left_out"].format(untested=len(untested), which=", ".join(
        f"{c.component} {c.quantity}" for c in untested)) if untested else ""
    lines = [blocks["header"].format(
        **vars(study), stem=Path(scenario).stem, scenario=scenario, dt=model.T / study.steps, time_unit=time_unit,
        divergence=model.divergence, angle_unit=angle_unit, check=check, tested=len(check.tested),
        rejected=len(check.rejected), left_out=left_out, verdict=check.verdict_line)]
    head = ["quantity", "policy", "Monte Carlo ± s.e.", "exact (Euler, K)", "statistic", "check", "exact (continuous)"]
    lines += markdown_table(head, _table_rows(df, labels, study.policies))
    if study.pairs():
        head[1] = "difference"
        lines += [blocks["pairs"].format()] + markdown_table(
            head, _table_rows(df, labels, [f"{a} - {b}" for a, b in study.pairs()], digits=4))
    if study.eps_N:
        lines += [blocks["exploitability"].format()] + markdown_table(
            ["policy", f"eps_N (N = {study.n_agents})", "eps_inf"],
            [[p, f"{study.eps_N[p]:.4g}", f"{study.eps_inf[p]:.4g}"] for p in study.policies])
    lines += [blocks["discussion"].format()] + discussion(study, blocks)
    lines.append(blocks["closing"].format(
        common=blocks["common_same" if study.common_numbers else "common_differ"],
        figures=", ".join(f"`{Path(p).name}`" for p in figures)))
    return "\n".join(lines)


def over_time_figure(scenario, study, kind, *, angle_unit, time_unit):
    """Levels for every policy (top) and deterministic - measured differences (bottom)."""
    times, levels, differences = study.paths(kind)
    what, ylabel, dlabel = {
        "power": ("received-power factor", "mean power factor E exp(-2|theta|^2/div^2)  [dimensionless]",
                  "difference in mean power factor  [dimensionless]"),
        "rms": ("RMS tracking error", f"RMS tracking error sqrt(E|theta|^2)  [{angle_unit}]",
                f"difference in RMS error  [{angle_unit}]")}[kind]
    return plot_levels_and_differences(
        times, levels, differences, ylabel=ylabel, difference_label=dlabel, xlabel=f"time t  [{time_unit}]",
        exact_label=f"exact (Euler, K={study.steps})",
        title=f"{Path(scenario).stem}: {what}, N={study.n_agents}, R={study.replicates} replicates")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", help="scenario file with a shared LoS, e.g. scenarios/azel.toml")
    ap.add_argument("out", help="output folder")
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--replicates", type=int, default=400)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threshold", type=float, default=0.5, help="outage threshold tau on the power factor")
    ap.add_argument("--policies", default=DEFAULT_POLICIES)
    ap.add_argument("--angle-unit", default="angle units", help="label of theta's unit (mrad for azel)")
    ap.add_argument("--time-unit", default="time units", help="label of the time unit (s for azel)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    if not 0.0 < args.threshold < 1.0:
        ap.error(f"--threshold: expected 0 < tau < 1, got {args.threshold:g}")
    if not policies or any(p not in POLICIES for p in policies):
        ap.error(f"--policies: expected a comma-separated subset of {', '.join(POLICIES)}, got {args.policies!r}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    study = link_study(load_scenario(args.scenario).model, policies, n_agents=args.agents, replicates=args.replicates,
                       steps=args.steps, rng=args.seed, tau=args.threshold, threads=args.threads)
    df = study.table(ALPHA)
    df.insert(0, "scenario", Path(args.scenario).stem)
    df.to_csv(out / "table.csv", index=False)
    figures = []
    for kind in ("power", "rms"):
        fig = over_time_figure(args.scenario, study, kind, angle_unit=args.angle_unit, time_unit=args.time_unit)
        figures.append(out / f"{kind}_over_time.png")
        fig.savefig(figures[-1], dpi=130)
        plt.close(fig)
    text = report(args.scenario, study, df, angle_unit=args.angle_unit, time_unit=args.time_unit, figures=figures)
    (out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
