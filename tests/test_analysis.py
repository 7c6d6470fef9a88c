"""Smoke runs of the analysis scripts at a tiny size, headless."""

import runpy
import sys

import numpy as np
import pytest


def run_script(root, name, *args):
    argv = sys.argv
    sys.argv = [name, *map(str, args)]
    try:
        with pytest.raises(SystemExit) as exc:
            runpy.run_path(str(root / "analysis" / name), run_name="__main__")
        assert exc.value.code == 0
    finally:
        sys.argv = argv


def test_reproduce_paper_smoke(root, tmp_path, capsys):
    run_script(root, "reproduce_paper.py", root / "scenarios" / "paper.toml", tmp_path, "--steps", "100")
    for f in ("fig4_mfc_fixed_point_x1.png", "fig5_mfc_fixed_point_x2.png", "fig6_mfg_newton_x1.png",
              "fig7_mfg_newton_x2.png", "report.md", "table1.csv"):
        assert (tmp_path / f).stat().st_size > 0, f
    report = (tmp_path / "report.md").read_text()
    assert "1.0921" in report and "Table I" in report


def test_convergence_study_smoke(root, tmp_path, capsys):
    run_script(root, "convergence_study.py", root / "scenarios" / "consensus.toml", tmp_path,
               "--agents", "2,4,8", "--replicates", "20", "--steps", "10")
    report = (tmp_path / "report.md").read_text()
    assert "joint test" in report and (tmp_path / "gap_vs_N.png").exists()


def test_result_plots(tmp_path):
    """plot() of the Monte Carlo, exact and solver results draws labelled axes (headless)."""
    from beamswarm import load_scenario, solve
    from beamswarm.engine import simulate
    from beamswarm.exact import exact_cost

    from conftest import ROOT

    model = load_scenario(ROOT / "scenarios" / "scalar.toml").model
    for res in (simulate(model, "mfg", n_agents=3, replicates=4, steps=10, rng=0),
                exact_cost(model, "mfg", n_agents=3, steps=10), solve(model, concept="mfg", steps=50)):
        axes = np.atleast_1d(res.plot())
        for ax in axes:
            assert ax.get_ylabel() and "[" in ax.get_ylabel(), ax.get_ylabel()     # a label with its unit
        assert axes[-1].get_xlabel() == "time t [s]"
        axes[0].figure.savefig(tmp_path / "p.png")


def readme_figures(root) -> set:
    """The names of the images README.md and docs/*.md show (each must lie in docs/ and exist)."""
    import re

    shown = set()
    for doc in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", doc.read_text()):
            path = (doc.parent / target).resolve()
            assert path.parent == (root / "docs").resolve(), f"{doc.name}: image {target} is not under docs/"
            assert path.exists(), f"{doc.name}: image {target} is missing"
            shown.add(path.name)
    return shown


def test_figures_script_knows_every_readme_figure(root):
    """analysis/figures.py's table of figures is exactly the images README.md and docs/*.md show
    (that it draws each of them is the slow test below, run in CI's second step)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("figures_script", root / "analysis" / "figures.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    shown = readme_figures(root)
    assert set(script.FIGURES) == shown, (f"in the script but not shown: {sorted(set(script.FIGURES) - shown)}; "
                                          f"shown but not in the script: {sorted(shown - set(script.FIGURES))}")


@pytest.mark.slow
def test_figures_script_draws_every_readme_figure(root, tmp_path):
    """analysis/figures.py (tiny sizes, headless) writes every image README.md and docs/*.md show
    from docs/, and draws nothing else: no README figure can go stale."""
    import subprocess

    shown = readme_figures(root)
    env = dict(__import__("os").environ, MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, str(root / "analysis" / "figures.py"), "--tiny", "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    drawn = {p.name for p in tmp_path.glob("*.png")}
    assert drawn == shown, f"drawn but not shown: {sorted(drawn - shown)}; shown but not drawn: {sorted(shown - drawn)}"
    assert all((tmp_path / n).stat().st_size > 10_000 for n in drawn)
