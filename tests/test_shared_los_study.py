"""Smoke run of analysis/shared_los_study.py at a tiny size (headless).

The library it uses is tested in tests/test_link.py (link metrics, exact outage, estimates)
and tests/test_exact.py (exact moments).
"""

import importlib.util
import sys

import numpy as np
import pandas as pd
import pytest


@pytest.fixture(scope="module")
def study_module(root):
    name = "shared_los_study"
    spec = importlib.util.spec_from_file_location(name, root / "analysis" / "shared_los_study.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(name, None)


def test_script_smoke(study_module, root, tmp_path):
    out = tmp_path / "study"
    rc = study_module.main([str(root / "scenarios" / "azel.toml"), str(out), "--agents", "5", "--replicates", "20",
                            "--steps", "10", "--seed", "3", "--policies", "mfg,mfg-feedback", "--angle-unit", "mrad",
                            "--time-unit", "s"])
    assert rc == 0
    for name in ("report.md", "table.csv", "power_over_time.png", "rms_over_time.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    text = (out / "report.md").read_text()
    for pol in ("mfg", "mfg-feedback"):
        assert f"| {pol} |" in text, pol
    assert "mfg - mfg-feedback" in text
    df = pd.read_csv(out / "table.csv")
    assert set(df["policy"]) >= {"mfg", "mfg-feedback", "mfg - mfg-feedback"}
    rows = df[df["quantity"].isin(study_module.QUANTITIES)]
    assert np.all(np.isfinite(rows["mc"])) and np.all(np.isfinite(rows["exact"]))
    # the pathwise difference rows are the differences of the policy rows
    for col in ("mc", "exact"):
        a = rows[rows["policy"] == "mfg"].set_index("quantity")[col]
        b = rows[rows["policy"] == "mfg-feedback"].set_index("quantity")[col]
        d = rows[rows["policy"] == "mfg - mfg-feedback"].set_index("quantity")[col]
        np.testing.assert_allclose(d, a - b, rtol=1e-12, atol=1e-15)


def test_script_refuses_bad_threshold(study_module, root, tmp_path):
    with pytest.raises(SystemExit) as exc:
        study_module.main([str(root / "scenarios" / "azel.toml"), str(tmp_path), "--threshold", "1.5"])
    assert exc.value.code == 2


def test_report_template_has_every_block(study_module):
    blocks = study_module.text_blocks()
    assert set(blocks) >= {"labels", "short", "header", "left_out", "pairs", "exploitability", "discussion",
                           "pair_bullet", "exploitability_bullet", "not_equilibrium", "equilibrium_at_inf",
                           "size_bullet", "scale_bullet", "closing", "common_same", "common_differ"}
    assert set(study_module.named_lines(blocks["labels"], unit="mrad", tau=0.5)) == set(study_module.QUANTITIES)
    assert set(study_module.named_lines(blocks["short"])) == set(study_module.QUANTITIES)
    with pytest.raises(ValueError, match="larger than"):
        study_module.text_blocks(max_bytes=100)


def test_plot_levels_and_differences_draws_arrays():
    from beamswarm.plotting import plot_levels_and_differences

    t = np.linspace(0.0, 1.0, 5)
    one = (np.ones(5), 0.1 * np.ones(5), np.ones(5))
    fig = plot_levels_and_differences(t, {"a": one, "b": one}, {("a", "b"): (0 * t, 0.1 + 0 * t, 0 * t)},
                                      ylabel="y", difference_label="dy", title="T", xlabel="t [s]")
    top, bottom = fig.axes
    assert top.get_title() == "T" and bottom.get_xlabel() == "t [s]"
    assert len(top.get_lines()) == 4 and len(bottom.get_lines()) == 3   # MC + exact per series; + zero line
    assert top.get_lines()[0].get_color() == bottom.get_lines()[0].get_color()   # a - b in the colour of a
