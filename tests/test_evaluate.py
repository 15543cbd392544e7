"""Integration test of the evaluation entry point: a ``--quick`` run writes the table and every figure."""

from __future__ import annotations

import csv

from baselines.evaluate import TABLE_COLUMNS, main
from baselines.stress import stress_episode

FIGURES = (
    "fig2_partitions.png",
    "fig4_estimated_density.png",
    "fig5_cell_mass_error.png",
    "fig6_trajectories.png",
    "fig7_e_beta.png",
    "fig8_inputs.png",
    "theta_hat.png",
    "cost_ratio.png",
    "episode.gif",
)
POLICIES = ["adaptive", "adaptive_descent", "lloyd_estimate", "lloyd_clairvoyant", "drift", "random"]


def test_quick_evaluation_writes_the_table_and_the_figures(tmp_path):
    out = tmp_path / "quick"
    status = main(["--quick", "--scenario", "still_water", "--out", str(out), "--workers", "2", "--frame-every", "10"])
    assert status == 0
    with open(out / "results.csv") as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames) == TABLE_COLUMNS
        rows = list(reader)
    assert [r["policy"] for r in rows] == POLICIES
    assert all(r["n_seeds"] == "2" and r["failures"] == "0" for r in rows)
    assert all(0.5 < float(r["final_H_over_HCVT_mean"]) < 100 for r in rows)
    assert rows[0]["final_mass_error_pct_mean"] not in ("", "nan")  # the adaptive controller keeps an estimate
    markdown = (out / "results.md").read_text()
    assert "| policy |" in markdown and "adaptive" in markdown and "information" in markdown
    for name in FIGURES:
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, name


def test_stress_episode_passes_a_short_run():
    row = stress_episode("default", 7, 15)
    assert row["passed"], row
