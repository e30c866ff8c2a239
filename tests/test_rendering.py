"""Tests of the top-down pygame renderer (headless, SDL dummy drivers)."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import subprocess
from pathlib import Path
import sys

import gymnasium as gym
import numpy as np
import pytest

import bicycle_env  # noqa: F401  (registers the ids)
from bicycle_env import Road, VehicleParams

pytest.importorskip("pygame")

from bicycle_env.envs import rendering  # noqa: E402
from bicycle_env.envs.rendering import (
    CAR_COLOUR,
    GRASS_COLOUR,
    PIXELS_PER_METRE,
    ROAD_COLOUR,
    TopDownRenderer,
)

H, W = 400, 600
CY, CX = H // 2, W // 2


def _colour_mask(frame, colour):
    return np.all(frame == np.asarray(colour, dtype=np.uint8), axis=-1)


def _make(road="straight", **kwargs):
    return gym.make("BicyclePlanar-v0", render_mode="rgb_array", road=road, **kwargs)


def test_import_bicycle_env_does_not_import_pygame():
    code = ("import sys, bicycle_env, bicycle_env.envs.rendering; "
            "assert 'pygame' not in sys.modules, 'pygame imported eagerly'")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [
        os.path.dirname(os.path.dirname(os.path.abspath(bicycle_env.__file__))),
        os.environ.get("PYTHONPATH")]))}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)


def test_rgb_array_frame_shape_dtype_and_content():
    env = _make("random")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.0, 0.0], dtype=np.float32))
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (H, W, 3)
    assert frame.dtype == np.uint8
    assert frame.flags["C_CONTIGUOUS"]
    assert frame.flags["WRITEABLE"]
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # not uniform
    # Grass, road and car are all present.
    assert _colour_mask(frame, GRASS_COLOUR).any()
    assert _colour_mask(frame, ROAD_COLOUR).any()
    assert _colour_mask(frame, CAR_COLOUR).any()
    env.close()


def test_frame_is_a_copy():
    env = _make()
    env.reset(seed=0)
    first = env.render()
    saved = first.copy()
    first[:] = 0  # scribbling on a returned frame must not touch the renderer
    second = env.render()
    assert np.array_equal(second, saved)
    assert not np.shares_memory(first, second)
    env.close()


def test_car_is_at_image_centre():
    env = _make("random")
    env.reset(seed=1)
    for _ in range(3):
        env.step(np.zeros(2, dtype=np.float32))
    frame = env.render()
    car = _colour_mask(frame, CAR_COLOUR)
    # The CG is at the centre pixel; the body covers it.
    assert car[CY - 3:CY + 4, CX - 3:CX + 4].any()
    rows, cols = np.nonzero(car)
    # All car pixels lie within the car's half-diagonal of the centre.
    params = VehicleParams()
    half_diag = 0.5 * np.hypot(params.a + params.b + 1.8, 1.9) + 1.0
    reach = half_diag * PIXELS_PER_METRE
    assert np.all(np.abs(rows - CY) <= reach) and np.all(np.abs(cols - CX) <= reach)
    assert abs(rows.mean() - CY) < 10 and abs(cols.mean() - CX) < 10
    env.close()


def test_frames_change_as_the_car_moves():
    env = _make("straight")
    env.reset(seed=0, options={"state": {"vx": 20.0, "x": 50.0, "y": 0.0, "yaw": 0.0}})
    before = env.render()
    env.step(np.zeros(2, dtype=np.float32))
    after = env.render()
    assert before.shape == after.shape
    assert not np.array_equal(before, after)
    env.close()


def test_road_band_on_a_straight_road():
    env = _make("straight")
    env.reset(options={"state": {"x": 50.0, "y": 0.0, "yaw": 0.0}})
    frame = env.render()
    lane_width = env.unwrapped.road.lane_width
    half_px = 0.5 * lane_width * PIXELS_PER_METRE
    column = frame[:, CX]
    # Asphalt just inside both edges, grass beyond them.
    inside = int(round(half_px - 0.5 * PIXELS_PER_METRE))
    outside = int(round(half_px + 1.0 * PIXELS_PER_METRE))
    for sign in (-1, 1):
        assert tuple(column[CY + sign * inside]) == ROAD_COLOUR
        assert tuple(column[CY + sign * outside]) == GRASS_COLOUR
    # The asphalt band's extent in that column is about the lane width.
    road_rows = np.flatnonzero(_colour_mask(frame[:, CX - 40:CX - 30], ROAD_COLOUR).any(axis=1))
    assert road_rows.min() >= CY - half_px - 2 and road_rows.max() <= CY + half_px + 2
    assert road_rows.max() - road_rows.min() >= 2 * half_px - 6
    # Far above and below: grass only.
    assert _colour_mask(frame[:CY - 40], GRASS_COLOUR).mean() > 0.8
    assert _colour_mask(frame[CY + 40:], GRASS_COLOUR).mean() > 0.8
    env.close()


def test_open_loop_without_road_draws_a_moving_grid():
    env = _make(None)
    env.reset()
    frames = [env.render()]
    for _ in range(3):
        env.step(np.array([0.2, 0.0], dtype=np.float32))
        frames.append(env.render())
    for frame in frames:
        assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
        assert not _colour_mask(frame, ROAD_COLOUR).any()
        assert _colour_mask(frame, rendering.GRID_COLOUR).any()
        assert _colour_mask(frame, CAR_COLOUR)[CY - 3:CY + 4, CX - 3:CX + 4].any()
    assert not np.array_equal(frames[0], frames[-1])
    env.close()


def test_human_mode_under_dummy_driver_returns_none():
    env = gym.make("BicyclePlanar-v0", render_mode="human", road="straight")
    env.reset(seed=0)  # renders in human mode
    env.step(np.zeros(2, dtype=np.float32))
    assert env.render() is None
    env.close()
    env.close()


def test_close_is_idempotent_and_render_after_close_works():
    renderer = TopDownRenderer("rgb_array", 20)
    road = Road.straight(200.0)
    state = np.array([20.0, 0.0, 0.0, 0.0, 10.0, 0.0])
    assert renderer.render(road, state, VehicleParams(), 0.0, [(0.0, 0.0), (10.0, 0.0)]).shape == (H, W, 3)
    renderer.close()
    renderer.close()
    assert renderer.render(road, state, VehicleParams(), 0.0, []).shape == (H, W, 3)
    renderer.close()

    human = TopDownRenderer("human", 1000)
    assert human.render(road, state, VehicleParams(), 0.1, []) is None
    human.close()
    human.close()


def test_env_close_twice_and_without_render():
    env = _make()
    env.reset()
    env.close()
    env.close()
    env = _make()
    env.reset()
    env.render()
    env.close()
    env.close()


def test_custom_size():
    renderer = TopDownRenderer("rgb_array", 20, width=320, height=240)
    frame = renderer.render(None, np.array([5.0, 0, 0, 0.3, 0, 0]), VehicleParams(), 0.0, [])
    assert frame.shape == (240, 320, 3)
    assert _colour_mask(frame, CAR_COLOUR)[117:124, 157:164].any()
    renderer.close()


def test_invalid_render_mode():
    with pytest.raises(ValueError):
        TopDownRenderer("rgb", 20)


def test_missing_pygame_raises_dependency_not_installed(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` fail
    with pytest.raises(gym.error.DependencyNotInstalled, match="pip install"):
        TopDownRenderer("rgb_array", 20)


def test_steer_turns_the_front_wheel():
    renderer = TopDownRenderer("rgb_array", 20)
    state = np.array([0.0, 0, 0, 0.0, 0, 0])
    straight = renderer.render(None, state, VehicleParams(), 0.0, [])
    steered = renderer.render(None, state, VehicleParams(), 0.4, [])
    diff = np.any(straight != steered, axis=-1)
    rows, cols = np.nonzero(diff)
    assert rows.size > 0
    # The difference is at the front axle, a ahead (screen right of the centre at yaw 0),
    # apart from the steer readout in the overlay.
    body = cols > CX
    a_px = VehicleParams().a * PIXELS_PER_METRE
    assert np.all(np.abs(cols[body] - CX - a_px) <= 5)
    assert np.all(np.abs(rows[body] - CY) <= 5)
    renderer.close()


def test_heading_and_y_flip():
    """World +y (left) is screen up; a car heading +y points up the image."""
    renderer = TopDownRenderer("rgb_array", 20)
    frame = renderer.render(None, np.array([0.0, 0, 0, 0.5 * np.pi, 0, 0]), VehicleParams(), 0.0, [])
    rows, cols = np.nonzero(_colour_mask(frame, CAR_COLOUR))
    assert np.ptp(rows) > np.ptp(cols)  # vertical car
    p = VehicleParams()
    # The body reaches further ahead of the CG (a + 0.9) than behind (b + 0.9): up.
    assert (CY - rows.min()) > (rows.max() - CY)
    assert abs((CY - rows.min()) - (p.a + 0.9) * PIXELS_PER_METRE) <= 2
    # Trace of points to the left of the car (world +y) is drawn above it.
    trace = [(0.0, 10.0 + i) for i in range(5)]
    frame = renderer.render(None, np.array([0.0, 0, 0, 0.0, 0, 0]), VehicleParams(), 0.0, trace)
    rows, cols = np.nonzero(_colour_mask(frame, rendering.TRACE_COLOUR))
    assert rows.size > 0 and np.all(rows < CY - 9 * PIXELS_PER_METRE)
    assert np.all(np.abs(cols - CX) <= 2)
    renderer.close()


@pytest.mark.parametrize("road", [
    Road.circle(20.0, 600.0),          # many overlapping laps
    Road.double_lane_change(300.0),
    Road.straight(5.0),                # tiny road
])
def test_awkward_roads_and_states(road):
    renderer = TopDownRenderer("rgb_array", 20)
    params = VehicleParams()
    long_trace = [(float(np.cos(t)) * 20.0, float(np.sin(t)) * 20.0) for t in np.linspace(0, 30, 5000)]
    for state in (
        np.array([10.0, 0, 0, 0.3, float(road.x[len(road.x) // 2]), float(road.y[len(road.y) // 2])]),
        np.array([10.0, 0, 0, 0.0, 1e5, -1e5]),                  # far off the road
        np.array([np.nan, np.nan, np.nan, np.nan, np.nan, np.nan]),  # blown-up state
        np.array([-3.0, 0, 0, 100.0, 0.0, 0.0]),                  # reversing, unwrapped yaw
    ):
        frame = renderer.render(road, state, params, 0.2, long_trace)
        assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    # Far off the road: no asphalt in view.
    far = renderer.render(road, np.array([10.0, 0, 0, 0.0, 1e5, -1e5]), params, 0.0, [])
    assert not _colour_mask(far, ROAD_COLOUR).any()
    renderer.close()


def test_road_outside_view_is_not_drawn_but_inside_is():
    road = Road.straight(1000.0)
    renderer = TopDownRenderer("rgb_array", 20)
    params = VehicleParams()
    # Car 30 m left of the road: the road band appears 240 px below the centre, off-screen.
    frame = renderer.render(road, np.array([0.0, 0, 0, 0, 500.0, 30.0]), params, 0.0, [])
    assert not _colour_mask(frame, ROAD_COLOUR).any()
    # 20 m left: the band is 160 px below the centre, on screen.
    frame = renderer.render(road, np.array([0.0, 0, 0, 0, 500.0, 20.0]), params, 0.0, [])
    rows = np.flatnonzero(_colour_mask(frame, ROAD_COLOUR).any(axis=1))
    assert rows.size > 0 and abs(rows.mean() - (CY + 20.0 * PIXELS_PER_METRE)) < 4
    renderer.close()


def _rss_bytes():
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        pytest.skip("no /proc/self/statm")


def test_many_frames_do_not_leak():
    env = _make("random")
    env.reset(seed=0)
    for _ in range(200):
        env.step(np.array([0.0, 0.1], dtype=np.float32))
        env.render()
    start = _rss_bytes()
    for i in range(1500):
        _, _, terminated, truncated, _ = env.step(np.array([0.0, 0.1], dtype=np.float32))
        if terminated or truncated:
            env.reset()
        env.render()
    # The trace grows by 1500 tuples (~0.2 MB); frames themselves must not accumulate
    # (each is 0.7 MB, so a leak would show as > 1 GB here).
    assert _rss_bytes() - start < 30e6
    env.close()


def test_human_mode_without_a_display_warns_once_and_draws_off_screen():
    script = (
        "import gymnasium as gym, numpy as np, bicycle_env\n"
        "for _ in range(2):\n"
        "    env = gym.make('BicyclePlanar-v0', render_mode='human', road='straight')\n"
        "    env.reset(seed=0)\n"
        "    for _ in range(3):\n"
        "        env.step(np.zeros(2, dtype=np.float32))\n"
        "    assert env.render() is None\n"
        "    env.close()\n"
        "print('ok')\n")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).resolve().parents[1]),
                                                      os.environ.get("PYTHONPATH")]))
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
    assert done.stderr.count(rendering.NO_DISPLAY_WARNING) == 1, done.stderr
    assert "XDG_RUNTIME_DIR" not in done.stderr
