"""The Fig. 7 / Fig. 8 reproductions in a small quick mode: they run and show the paper's trends."""

import numpy as np

from rfcompass.experiments.fig78 import run_fig7, run_fig8
from rfcompass.experiments.partition_figs import fig7, fig8


def test_fig7_error_falls_with_moves():
    res = fig7(runs=25, max_moves=4, robot_tags=9, part_tags=4, motion="reposition", seed=3)
    med = [res[n].summary()["centre_median_cm"] for n in range(1, 5)]
    assert med[3] < med[0] / 2
    yaw = [res[n].summary()["yaw_median_deg"] for n in range(1, 5)]
    assert yaw[3] < yaw[0]


def test_fig8_consensus_beats_relaxing_every_row(tmp_path):
    text, res = run_fig8(runs=6, moves=3, out=tmp_path)
    assert "relax all rows" in text and "paper" in text
    ours = np.median(res[(6, 2, "reposition")].centre)
    relaxed = np.median(res["relax_all"].centre)
    assert ours < relaxed


def test_fig7_table_and_plots(tmp_path):
    text, _ = run_fig7(runs=3, max_moves=2, out=tmp_path)
    assert text.count("| 6/2") == 4 and text.count("| 9/4") == 4
    from rfcompass.experiments.tables import can_plot

    if can_plot():
        assert (tmp_path / "fig7_centre.png").stat().st_size > 1000


def test_fig8_active_motion_runs():
    errs = fig8(runs=4, moves=2, motion="active", seed=1)
    assert len(errs.centre) == 4 and sum(errs.flipped) > 0
