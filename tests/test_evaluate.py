"""Integration test of the evaluation entry point: a ``--quick`` run writes the table and every figure."""

from __future__ import annotations

import csv
import math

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
    assert all(math.isfinite(float(r["final_H_over_HCVT_mean"])) for r in rows)
    assert rows[0]["final_mass_error_pct_mean"] not in ("", "nan")  # the adaptive controller keeps an estimate
    markdown = (out / "results.md").read_text()
    assert "| policy |" in markdown and "adaptive" in markdown and "information" in markdown
    for name in FIGURES:
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, name


def test_stress_episode_passes_a_short_run():
    row = stress_episode("default", 7, 15)
    assert row["passed"], row


def test_the_paper_controller_ends_within_5_percent_of_the_cvt_in_still_water():
    """The headline result, on one full still-water episode: the controller's final H ≤ 1.05 H_CVT (measured
    1.003 over 20 seeds). H_CVT is Lloyd's best from 4 random starts and from the controller's own end.
    """
    from baselines.episodes import make_env, run_episode
    from baselines.references import reference_task, solve_reference

    record = run_episode("still_water", {}, "adaptive", seed=0)
    env = make_env("still_water", {})
    task = reference_task(env.config, env.grid, record.density_grid, record.current[-1], float(record.times[-1]))
    reference = solve_reference(task, restarts=4, iterations=100, warm_starts=record.final_positions[None])
    ratio = record.cost[-1] / reference.cost
    assert not record.failed and record.times[-1] == 400.0
    assert 0.98 < ratio <= 1.05, ratio
    drift = run_episode("still_water", {}, "drift", seed=0)
    assert drift.cost[-1] / reference.cost > 1.5  # the bound separates: a fleet that does nothing fails it
