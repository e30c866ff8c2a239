"""Draw a real road: ``python -m bicycle_env.roads PATH --out FIG.png``
(:mod:`bicycle_env.roads.__main__` runs :func:`main`).

PATH is an OpenDRIVE map (``.xodr``) or a racetrack-database circuit (``.csv``).
The figure has the plan view on top and the road's profiles along s below:

* a map: every lane border of every road (driving lanes dark, other lane types
  light, centre lanes dotted), and the lane read as a :class:`~bicycle_env.roads.road.Road`
  (``--road-id``, ``--lane-id``, ``--route``) in colour: its centreline and edges;
* a circuit: the fitted centreline and its edges, the survey points, and the start
  line with the direction of travel.

Below, the Road's curvature [1/m] and its distances to the left and right edges
[m] against s. matplotlib is needed (``pip install bicycle-env[plot]``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ..common.cli import HelpFormatter, existing_file, nonzero_int, output_file, require_extras
from .readers.opendrive import map_lane_borders, parse_opendrive
from .road import Road, road_format_for

#: Figure width and height of the profile panel [in].
FIGURE_WIDTH = 9.0
PROFILE_HEIGHT = 2.5
#: Colours of the drawing.
ROAD_COLOUR = "tab:red"
EDGE_COLOUR = "tab:blue"
DRIVING_BORDER_COLOUR = "0.25"
OTHER_BORDER_COLOUR = "0.7"


def edge_lines(road: Road) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(left x, left y, right x, right y) [m] of the road's edges at its samples:
    the centreline moved along its normal by the boundary distances."""
    normal_x, normal_y = -np.sin(road.heading), np.cos(road.heading)
    left = road.left_width_at(road.s)
    right = road.right_width_at(road.s)
    return (road.x + left * normal_x, road.y + left * normal_y,
            road.x - right * normal_x, road.y - right * normal_y)


def load(path, road_id=None, lane_id: int = -1, route=None) -> Road:
    """The Road of a file of a registered format (by suffix); the OpenDRIVE arguments
    go to an OpenDRIVE map's reader only."""
    if road_format_for(path).name == "opendrive":
        return Road.load(path, road_id=road_id, lane_id=lane_id, route=route)
    return Road.load(path)


def draw(path, out, road_id=None, lane_id: int = -1, route=None, dpi: int = 150, road: Road | None = None) -> Road:
    """Draw the file at ``path`` into the image ``out``; returns the Road drawn
    (``road``: the one :func:`load` already read from ``path``, else read here)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if road is None:
        road = load(path, road_id, lane_id, route)
    # The plan view's height follows the map's shape (9 in wide, 2.5 to 9 in high).
    span_x, span_y = np.ptp(road.x) + 20.0, np.ptp(road.y) + 20.0
    plan_height = min(max(FIGURE_WIDTH * span_y / span_x, 2.5), 9.0)
    fig, (plan, profile) = plt.subplots(2, 1, figsize=(FIGURE_WIDTH, plan_height + PROFILE_HEIGHT + 1.0),
                                        height_ratios=(plan_height, PROFILE_HEIGHT))
    if road_format_for(path).name == "opendrive":
        for x, y, kind in map_lane_borders(parse_opendrive(path)):
            if kind == "centre":
                plan.plot(x, y, color=DRIVING_BORDER_COLOUR, lw=0.6, ls=":")
            else:
                plan.plot(x, y, lw=0.6, color=DRIVING_BORDER_COLOUR if kind == "driving" else OTHER_BORDER_COLOUR)
    else:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
        plan.plot(data[:, 0], data[:, 1], ".", ms=1.5, color="0.5", label="survey points")
    left_x, left_y, right_x, right_y = edge_lines(road)
    plan.plot(left_x, left_y, color=EDGE_COLOUR, lw=0.9, label="edges")
    plan.plot(right_x, right_y, color=EDGE_COLOUR, lw=0.9)
    plan.plot(road.x, road.y, color=ROAD_COLOUR, lw=1.0, label=f"centreline of {road.name}")
    arrow = min(20.0, 0.05 * road.length)
    plan.annotate("", xy=(road.x[0] + arrow * math.cos(road.start_heading),
                          road.y[0] + arrow * math.sin(road.start_heading)),
                  xytext=(road.x[0], road.y[0]), arrowprops=dict(arrowstyle="->", color=ROAD_COLOUR, lw=1.5))
    plan.plot([left_x[0], right_x[0]], [left_y[0], right_y[0]], color="k", lw=2.0, label="start")
    plan.set_aspect("equal")
    plan.set_xlabel("x [m]")
    plan.set_ylabel("y [m]")
    kind = "closed, lap" if road.closed else "open,"
    plan.set_title(f"{Path(path).name}: {road.name} ({kind} {road.length:.1f} m)")
    plan.legend(loc="best", fontsize=8)
    profile.plot(road.s, road.curvature, color=ROAD_COLOUR, lw=0.8)
    profile.set_xlabel("s [m]")
    profile.set_ylabel("curvature [1/m]", color=ROAD_COLOUR)
    widths = profile.twinx()
    widths.plot(road.s, road.left_width_at(road.s), color=EDGE_COLOUR, lw=0.8, label="to left edge")
    widths.plot(road.s, road.right_width_at(road.s), color=EDGE_COLOUR, lw=0.8, ls="--", label="to right edge")
    widths.set_ylabel("edge distance [m]", color=EDGE_COLOUR)
    widths.set_ylim(bottom=0.0)
    widths.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return road


def image_file(text: str) -> Path:
    """A file to write whose suffix names an image format matplotlib writes."""
    path = output_file(text)
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise argparse.ArgumentTypeError("drawing needs matplotlib: pip install 'bicycle-env[plot]'") from None

    formats = Figure().canvas.get_supported_filetypes()
    if path.suffix[1:].lower() not in formats:
        raise argparse.ArgumentTypeError(
            f"{text!r}: the suffix must name an image format ({', '.join(sorted(formats))})")
    return path


PROG = "python -m bicycle_env.roads"


def main(argv=None) -> None:
    require_extras(PROG, {"matplotlib": "plot"})
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0],
                                     formatter_class=HelpFormatter)
    parser.add_argument("path", type=existing_file,
                        help="an OpenDRIVE map (.xodr) or a racetrack-database track (.csv)")
    parser.add_argument("--out", type=image_file, required=True, help="image file to write (e.g. FIG.png)")
    parser.add_argument("--road-id", default=None, help="OpenDRIVE: the road to start on (default: the first)")
    parser.add_argument("--lane-id", type=nonzero_int, default=-1, help="OpenDRIVE: the lane")
    parser.add_argument("--route", default=None, help="OpenDRIVE: comma-separated road ids to drive in order")
    args = parser.parse_args(argv)
    route = args.route.split(",") if args.route else None
    try:
        # load and the readers refuse another suffix, a malformed file, a missing road or
        # lane with a ValueError naming it.
        if road_format_for(args.path).name != "opendrive":  # a track's centreline is fitted with scipy
            require_extras(PROG, {"scipy": "maps"})
        road = load(args.path, args.road_id, args.lane_id, route)
    except ValueError as err:
        parser.error(str(err))
    draw(args.path, args.out, args.road_id, args.lane_id, route, road=road)
    print(f"{road.name}: {road.length:.1f} m, {'closed' if road.closed else 'open'}, "
          f"{len(road.knot_s)} knots, lane width {road.lane_width:.2f} m -> {args.out}")

