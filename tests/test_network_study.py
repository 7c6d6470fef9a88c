"""Smoke run of analysis/network_study.py at a tiny size (headless); the theory it uses is tested
in tests/test_exact_graph.py."""

import importlib.util
import sys

import pandas as pd


def test_script_smoke(root, tmp_path):
    name = "network_study"
    spec = importlib.util.spec_from_file_location(name, root / "analysis" / "network_study.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
        out = tmp_path / "study"
        assert mod.main([str(root / "scenarios" / "paper.toml"), str(out), "--sizes", "6,8,12", "--ring-degree", "2",
                         "--radius", "0.5"]) == 0
    finally:
        sys.modules.pop(name, None)
    for f in ("report.md", "table.csv", "gap_vs_N.png"):
        assert (out / f).stat().st_size > 0, f
    df = pd.read_csv(out / "table.csv")
    assert set(df.family.str.split("(").str[0]) == {"complete", "erdos-renyi", "ring", "geometric"}
    ring = df[df.family.str.startswith("ring")]
    assert ring.gap.min() > 0.9 * ring.gap.max()   # a ring of fixed degree: no decay in N
    complete = df[df.family == "complete"].sort_values("N")
    assert complete.gap.is_monotonic_decreasing
    assert "| complete |" in (out / "report.md").read_text()


def test_script_smoke_with_monte_carlo(root, tmp_path):
    """``--mc-replicates``: the engine on every graph beside the exact Euler expectation (compare(network=))."""
    name = "network_study_mc"
    spec = importlib.util.spec_from_file_location(name, root / "analysis" / "network_study.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
        out = tmp_path / "study"
        assert mod.main([str(root / "scenarios" / "paper.toml"), str(out), "--sizes", "6,8,12", "--ring-degree", "2",
                         "--radius", "0.5", "--mc-replicates", "40", "--mc-steps", "10", "--seed", "5"]) == 0
    finally:
        sys.modules.pop(name, None)
    df = pd.read_csv(out / "table.csv")
    assert df.mc_stderr.gt(0).all() and df.mc_z.abs().lt(6).all()
    assert df.mc_consistent.all(), df[["family", "N", "mc_z"]]   # seed 5, alpha 0.01 per comparison
