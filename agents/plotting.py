"""Figures of evaluation laps. matplotlib is imported only when a figure is drawn
(``pip install bicycle-env[plot]``), so importing :mod:`agents` never needs it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import numpy as np

#: Keys every trajectory passed to :func:`plot_lap` must have (arrays of one length).
TRAJECTORY_KEYS = ("x", "y", "s", "lateral_error")
#: Road drawn this far [m] beyond the furthest station any agent reached.
ROAD_MARGIN = 50.0
FIGURE_SIZE = (10.0, 10.0)    # inches
FIGURE_DPI = 120
ROAD_COLOUR = "0.55"
EDGE_STYLE = dict(color="0.2", linewidth=1.6)
#: Line styles of the agents' paths, in order: overlapping paths stay distinguishable.
PATH_STYLES = (dict(color="tab:blue", linewidth=2.4, alpha=0.8),
               dict(color="tab:orange", linewidth=1.2, linestyle=(0, (4, 2))),
               dict(color="tab:green", linewidth=1.0, linestyle=(0, (1, 1.5))),
               dict(color="tab:red", linewidth=1.0, linestyle="-."))
#: The unrolled-lane panel shows this multiple of the lane edge farthest from the centreline.
LANE_PANEL_MARGIN = 1.25
#: Frame-strip figure size over the frames' own pixel size: room for the gaps and
#: (vertically) the per-frame time titles, so frames are drawn about 1:1.
STRIP_WIDTH_PADDING = 1.05
STRIP_HEIGHT_PADDING = 1.15


def plot_lap(road, trajectories: Mapping[str, Mapping[str, np.ndarray]], path,
             title: str | None = None, speed: bool = False) -> Path:
    """Save a figure of one lap: the road with its lane edges and each agent's CG
    path (top), the lane unrolled along arc length s [m] with its edges and each
    path's offset in it (middle), and the lateral errors [m] zoomed (bottom).

    Args:
        road: the :class:`bicycle_env.Road` driven (``env.unwrapped.road`` of the
            episode; evaluation with ``keep_trajectories=True`` returns it).
        trajectories: agent name -> mapping with equal-length arrays ``x``, ``y``
            [m] (world CG position), ``s`` [m] and ``lateral_error`` [m, + left].
        path: where to write the image (the format follows the suffix, e.g. .png).
        title: figure title.
        speed: add a panel of each agent's speed ``vx`` [m/s] along s (the
            trajectories then need ``vx``).

    Returns:
        The path written.
    """
    if road is None or not hasattr(road, "heading_at"):
        raise ValueError(f"road must be a bicycle_env Road, got {road!r}")
    if not isinstance(trajectories, Mapping) or not trajectories:
        raise ValueError("trajectories must be a non-empty mapping name -> {x, y, s, lateral_error}")
    arrays = {}
    for name, trajectory in trajectories.items():
        missing = [k for k in TRAJECTORY_KEYS + (("vx",) if speed else ()) if k not in trajectory]
        if missing:
            raise ValueError(f"trajectory {name!r} lacks {missing}")
        columns = {k: np.asarray(trajectory[k], dtype=np.float64)
                   for k in TRAJECTORY_KEYS + (("vx",) if speed else ())}
        lengths = {len(v) for v in columns.values()}
        if len(lengths) != 1 or 0 in lengths or any(v.ndim != 1 for v in columns.values()):
            raise ValueError(f"trajectory {name!r} needs 1-D arrays of one non-zero length")
        arrays[name] = columns

    # A bare Figure (no pyplot): written straight to a file, it needs no GUI backend
    # and leaves the caller's pyplot state alone.
    from matplotlib.figure import Figure

    s_end = min(road.length, max(float(np.max(a["s"])) for a in arrays.values()) + ROAD_MARGIN)
    samples = road.s <= s_end
    rx, ry = road.x[samples], road.y[samples]
    heading = road.heading[samples]
    half = 0.5 * road.lane_width
    normal_x, normal_y = -np.sin(heading), np.cos(heading)
    # The lane's own edges (a circuit's track limits; half the lane width otherwise).
    edges_s, edges_left, edges_right = road.boundaries
    left = np.interp(road.s[samples], edges_s, edges_left)
    right = np.interp(road.s[samples], edges_s, edges_right)

    fig = Figure(figsize=(FIGURE_SIZE[0], FIGURE_SIZE[1] * (1.25 if speed else 1.0)))
    ratios = [3, 1.3, 2] + ([1.5] if speed else [])
    ax_map, ax_lane, ax_err, *ax_speed = fig.subplots(len(ratios), 1, gridspec_kw={"height_ratios": ratios})
    ax_map.plot(rx, ry, color=ROAD_COLOUR, linewidth=0.8, linestyle="--", label="centreline")
    for side, width in ((1.0, left), (-1.0, right)):
        ax_map.plot(rx + side * width * normal_x, ry + side * width * normal_y,
                    label="lane edges" if side > 0 else None, **EDGE_STYLE)
    ax_lane.axhline(0.0, color=ROAD_COLOUR, linewidth=0.8, linestyle="--")
    lane_s = road.s[samples]
    ax_lane.plot(lane_s, left, **EDGE_STYLE)
    ax_lane.plot(lane_s, -right, **EDGE_STYLE)
    ax_err.axhline(0.0, color=ROAD_COLOUR, linewidth=0.8)
    # Paths that agree to centimetres overlap on the map: each gets its own dash
    # pattern and width, so one drawn over another still shows.
    for k, (name, a) in enumerate(arrays.items()):
        style = PATH_STYLES[k % len(PATH_STYLES)]
        ax_map.plot(a["x"], a["y"], label=name, **style)
        along_s = _broken_at_wraps(a["s"], a["lateral_error"], *((a["vx"],) if speed else ()))
        ax_lane.plot(along_s[0], along_s[1], label=name, **style)
        ax_err.plot(along_s[0], along_s[1], label=name, **style)
        if speed:
            ax_speed[0].plot(along_s[0], along_s[2], label=name, **style)
    if speed:
        ax_speed[0].set_xlabel("arc length s [m]")
        ax_speed[0].set_ylabel("speed Vx [m/s]")
        ax_speed[0].grid(True, alpha=0.3)
        ax_speed[0].legend(loc="best", fontsize="small")
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.set_xlabel("X [m]")
    ax_map.set_ylabel("Y [m]")
    ax_map.legend(loc="best", fontsize="small")
    widest = max(float(np.max(left)), float(np.max(right)))
    ax_lane.set_ylim(-LANE_PANEL_MARGIN * widest, LANE_PANEL_MARGIN * widest)
    ax_lane.set_ylabel("offset [m]")
    edges = (f"lane edges at +-{half:.2f} m" if np.allclose(left, half) and np.allclose(right, half)
             else f"lane edges {min(float(np.min(left)), float(np.min(right))):.1f} to {widest:.1f} m "
                  "from the centreline")
    ax_lane.set_title(f"the lane unrolled: {edges}", fontsize="small")
    ax_lane.grid(True, alpha=0.3)
    ax_err.set_xlabel("arc length s [m]")
    ax_err.set_ylabel("lateral error [m] (+ left)")
    ax_err.set_title("lateral error, zoomed to the paths", fontsize="small")
    ax_err.grid(True, alpha=0.3)
    ax_err.legend(loc="best", fontsize="small")
    return _save(fig, path, title)


def _broken_at_wraps(s: np.ndarray, *columns: np.ndarray) -> list[np.ndarray]:
    """``s`` and ``columns`` with a NaN inserted wherever s falls back by more than half
    its span (a closed road's lap line): a line along s then ends at the lap's end
    instead of crossing the panel."""
    wraps = np.flatnonzero(np.diff(s) < -0.5 * np.ptp(s)) + 1
    return [np.insert(np.asarray(c, dtype=np.float64), wraps, np.nan) for c in (s, *columns)]


def save_frame_strip(frames, path, times=None, columns: int = 3, title: str | None = None) -> Path:
    """Tile RGB frames (H, W, 3 uint8 arrays, e.g. from ``env.render()`` in
    ``rgb_array`` mode) into one image, ``columns`` per row, each titled with its
    time [s] when ``times`` is given."""
    frames = [np.asarray(f) for f in frames]
    if not frames or any(f.ndim != 3 or f.shape[2] not in (3, 4) for f in frames):
        raise ValueError("frames must be a non-empty list of (H, W, 3) images")
    if times is not None and len(times) != len(frames):
        raise ValueError("times must have one entry per frame")
    if isinstance(columns, bool) or not isinstance(columns, int) or columns < 1:
        raise ValueError(f"columns must be an integer >= 1, got {columns!r}")
    from matplotlib.figure import Figure

    columns = min(columns, len(frames))
    rows = math.ceil(len(frames) / columns)
    height, width = frames[0].shape[:2]
    inches_per_pixel = 1.0 / FIGURE_DPI
    fig = Figure(figsize=(columns * width * inches_per_pixel * STRIP_WIDTH_PADDING,
                          rows * height * inches_per_pixel * STRIP_HEIGHT_PADDING))
    axes = fig.subplots(rows, columns, squeeze=False)
    for k, ax in enumerate(axes.flat):
        ax.axis("off")
        if k < len(frames):
            ax.imshow(frames[k])
            if times is not None:
                ax.set_title(f"t = {times[k]:.1f} s", fontsize="small")
    return _save(fig, path, title)


def _save(fig, path, title: str | None) -> Path:
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=FIGURE_DPI)
    return path
