"""What the figures show a reader: every axis says what it plots, lines that would
lie on top of each other are drawn so both show, the lap plot draws the lane edges.
The figures are captured just before they are written."""

from __future__ import annotations

import pytest

pytest.importorskip("matplotlib")

import agents.evaluate as ev  # noqa: E402
import agents.plotting as plotting  # noqa: E402
import bicycle_env.studies.report as report  # noqa: E402


class AxesSnapshot:
    """What one axes shows, copied before the figure is saved (and cleared)."""

    def __init__(self, ax):
        self.ylabel, self.title, self.ylim = ax.get_ylabel(), ax.get_title(), ax.get_ylim()
        self.lines = [LineSnapshot(line) for line in ax.lines]


class LineSnapshot:
    def __init__(self, line):
        self.label, self.marker = line.get_label(), line.get_marker()
        self.ydata = [float(y) for y in line.get_ydata()]
        self.width, self.style = line.get_linewidth(), str(line.get_linestyle())


def capture(monkeypatch, module, attribute="_save"):
    """Replace ``module._save`` with one that keeps a snapshot of each figure's axes
    (by file name) before saving as usual."""
    figures = {}
    original = getattr(module, attribute)

    def keep(fig, where, name_or_title):
        figures[str(name_or_title) if module is report else "lap"] = [AxesSnapshot(ax) for ax in fig.axes]
        return original(fig, where, name_or_title)

    monkeypatch.setattr(module, attribute, keep)
    return figures


def test_report_figures_label_every_axis_and_show_the_iso4138_run(tmp_path, monkeypatch):
    figures = capture(monkeypatch, report)
    report.generate(tmp_path, progress=False)
    assert len(figures) == 10
    for name, axes in figures.items():
        for ax in axes:
            label = ax.ylabel
            assert label and label.lower() != "value", (name, ax.title)
    iso4138 = figures["fig_iso4138.png"]
    # the simulated ramp is drawn with markers, and its residual from theory has a panel
    steer_panel = next(ax for ax in iso4138 if "Front steer" in ax.ylabel)
    simulated = next(line for line in steer_panel.lines if "simulated" in line.label)
    assert simulated.marker not in (None, "None", "")
    assert any("theory" in ax.ylabel for ax in iso4138)
    # braking in a turn: the yaw rate beside the one that keeps the initial path, and the axle loads
    yaw_panel = figures["fig_iso7975.png"][0]
    labels = {line.label for line in yaw_panel.lines}
    assert {"yaw rate", "the initial path at this speed, $r_0 V_x / V_{x0}$"} <= labels
    assert any("axle load" in ax.ylabel for ax in figures["fig_iso7975.png"])


def test_lap_plot_draws_lane_edges_and_keeps_overlapping_paths_visible(tmp_path, monkeypatch):
    figures = capture(monkeypatch, plotting)
    results = ev.compare({"lqr": "lqr", "pure_pursuit": "pure_pursuit"}, seeds=[7], keep_trajectories=True)
    ev.plot_first_lap(results, tmp_path / "lap.png")
    axes = figures["lap"]
    half = 0.5 * results["lqr"]["episodes"][0]["road"].lane_width
    lane_panel = next(ax for ax in axes if "lane edges" in ax.title)
    levels = {round(line.ydata[0], 6) for line in lane_panel.lines if len(set(line.ydata)) == 1}
    assert {round(half, 6), round(-half, 6)} <= levels
    low, high = lane_panel.ylim
    assert low < -half and high > half
    map_panel = axes[0]
    assert any(line.label == "lane edges" for line in map_panel.lines)
    paths = [line for line in map_panel.lines if line.label in results]
    styles = {(line.width, line.style) for line in paths}
    assert len(paths) == 2 and len(styles) == 2
