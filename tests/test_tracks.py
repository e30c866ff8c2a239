"""Circuits from survey points: fit tolerance, closure and widths, checked by
integrating the Road's own curvature profile; bad input named by row."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bicycle_env import Road
from bicycle_env.roads.readers.tracks import TRACK_TOLERANCE

TRACKS = Path(__file__).resolve().parents[1] / "bicycle_env" / "data" / "tracks"


def integrate(road, spacing=0.1):
    """(s, x, y, heading) of the Road's centreline by Simpson's rule on its exact heading."""
    s = np.linspace(0.0, road.length, int(road.length / spacing) + 2)
    h = road.heading_at(s)
    mid = road.heading_at(0.5 * (s[1:] + s[:-1]))
    w = np.diff(s) / 6.0
    x = road.start_x + np.concatenate(([0.0], np.cumsum(w * (np.cos(h[:-1]) + 4 * np.cos(mid) + np.cos(h[1:])))))
    y = road.start_y + np.concatenate(([0.0], np.cumsum(w * (np.sin(h[:-1]) + 4 * np.sin(mid) + np.sin(h[1:])))))
    return s, x, y, h


def signed_distances(road, px, py, near_s=None, window=50.0):
    """Signed lateral distance (+ left) of each point from the integrated centreline,
    with the arc length of its foot; with ``near_s`` the foot is searched within
    ``window`` [m] of it (a circuit that crosses itself is near both passes there)."""
    s, x, y, h = integrate(road)
    if near_s is None:
        near = cKDTree(np.column_stack([x, y])).query(np.column_stack([px, py]))[1]
    else:
        near = np.empty(len(px), dtype=np.int64)
        for k, (qx, qy, qs) in enumerate(zip(px, py, near_s)):
            lo, hi = np.searchsorted(s, [qs - window, qs + window])
            near[k] = lo + int(np.argmin((x[lo:hi] - qx) ** 2 + (y[lo:hi] - qy) ** 2))
    near = np.clip(near, 0, len(s) - 2)
    dx, dy = x[near + 1] - x[near], y[near + 1] - y[near]
    t = ((px - x[near]) * dx + (py - y[near]) * dy) / (dx * dx + dy * dy)
    fx, fy = x[near] + t * dx, y[near] + t * dy
    lateral = np.hypot(px - fx, py - fy) * np.sign(dx * (py - y[near]) - dy * (px - x[near]))
    return lateral, s[near] + t * (s[near + 1] - s[near])


def assert_closes(road):
    s, x, y, h = integrate(road)
    turns = (h[-1] - h[0]) / (2 * math.pi)
    assert abs(turns - round(turns)) < 1e-9 and round(turns) != 0
    assert math.hypot(x[-1] - x[0], y[-1] - y[0]) < 1e-3
    assert road.curvature_at(0.0) == pytest.approx(road.curvature_at(road.length), abs=1e-12)


@pytest.mark.parametrize("name", ["Monza", "Spa", "Norisring"])
def test_shipped_circuits_fit_within_tolerance_and_close(name):
    path = TRACKS / f"{name}.csv"
    data = np.loadtxt(path, delimiter=",", comments="#")
    road = Road.from_track_csv(path)
    assert road.closed and road.lap_length == road.length
    lateral, foot_s = signed_distances(road, data[:, 0], data[:, 1])
    assert np.max(np.abs(lateral)) <= TRACK_TOLERANCE
    assert_closes(road)
    # The length is that of the survey polygon, to within its chord shortening.
    polygon = np.sum(np.hypot(np.diff(data[:, 0], append=data[0, 0]), np.diff(data[:, 1], append=data[0, 1])))
    assert road.length == pytest.approx(polygon, rel=2e-3)
    # Widths: a knot per survey point (and the first again at the end of the lap); the
    # edges stay where the survey put them, moved with the point's lateral offset.
    left, right = road.boundary_left[:-1], road.boundary_right[:-1]
    assert np.allclose(left + right, data[:, 2] + data[:, 3], rtol=0, atol=1e-9)
    assert np.allclose(left - data[:, 3], lateral, rtol=0, atol=0.01)
    assert np.allclose(road.boundary_s[:-1], foot_s, rtol=0, atol=0.05)
    assert road.lane_width == pytest.approx(2 * min(road.boundary_left.min(), road.boundary_right.min()))


def test_suzuka_a_figure_of_eight_fits_closes_and_is_lapped():
    """Suzuka (TUMFTM database) crosses itself on a bridge: it reads, fits its survey
    points within the tolerance, closes with no net turn, and a lap drives over the
    crossing and under it without leaving the track."""
    import gymnasium as gym

    from agents.controllers import BaselineDriver
    from bicycle_env import TERMINATION_REASONS

    path = TRACKS / "Suzuka.csv"
    data = np.loadtxt(path, delimiter=",", comments="#")
    road = Road.from_track_csv(path)
    chords = np.hypot(np.diff(data[:, 0], append=data[0, 0]), np.diff(data[:, 1], append=data[0, 1]))
    polygon_s = np.concatenate(([0.0], np.cumsum(chords)[:-1])) * road.length / chords.sum()
    lateral, foot_s = signed_distances(road, data[:, 0], data[:, 1], near_s=polygon_s)
    assert np.max(np.abs(lateral)) <= TRACK_TOLERANCE
    assert np.allclose(road.boundary_s[:-1], foot_s, rtol=0, atol=0.05)
    s, x, y, h = integrate(road)
    assert abs(h[-1] - h[0]) < 1e-9 and math.hypot(x[-1] - x[0], y[-1] - y[0]) < 1e-3
    env = gym.make("BicyclePlanar-v0", road=road, target_speed="road", max_episode_steps=10**6)
    driver = BaselineDriver.from_env(env, "pure_pursuit")
    obs, info = env.reset(seed=0)
    driver.reset()
    while info["lap"] < 1:
        obs, _, terminated, truncated, info = env.step(driver(obs, info))
        assert not (terminated or truncated), TERMINATION_REASONS[info["termination_code"]]


def test_noisy_ellipse_is_smoothed_near_the_true_curve():
    rng = np.random.default_rng(7)
    a, b = 300.0, 180.0
    phi = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    true_x, true_y = a * np.cos(phi), b * np.sin(phi)
    x = true_x + rng.normal(0, 0.05, phi.shape)
    y = true_y + rng.normal(0, 0.05, phi.shape)
    road = Road.from_track(x, y, np.full_like(x, 5.0), np.full_like(x, 6.0))
    lateral, _ = signed_distances(road, x, y)
    assert np.max(np.abs(lateral)) <= TRACK_TOLERANCE
    assert_closes(road)
    dense = np.linspace(0, 2 * math.pi, 20000, endpoint=False)
    true_lateral, _ = signed_distances(road, a * np.cos(dense), b * np.sin(dense))
    # Closer to the true curve than the noise (sigma 5 cm, largest of 400 draws ~ 15 cm).
    assert np.max(np.abs(true_lateral)) < 0.08 and np.mean(np.abs(true_lateral)) < 0.02
    # Curvature of an ellipse: a b / (a^2 sin^2 + b^2 cos^2)^1.5, counter-clockwise.
    _, foot_s = signed_distances(road, true_x, true_y)
    exact = a * b / (a**2 * np.sin(phi) ** 2 + b**2 * np.cos(phi) ** 2) ** 1.5
    assert np.max(np.abs(road.curvature_at(foot_s) - exact)) < 0.1 * exact.max()
    assert np.allclose(road.right_width_at(foot_s) + road.left_width_at(foot_s), 11.0)


def test_open_track_is_not_closed():
    s = np.linspace(0, 200, 41)
    x, y = 100 * np.sin(s / 100), 100 * (1 - np.cos(s / 100))
    road = Road.from_track(x, y, np.full_like(x, 4.0), np.full_like(x, 4.0), closed=False)
    assert not road.closed and road.lap_length == math.inf
    assert road.length == pytest.approx(200.0, abs=0.05)
    assert np.allclose(road.curvature_at(road.knot_s[5:-5]), 0.01, atol=2e-4)


def write_csv(tmp_path, rows, header="# x_m,y_m,w_tr_right_m,w_tr_left_m"):
    path = tmp_path / "track.csv"
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in row) for row in rows) + "\n")
    return path


def circle_rows(n=40, radius=50.0):
    phi = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return [[radius * math.cos(p), radius * math.sin(p), 4.0, 4.0] for p in phi]


def test_bad_tracks_raise_value_errors_naming_the_row(tmp_path):
    road = Road.from_track_csv(write_csv(tmp_path, circle_rows()))
    assert road.closed and road.length == pytest.approx(2 * math.pi * 50, rel=1e-4)
    rows = circle_rows()
    rows[6][1] = float("nan")
    with pytest.raises(ValueError, match="track.csv line 8: y is nan"):
        Road.from_track_csv(write_csv(tmp_path, rows))
    with pytest.raises(ValueError, match="at least 8 points, got 5"):
        Road.from_track_csv(write_csv(tmp_path, circle_rows()[:5]))
    rows = circle_rows()
    rows[10][3] = 0.0
    with pytest.raises(ValueError, match="line 12: width_left 0.0 must be positive"):
        Road.from_track_csv(write_csv(tmp_path, rows))
    rows = circle_rows()
    rows[4] = list(rows[3])
    with pytest.raises(ValueError, match="line 6: the same point as .*line 5"):
        Road.from_track_csv(write_csv(tmp_path, rows))
    with pytest.raises(ValueError, match="line 1: expected the header"):
        Road.from_track_csv(write_csv(tmp_path, circle_rows(), header="# x,y,w_left,w_right"))
    rows = [list(r) for r in circle_rows()]
    rows[3] = ["1.0", "two", "3", "3"]
    with pytest.raises(ValueError, match="line 5: not four numbers"):
        Road.from_track_csv(write_csv(tmp_path, rows))
    # Points out of order: two rows swapped, a block of rows reversed, a shuffle.
    for disorder in ("swap", "reverse", "shuffle"):
        rows = circle_rows(80, 100.0)
        if disorder == "swap":
            rows[20], rows[21] = rows[21], rows[20]
        elif disorder == "reverse":
            rows[30:40] = rows[30:40][::-1]
        else:
            rows = [rows[k] for k in np.random.default_rng(0).permutation(len(rows))]
        with pytest.raises(ValueError, match=r"track.csv line \d+: the track turns by \d+ degrees at this point "
                                             r"\(more than 90\): are the points out of order\?"):
            Road.from_track_csv(write_csv(tmp_path, rows))
    # A tangle: small loops (each about 50 m round) crossing themselves.
    t = np.linspace(0, 2 * math.pi, 1500, endpoint=False)
    loops = [[300 * math.cos(a) + 12 * math.cos(30 * a), 300 * math.sin(a) + 12 * math.sin(30 * a), 4.0, 4.0]
             for a in t]
    with pytest.raises(ValueError, match=r"crosses itself [\d.]+ m along the track from the crossing \(less than "
                                         r"100 m\): the segment from track.csv line \d+ .* line \d+"):
        Road.from_track_csv(write_csv(tmp_path, loops))
    with pytest.raises(ValueError, match="tolerance must be a positive finite number"):
        Road.from_track_csv(write_csv(tmp_path, circle_rows()), tolerance=0.0)
    with pytest.raises(ValueError, match="1-D of the same length"):
        Road.from_track([0, 1, 2], [0, 1], [1, 1, 1], [1, 1, 1])


def figure_of_eight_rows(n=120):
    """A figure of eight (Suzuka's shape: the passes cross on a bridge) through the
    origin, where it starts, 8 m wide."""
    phi = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return [[250 * math.sin(p), 120 * math.sin(2 * p), 4.0, 4.0] for p in phi]


def test_a_figure_of_eight_is_read_as_one_closed_road(tmp_path):
    road = Road.from_track_csv(write_csv(tmp_path, figure_of_eight_rows()))
    assert road.closed
    # it turns one way and then the other: no net turn over the lap
    assert road.heading_at(road.length) - road.heading_at(0.0) == pytest.approx(0.0, abs=1e-9)
    # the start (the crossing) is passed again half a lap on, across the other pass
    x, y, heading = road.from_frenet(0.5 * road.length, 0.0, 0.0)
    assert math.hypot(x - road.start_x, y - road.start_y) < 0.5
    assert abs(math.cos(heading - road.start_heading)) < 0.5
    # projecting near either pass finds that pass
    for s in (0.0, 0.5 * road.length):
        px, py, yaw = road.from_frenet(s, 0.0, 0.0)
        found, lateral, heading_error = road.to_frenet(px, py, yaw, near_s=s)
        # (the projection is onto chords between samples: their sagitta, below 0.1 mm here)
        assert found == pytest.approx(s, abs=1e-4) and abs(lateral) < 1e-4 and abs(heading_error) < 1e-4
