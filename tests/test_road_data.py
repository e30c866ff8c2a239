"""Road's boundary and circuit data (read by the kernels once they support them),
and the drawing command."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bicycle_env import Road
from bicycle_env.roads.drawing import edge_lines, load, main
from bicycle_env.roads.road import knots_from_segments

DATA = Path(__file__).resolve().parents[1] / "bicycle_env" / "data"


def test_default_boundaries_are_half_the_lane_width_either_side():
    road = Road.straight(100.0, lane_width=3.0)
    assert road.boundary_s is None and not road.closed and road.lap_length == math.inf
    assert np.array_equal(road.boundaries, [[0.0, 100.0], [1.5, 1.5], [1.5, 1.5]])
    assert not road.boundaries.flags.writeable
    assert np.allclose(road.left_width_at([-5.0, 50.0, 200.0]), 1.5)


def test_boundary_knots_interpolate_linearly_with_steps_and_are_checked():
    road = Road.straight(100.0, boundary_s=[0.0, 50.0, 50.0, 100.0], boundary_left=[1.0, 2.0, 3.0, 3.0],
                         boundary_right=[2.0, 2.0, 1.0, 1.0], closed=False)
    assert road.left_width_at(25.0) == pytest.approx(1.5)
    assert road.left_width_at(50.0) == pytest.approx(3.0)  # the step is at its knot
    assert road.right_width_at(75.0) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="give all of"):
        Road.straight(100.0, boundary_s=[0.0, 100.0])
    with pytest.raises(ValueError, match="start at 0 and not decrease"):
        Road.straight(100.0, boundary_s=[0.0, 60.0, 50.0], boundary_left=[1, 1, 1], boundary_right=[1, 1, 1])
    with pytest.raises(ValueError, match=r"knot 1 \(s=60.0 m\) left \+ right = 0.0 m"):
        Road.straight(100.0, boundary_s=[0.0, 60.0], boundary_left=[1, 1], boundary_right=[1, -1])
    with pytest.raises(ValueError, match="must be finite"):
        Road.straight(100.0, boundary_s=[0.0, 60.0], boundary_left=[1, np.nan], boundary_right=[1, 1])


def test_closed_road_has_its_length_as_lap_length():
    road = Road.circle(50.0, 2 * math.pi * 50.0, closed=True)
    assert road.closed and road.lap_length == road.length


def test_knots_from_segments_match_integral_and_first_moment():
    # kappa = s^2 on [0, 1] and [1, 3]: the linear fit has the same integral and moment.
    h = np.array([1.0, 2.0])
    turn = np.array([1.0 / 3.0, (27.0 - 1.0) / 3.0])
    # int_0^h kappa(s0 + u) u du for kappa = s^2: s0 = 0: 1/4; s0 = 1: int_0^2 (1+u)^2 u du
    moment = np.array([0.25, 2.0 + 16.0 / 3.0 + 4.0])
    knot_s, knot_k = knots_from_segments(h, turn, moment)
    assert np.allclose(knot_s, [0, 1, 1, 3])
    for i, (s0, s1) in enumerate(((0, 1), (1, 3))):
        a, b = knot_k[2 * i], knot_k[2 * i + 1]
        assert (a + b) / 2 * (s1 - s0) == pytest.approx(turn[i])
        assert (a / 2 + (b - a) / 3) * (s1 - s0) ** 2 == pytest.approx(moment[i])


def test_drawing_command_writes_a_figure(tmp_path, capsys):
    out = tmp_path / "norisring.png"
    main([str(DATA / "tracks" / "Norisring.csv"), "--out", str(out)])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Norisring" in capsys.readouterr().out
    out = tmp_path / "e6.png"
    main([str(DATA / "opendrive" / "e6mini.xodr"), "--lane-id", "-2", "--out", str(out)])
    assert out.stat().st_size > 10000
    road = load(DATA / "tracks" / "Norisring.csv")
    left_x, left_y, right_x, right_y = edge_lines(road)
    width = np.hypot(left_x - right_x, left_y - right_y)
    assert np.allclose(width, road.left_width_at(road.s) + road.right_width_at(road.s))
    with pytest.raises(ValueError, match="expected an OpenDRIVE map"):
        load(tmp_path / "map.txt")


@pytest.mark.parametrize("knot_s, knot_k, message", [
    ([0.0, np.nan, 20.0], [0.0, 0.0, 0.0], r"knot 1 is \(s=nan"),
    ([0.0, 10.0, 20.0], [0.0, np.inf, 0.0], r"knot 1 is \(s=10.0, curvature=inf\)"),
    ([1.0, 10.0], [0.0, 0.0], "must start at 0"),
    ([0.0, 10.0, 5.0], [0.0, 0.0, 0.0], "not decrease"),
    ([0.0, 0.0], [0.0, 0.01], "end beyond 0"),
    ([0.0, 10.0], [0.0], "same length"),
])
def test_bad_knots_are_refused_naming_the_knot(knot_s, knot_k, message):
    with pytest.raises(ValueError, match=message):
        Road(np.array(knot_s), np.array(knot_k))


def test_repeated_knot_is_a_curvature_step_not_an_error():
    road = Road(np.array([0.0, 10.0, 10.0, 20.0]), np.array([0.0, 0.0, 0.01, 0.01]))
    assert road.length == 20.0


@pytest.mark.parametrize("road", [
    Road.straight(123.4, start_x=3.0, start_y=-2.0, start_heading=0.7),
    Road.circle(30.0, 100.3, start_x=1.0, start_y=2.0, start_heading=-0.4),
    Road.circle(80.0, 613.7, left=False),
], ids=["straight", "left_arc", "right_arc_laps"])
def test_samples_end_at_the_length_and_from_frenet_is_exact(road):
    """The sampled geometry spans the whole road (its last sample at the length, the
    last interval shorter), and from_frenet lies on the road's own curve to 1 mm at
    every s, the end included, against the closed form of a line and an arc."""
    assert road.s[-1] == road.length and np.all(np.diff(road.s) > 0)
    assert np.all(np.diff(road.s)[:-1] == pytest.approx(road.sample_spacing))
    kappa = float(road.knot_curvature[0])
    s = np.concatenate([np.linspace(0.0, road.length, 997), road.s[-3:], [road.length]])

    def closed_form(s):
        heading = road.start_heading + kappa * s
        if kappa == 0.0:
            return road.start_x + s * math.cos(heading), road.start_y + s * math.sin(heading)
        return (road.start_x + (math.sin(heading) - math.sin(road.start_heading)) / kappa,
                road.start_y - (math.cos(heading) - math.cos(road.start_heading)) / kappa)

    for si in s:
        x, y, yaw = road.from_frenet(si, 0.0, 0.0)
        ex, ey = closed_form(si)
        assert math.hypot(x - ex, y - ey) < 1e-3, si
        assert yaw == pytest.approx(road.start_heading + kappa * si, abs=1e-12)
        # a lateral offset moves along the normal, to the left for lateral > 0
        ox, oy, _ = road.from_frenet(si, 1.5, 0.0)
        assert (ox - x, oy - y) == pytest.approx((-1.5 * math.sin(yaw), 1.5 * math.cos(yaw)), abs=1e-12)
    ex, ey = closed_form(road.length)
    assert math.hypot(road.x[-1] - ex, road.y[-1] - ey) < 1e-6
