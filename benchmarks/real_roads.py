"""Accuracy of the real-road readers: tables, not tests.

OpenDRIVE: for each plan-view type (the shipped esmini maps, and small maps written
here for poly3 and normalized paramPoly3 with lane offset and width cubics), the
largest distance between the Road's sampled centreline (integrated from its
curvature profile) and the lane centre placed directly from the closed-form geometry,
both ways, both sampled every 2 cm (their chords add up to 2 cm^2 kappa / 8: 1e-6 m
on the 49 m radius of circle_300m), with the reader's a-priori bound. Circuits: for each shipped
racetrack-database track, the survey points' distance from the fitted centreline and
how well the lap closes.

    python benchmarks/real_roads.py

The machine and the estimated run time are printed first (the distances are the same
on every CPU; the fit times are not).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bicycle_env.common.cli import HelpFormatter, require_extras

PROG = "benchmarks/real_roads.py"
#: Seconds the whole run takes on a loaded 2-core AMD EPYC (3 s at load 4.3; its work
#: is fixed).
ESTIMATE_S = 5.0
#: The distances and the circuits' fits need scipy.
COMMAND_EXTRAS = {"scipy": "maps"}
if __name__ == "__main__":  # before the imports below, which need it
    require_extras(PROG, COMMAND_EXTRAS)

from scipy.spatial import cKDTree  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import machine  # noqa: E402

from bicycle_env import Road  # noqa: E402
from bicycle_env.roads.readers.opendrive import (  # noqa: E402
    lane_centre_points,
    lane_ids_along,
    lane_piece,
    parse_opendrive,
)
from bicycle_env.roads.readers.tracks import fit_errors  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "bicycle_env" / "data"

SYNTHETIC = """<?xml version="1.0"?>
<OpenDRIVE><header revMajor="1" revMinor="6"/>
<road id="1" length="{length}" junction="-1"><planView>
<geometry s="0" x="0" y="0" hdg="0.3" length="{length}">{shape}</geometry></planView>
<lanes><laneOffset s="0" a="0.3" b="0.01" c="-1e-4" d="1e-7"/><laneSection s="0">
<left><lane id="1" type="driving"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></left>
<center><lane id="0" type="driving"/></center>
<right><lane id="-1" type="driving"><width sOffset="0" a="3.2" b="0.004" c="-2e-5" d="0"/></lane>
<lane id="-2" type="driving"><width sOffset="0" a="3.5" b="0" c="0" d="0"/></lane></right>
</laneSection></lanes></road></OpenDRIVE>
"""


def profile_points(road: Road, spacing: float = 0.02):
    """The centreline the Road's curvature profile defines, from s = 0 to its end:
    Simpson's rule on its exact heading."""
    s = np.linspace(0.0, road.length, int(math.ceil(road.length / spacing)) + 1)
    heading, mid = road.heading_at(s), road.heading_at(0.5 * (s[1:] + s[:-1]))
    step = np.diff(s) / 6.0
    dx = step * (np.cos(heading[:-1]) + 4 * np.cos(mid) + np.cos(heading[1:]))
    dy = step * (np.sin(heading[:-1]) + 4 * np.sin(mid) + np.sin(heading[1:]))
    return road.start_x + np.append(0.0, np.cumsum(dx)), road.start_y + np.append(0.0, np.cumsum(dy))


def farthest(px, py, line_x, line_y) -> float:
    """Largest distance of the points p from the polyline (its segments, not only its
    vertices): each point against the three segments around its nearest vertex."""
    vertices = np.column_stack([line_x, line_y])
    points = np.column_stack([px, py])
    nearest = cKDTree(vertices).query(points)[1]
    best = np.full(len(px), np.inf)
    for offset in (-1, 0, 1):
        i = np.clip(nearest + offset, 0, len(line_x) - 2)
        seg = vertices[i + 1] - vertices[i]
        rel = points - vertices[i]
        along = np.clip(np.sum(rel * seg, axis=1) / np.sum(seg * seg, axis=1), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(rel - along[:, None] * seg, axis=1))
    return float(best.max())


def hausdorff(ax, ay, bx, by) -> float:
    """Largest distance from either polyline's vertices to the other polyline."""
    return max(farthest(ax, ay, bx, by), farthest(bx, by, ax, ay))


def opendrive_rows():
    # The synthetic maps live in a folder removed when the rows are done (or abandoned).
    with tempfile.TemporaryDirectory(prefix="bicycle-env-real-roads-") as folder:
        yield from _opendrive_rows(Path(folder))


def _opendrive_rows(tmp: Path):
    (tmp / "poly3.xodr").write_text(SYNTHETIC.format(length=150.0, shape='<poly3 a="0" b="0.05" c="0.002" d="-2e-5"/>'))
    (tmp / "param_poly3_normalized.xodr").write_text(SYNTHETIC.format(
        length=150.0, shape='<paramPoly3 aU="0" bU="150" cU="-2.25" dU="0.3375" aV="0" bV="0" cV="45" '
                            'dV="-50.625" pRange="normalized"/>'))
    cases = [("line, arc, spiral", DATA / "opendrive" / "curves.xodr", 1, -1),
             ("line, arc, spiral", DATA / "opendrive" / "curves.xodr", 1, -2),
             ("paramPoly3 arcLength", DATA / "opendrive" / "e6mini.xodr", 0, -2),
             ("paramPoly3 arcLength", DATA / "opendrive" / "e6mini.xodr", 0, -4),
             ("arc (closed)", DATA / "opendrive" / "circle_300m.xodr", 1, -1),
             ("poly3 + offset + width", tmp / "poly3.xodr", 1, -2),
             ("paramPoly3 normalized + offset + width", tmp / "param_poly3_normalized.xodr", 1, -2)]
    for kind, path, road_id, lane_id in cases:
        road = Road.from_opendrive(path, road_id, lane_id, follow_links=False)
        odr = parse_opendrive(path)
        x, y = lane_centre_points(odr, road_id, lane_id, spacing=0.02)
        bound = lane_piece(odr.roads[str(road_id)], lane_ids_along(odr.roads[str(road_id)], lane_id, True)).error_bound
        yield kind, f"{path.name} road {road_id} lane {lane_id}", road.length, len(road.knot_s), \
            hausdorff(*profile_points(road), x, y), bound


def track_rows():
    for name in ("Monza", "Spa", "Norisring"):
        path = DATA / "tracks" / f"{name}.csv"
        data = np.loadtxt(path, delimiter=",", comments="#")
        start = time.perf_counter()
        road = Road.from_track_csv(path)
        seconds = time.perf_counter() - start
        error = np.abs(fit_errors(road, data[:, 0], data[:, 1]))
        s = np.linspace(0.0, road.length, int(road.length / 0.1) + 1)
        heading = road.heading_at(s)
        mid = road.heading_at(0.5 * (s[1:] + s[:-1]))
        w = np.diff(s) / 6.0
        gap_x = np.sum(w * (np.cos(heading[:-1]) + 4 * np.cos(mid) + np.cos(heading[1:])))
        gap_y = np.sum(w * (np.sin(heading[:-1]) + 4 * np.sin(mid) + np.sin(heading[1:])))
        turns = (heading[-1] - heading[0]) / (2 * math.pi)
        yield (name, len(data), road.length, len(road.knot_s), error.max(), math.sqrt(np.mean(error**2)),
               abs(turns - round(turns)) * 2 * math.pi, math.hypot(gap_x, gap_y),
               float(np.max(np.abs(road.knot_curvature))), seconds)


def main(argv=None) -> None:
    require_extras(PROG, COMMAND_EXTRAS)
    argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter).parse_args(argv)
    block = machine.start(PROG, ESTIMATE_S, argv)
    print("OpenDRIVE lane centres: Road vs closed-form geometry")
    print(f"| {'geometry':<38} | {'lane':<34} | length [m] | knots | max distance [m] | a-priori bound [m] |")
    print(f"|{'-' * 40}|{'-' * 36}|-----------:|------:|-----------------:|-------------------:|")
    for kind, lane, length, knots, distance, bound in opendrive_rows():
        print(f"| {kind:<38} | {lane:<34} | {length:10.1f} | {knots:5d} | {distance:16.2e} | {bound:18.1e} |")
    print()
    print("Circuits (racetrack-database): survey points vs fitted centreline, lap closure")
    print("| track | points | lap [m] | knots | max error [m] | RMS error [m] | heading gap [rad] | position gap [m] | max curvature [1/m] | fit [s] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, n, length, knots, worst, rms, heading_gap, position_gap, kappa, seconds in track_rows():
        print(f"| {name} | {n} | {length:.1f} | {knots} | {worst:.3f} | {rms:.3f} | {heading_gap:.1e} | "
              f"{position_gap:.1e} | {kappa:.3f} | {seconds:.2f} |")
    machine.finish(block)
    print(f"\ntook {machine.format_seconds(block['elapsed_s'])}")


if __name__ == "__main__":
    main()
