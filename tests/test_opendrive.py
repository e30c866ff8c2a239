"""The OpenDRIVE reader against the file's geometry evaluated here in closed form.

The reference evaluation below is written independently of bicycle_env.roads.readers.opendrive: it
parses the (trusted, test-written) files with the standard library and computes
positions, not curvature: lines and arcs directly, spirals with Fresnel integrals,
poly3 and paramPoly3 from their polynomials, lane centres and edges as offsets along
the reference line's normal. The reader's Road is checked by integrating its own
curvature profile and comparing point sets (both directions) and the ends.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.special import fresnel

from bicycle_env import Road
from bicycle_env.roads.readers.opendrive import read_opendrive

ACCURACY = 0.01  # m: the bar for the lane centre
DATA = Path(__file__).resolve().parents[1] / "bicycle_env" / "data" / "opendrive"


# --- reference evaluation (closed form) ---------------------------------------

def _spiral(x0, y0, h0, k0, k1, length, u):
    rate = (k1 - k0) / length
    if rate == 0.0:
        if k0 == 0.0:
            return x0 + u * math.cos(h0), y0 + u * math.sin(h0), h0 + 0 * u
        th = h0 + k0 * u
        return x0 + (np.sin(th) - math.sin(h0)) / k0, y0 - (np.cos(th) - math.cos(h0)) / k0, th
    # theta(t) = h0 + k0 t + rate t^2 / 2 = phase + (rate / 2) (t + k0 / rate)^2
    phase = h0 - k0 * k0 / (2.0 * rate)
    scale = math.sqrt(abs(rate) / math.pi)
    s_a, c_a = fresnel((0.0 + k0 / rate) * scale)
    s_b, c_b = fresnel((u + k0 / rate) * scale)
    real = (c_b - c_a) / scale
    imag = math.copysign(1.0, rate) * (s_b - s_a) / scale
    x = x0 + real * math.cos(phase) - imag * math.sin(phase)
    y = y0 + real * math.sin(phase) + imag * math.cos(phase)
    return x, y, h0 + u * (k0 + 0.5 * rate * u)


def _reference(g, s):
    """(x, y, tangent heading) of plan-view record ``g`` (an Element) at road s."""
    f = {k: float(v) for k, v in g.attrib.items()}
    shape = g[0]
    c = {k: float(v) for k, v in shape.attrib.items() if k != "pRange"}
    u = s - f["s"]
    x0, y0, h0, length = f["x"], f["y"], f["hdg"], f["length"]
    cos0, sin0 = math.cos(h0), math.sin(h0)
    if shape.tag == "line":
        return _spiral(x0, y0, h0, 0.0, 0.0, length, u)
    if shape.tag == "arc":
        return _spiral(x0, y0, h0, c["curvature"], c["curvature"], length, u)
    if shape.tag == "spiral":
        return _spiral(x0, y0, h0, c["curvStart"], c["curvEnd"], length, u)
    if shape.tag == "poly3":
        a, b, cc, d = (c.get(k, 0.0) for k in "abcd")
        grid = np.linspace(0.0, 2.0 * length, 400001)  # local u; arc length by the trapezoid rule
        arc = cumulative_trapezoid(np.sqrt(1.0 + (b + 2 * cc * grid + 3 * d * grid**2) ** 2), grid, initial=0.0)
        lu = np.interp(u, arc, grid)
        v = a + b * lu + cc * lu**2 + d * lu**3
        return (x0 + lu * cos0 - v * sin0, y0 + lu * sin0 + v * cos0,
                h0 + np.arctan(b + 2 * cc * lu + 3 * d * lu**2))
    p = u if shape.get("pRange", "normalized") == "arcLength" else u / length
    pu = c.get("aU", 0) + c.get("bU", 0) * p + c.get("cU", 0) * p**2 + c.get("dU", 0) * p**3
    pv = c.get("aV", 0) + c.get("bV", 0) * p + c.get("cV", 0) * p**2 + c.get("dV", 0) * p**3
    du = c.get("bU", 0) + 2 * c.get("cU", 0) * p + 3 * c.get("dU", 0) * p**2
    dv = c.get("bV", 0) + 2 * c.get("cV", 0) * p + 3 * c.get("dV", 0) * p**2
    return x0 + pu * cos0 - pv * sin0, y0 + pu * sin0 + pv * cos0, h0 + np.arctan2(dv, du)


def _cubic_at(records, s, s_base=0.0):
    """Value of the OpenDRIVE cubic records (laneOffset: s, width: sOffset) at s."""
    out = np.zeros_like(s)
    starts = [s_base + float(r.get("s", r.get("sOffset"))) for r in records]
    for i, r in enumerate(records):
        ds = s - starts[i]
        mask = s >= starts[i] if i else np.ones_like(s, dtype=bool)
        a, b, c, d = (float(r.get(k, 0.0)) for k in "abcd")
        out = np.where(mask, a + b * ds + c * ds**2 + d * ds**3, out)
    return out


def exact_lane(path, road_id, lane_id, spacing=0.02):
    """Dense (x, y) of a lane's centre and its two edges, in road s order."""
    road = next(r for r in ET.parse(path).getroot().iter("road") if r.get("id") == str(road_id))
    length = float(road.get("length"))
    s = np.linspace(0.0, length, int(length / spacing) + 2)
    x, y, th = np.empty_like(s), np.empty_like(s), np.empty_like(s)
    geoms = road.find("planView").findall("geometry")
    starts = [float(g.get("s")) for g in geoms]
    for i, g in enumerate(geoms):
        m = (s >= starts[i]) & (s <= (starts[i + 1] if i + 1 < len(geoms) else length))
        x[m], y[m], th[m] = _reference(g, s[m])
    lanes = road.find("lanes")
    offset = _cubic_at(lanes.findall("laneOffset"), s)
    inner, own = np.zeros_like(s), np.zeros_like(s)
    sections = lanes.findall("laneSection")
    sec_starts = [float(sec.get("s")) for sec in sections]
    sign = 1.0 if lane_id > 0 else -1.0
    for i, sec in enumerate(sections):
        m = s >= sec_starts[i]
        if i + 1 < len(sections):
            m &= s < sec_starts[i + 1]
        by_id = {int(lane.get("id")): lane for lane in sec.iter("lane")}
        widths = [_cubic_at(by_id[k].findall("width"), s, sec_starts[i])
                  for k in range(int(sign), lane_id + int(sign), int(sign))]
        inner = np.where(m, sum(widths[:-1]) if len(widths) > 1 else 0.0, inner)
        own = np.where(m, widths[-1], own)
    nx, ny = -np.sin(th), np.cos(th)
    centre_t = offset + sign * (inner + 0.5 * own)
    edges = [offset + sign * (inner + own), offset + sign * inner]
    return [(x + t * nx, y + t * ny) for t in [centre_t, *edges]]


def road_points(road, spacing=0.05):
    """The Road's own centreline: Simpson integration of its exact heading."""
    s = np.linspace(0.0, road.length, int(road.length / spacing) + 2)
    mid = road.heading_at(0.5 * (s[1:] + s[:-1]))
    h = road.heading_at(s)
    w = np.diff(s) / 6.0
    x = road.start_x + np.concatenate(([0.0], np.cumsum(w * (np.cos(h[:-1]) + 4 * np.cos(mid) + np.cos(h[1:])))))
    y = road.start_y + np.concatenate(([0.0], np.cumsum(w * (np.sin(h[:-1]) + 4 * np.sin(mid) + np.sin(h[1:])))))
    return s, x, y, h


def distance_to_polyline(px, py, qx, qy):
    """Distance of each point p to the polyline q (exact, segment by segment)."""
    from scipy.spatial import cKDTree
    nearest = cKDTree(np.column_stack([qx, qy])).query(np.column_stack([px, py]))[1]
    best = np.full(len(px), np.inf)
    for shift in (-1, 0):
        i = np.clip(nearest + shift, 0, len(qx) - 2)
        ax, ay, bx, by = qx[i], qy[i], qx[i + 1], qy[i + 1]
        t = np.clip(((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / ((bx - ax) ** 2 + (by - ay) ** 2), 0, 1)
        best = np.minimum(best, np.hypot(px - ax - t * (bx - ax), py - ay - t * (by - ay)))
    return best


def centre_error(road, exact_xy):
    """Largest distance [m] between the Road's centreline and the exact lane centre
    (both ways), and the distances between their start points and end points."""
    _, x, y, _ = road_points(road)
    qx, qy = exact_xy
    there = distance_to_polyline(x, y, qx, qy).max()
    back = distance_to_polyline(qx, qy, x, y).max()
    return max(there, back)


def ends_error(road, start_xy, end_xy):
    _, x, y, _ = road_points(road)
    return max(math.hypot(x[0] - start_xy[0], y[0] - start_xy[1]),
               math.hypot(x[-1] - end_xy[0], y[-1] - end_xy[1]))


def edge_error(road, exact_edges):
    """Largest distance [m] of the Road's lane edges (centre +- boundary along its
    normal) from the exact edges, 1 m clear of the ends (where the offset changes
    along s, an edge's end is not across from the centre's end)."""
    s, x, y, h = road_points(road, spacing=0.25)
    inside = (s > 1.0) & (s < road.length - 1.0)
    s, x, y, h = s[inside], x[inside], y[inside], h[inside]
    left = road.left_width_at(s)
    right = road.right_width_at(s)
    worst = 0.0
    for sign, width in ((1.0, left), (-1.0, right)):
        ex, ey = x - sign * width * np.sin(h), y + sign * width * np.cos(h)
        worst = max(worst, min(distance_to_polyline(ex, ey, *edge).max() for edge in exact_edges))
    return worst


# --- test files ---------------------------------------------------------------

HEADER = '<?xml version="1.0" encoding="UTF-8"?>\n<OpenDRIVE>\n<header revMajor="1" revMinor="6"/>\n'


def lanes_xml(sections=None, offsets=""):
    """<lanes> with sections given as (s, {lane id: [(sOffset, a, b, c, d), ...]})."""
    sections = sections or [(0.0, {-2: [(0, 3.0, 0, 0, 0)], -1: [(0, 3.5, 0, 0, 0)],
                                   1: [(0, 3.5, 0, 0, 0)]})]
    out = [f"<lanes>{offsets}"]
    for s0, lanes in sections:
        out.append(f'<laneSection s="{s0}">')
        for side, pick in (("left", lambda k: k > 0), ("right", lambda k: k < 0)):
            out.append(f"<{side}>")
            for k in sorted((k for k in lanes if pick(k)), key=abs):
                widths = "".join(f'<width sOffset="{w[0]}" a="{w[1]}" b="{w[2]}" c="{w[3]}" d="{w[4]}"/>'
                                 for w in lanes[k])
                out.append(f'<lane id="{k}" type="driving">{widths}</lane>')
            out.append(f"</{side}>")
            if side == "left":
                out.append('<center><lane id="0" type="driving"/></center>')
        out.append("</laneSection>")
    out.append("</lanes>")
    return "".join(out)


def road_xml(road_id, geometries, length, lanes=None, link="", junction="-1"):
    geo = "".join(f'<geometry s="{s}" x="{x}" y="{y}" hdg="{h}" length="{L}">{shape}</geometry>'
                  for s, x, y, h, L, shape in geometries)
    return (f'<road id="{road_id}" length="{length}" junction="{junction}"><link>{link}</link>'
            f"<planView>{geo}</planView>{lanes or lanes_xml()}</road>\n")


def write(tmp_path, body, name="map.xodr"):
    path = tmp_path / name
    path.write_text(HEADER + body + "</OpenDRIVE>\n")
    return path


def chain_geometries(x0, y0, h0, pieces):
    """Plan-view records that join: pieces of (length, shape XML, curvature start, end)
    for line/arc/spiral, with the start pose of each computed by the reference."""
    out, s = [], 0.0
    x, y, h = x0, y0, h0
    for length, shape in pieces:
        out.append((s, x, y, h, length, shape))
        g = ET.fromstring(f'<geometry s="{s}" x="{x}" y="{y}" hdg="{h}" length="{length}">{shape}</geometry>')
        x, y, h = (float(np.asarray(v)) for v in _reference(g, np.array(s + length)))
        s += length
    return out, s


CLOTHOID_ROAD = [(40.0, "<line/>"), (60.0, '<spiral curvStart="0" curvEnd="0.02"/>'),
                 (50.0, '<arc curvature="0.02"/>'), (60.0, '<spiral curvStart="0.02" curvEnd="-0.015"/>'),
                 (30.0, '<arc curvature="-0.015"/>'), (45.0, '<spiral curvStart="-0.015" curvEnd="0"/>'),
                 (30.0, "<line/>")]


def _check_lane(path, road_id, lane_id, **kwargs):
    road = read_opendrive(path, road_id, lane_id, follow_links=False, **kwargs)
    centre, *edges = exact_lane(path, road_id, lane_id)
    if (lane_id > 0):  # driven against s
        centre = (centre[0][::-1], centre[1][::-1])
    start = (centre[0][0], centre[1][0])
    end = (centre[0][-1], centre[1][-1])
    return road, centre_error(road, centre), ends_error(road, start, end), edge_error(road, edges)


# --- geometry types -------------------------------------------------------------

@pytest.mark.parametrize("lane_id", [-1, -2, 1])
def test_line_arc_spiral_lane_centres_within_a_centimetre(tmp_path, lane_id):
    geometries, length = chain_geometries(10.0, -5.0, 0.3, CLOTHOID_ROAD)
    path = write(tmp_path, road_xml(1, geometries, length))
    road, centre, ends, edges = _check_lane(path, 1, lane_id)
    assert centre < ACCURACY and ends < ACCURACY and edges < ACCURACY, (centre, ends, edges)
    assert road.lane_width == pytest.approx(3.5 if abs(lane_id) == 1 else 3.0)


def test_reference_line_of_clothoids_is_exact_with_one_segment_per_record(tmp_path):
    # With no offset (the centre of a zero-offset lane of width 0 cannot exist, so:
    # a lane offset that puts lane -1's centre on the reference line).
    geometries, length = chain_geometries(0.0, 0.0, 0.0, CLOTHOID_ROAD)
    path = write(tmp_path, road_xml(1, geometries, length, lanes_xml(
        offsets='<laneOffset s="0" a="1.75" b="0" c="0" d="0"/>')))
    road = read_opendrive(path, 1, -1)
    # Each plan-view record is one curvature segment: two knots per record.
    assert len(road.knot_s) <= 2 * len(CLOTHOID_ROAD)
    ref_k = [0, 0, 0.02, 0.02, 0.02, -0.015, -0.015, -0.015, 0]
    assert np.allclose(road.curvature_at([20, 40, 100, 125, 150, 210, 225, 240, 300]), ref_k, atol=1e-12)
    centre, _, _ = exact_lane(path, 1, -1)
    assert centre_error(road, centre) < 1e-4


def test_poly3_with_offset_and_width_cubics(tmp_path):
    poly = '<poly3 a="0" b="0.05" c="0.002" d="-0.00002"/>'
    lanes = lanes_xml([(0.0, {-1: [(0, 3.5, 0.01, -1e-4, 0)], -2: [(0, 3.0, 0, 2e-4, -1e-6)],
                              1: [(0, 3.5, 0, 0, 0)]})],
                      offsets='<laneOffset s="0" a="0.5" b="-0.01" c="1e-4" d="0"/>')
    path = write(tmp_path, road_xml(7, [(0.0, 1.0, 2.0, -0.5, 120.0, poly)], 120.0, lanes))
    for lane_id in (-1, -2, 1):
        _, centre, ends, edges = _check_lane(path, 7, lane_id)
        assert centre < ACCURACY and ends < ACCURACY and edges < ACCURACY, (lane_id, centre, ends, edges)


@pytest.mark.parametrize("p_range", ["arcLength", "normalized"])
def test_param_poly3_both_p_ranges(tmp_path, p_range):
    length = 150.0
    scale = 1.0 if p_range == "arcLength" else length  # the same curve either way
    coefficients = dict(aU=0, bU=1.0 * scale, cU=-1e-4 * scale**2, dU=1e-7 * scale**3,
                        aV=0, bV=0, cV=2e-3 * scale**2, dV=-1.5e-5 * scale**3)
    shape = "<paramPoly3 " + " ".join(f'{k}="{v!r}"' for k, v in coefficients.items()) + \
        f' pRange="{p_range}"/>'
    lanes = lanes_xml(offsets='<laneOffset s="0" a="0" b="0.02" c="0" d="-1e-6"/>')
    path = write(tmp_path, road_xml(3, [(0.0, 0.0, 0.0, 1.0, length, shape)], length, lanes))
    for lane_id in (-1, -2, 1):
        _, centre, ends, edges = _check_lane(path, 3, lane_id)
        assert centre < ACCURACY and ends < ACCURACY and edges < ACCURACY, (lane_id, centre, ends, edges)


def test_several_lane_sections_with_changing_widths(tmp_path):
    geometries, length = chain_geometries(0.0, 0.0, 0.0, CLOTHOID_ROAD)
    # Lane -1 widens from 3.0 to 3.6 m over section 2 (a cubic with zero slope at both
    # ends), so lane -2's centre moves out smoothly; lane -2 itself widens from s = 130 m
    # (a second width record); section 3 holds the widths reached.
    widen = (0, 3.0, 0, 3 * 0.6 / 100**2, -2 * 0.6 / 100**3)
    sections = [(0.0, {-1: [(0, 3.0, 0, 0, 0)], -2: [(0, 3.2, 0, 0, 0)], 1: [(0, 3.5, 0, 0, 0)]}),
                (80.0, {-1: [widen], -2: [(0, 3.2, 0, 0, 0), (50.0, 3.2, 0, 3 * 0.2 / 50**2, -2 * 0.2 / 50**3)],
                        1: [(0, 3.5, 0, 0, 0)]}),
                (180.0, {-1: [(0, 3.6, 0, 0, 0)], -2: [(0, 3.4, 0, 0, 0)], 1: [(0, 3.5, 0, 0, 0)]})]
    path = write(tmp_path, road_xml(1, geometries, length, lanes_xml(sections)))
    for lane_id in (-1, -2):
        road, centre, ends, edges = _check_lane(path, 1, lane_id)
        assert centre < ACCURACY and ends < ACCURACY and edges < ACCURACY, (lane_id, centre, ends, edges)
    road = read_opendrive(path, 1, -2)
    assert road.lane_width == pytest.approx(3.2, abs=1e-3)  # the narrowest width, across the centre
    assert float(road.left_width_at(road.length - 1.0)) == pytest.approx(1.7, abs=1e-6)


# --- chaining -------------------------------------------------------------------

def _three_roads(tmp_path, junction=False):
    """Road 1 -> road 2 (its start) -> road 3 entered at its end (driven backwards)."""
    g1, l1 = chain_geometries(0.0, 0.0, 0.0, [(50.0, "<line/>"), (40.0, '<spiral curvStart="0" curvEnd="0.01"/>')])
    end1 = ET.fromstring('<geometry s="{}" x="{}" y="{}" hdg="{}" length="{}">{}</geometry>'.format(*g1[-1]))
    x, y, h = (float(np.asarray(v)) for v in _reference(end1, np.array(l1)))
    g2, l2 = chain_geometries(x, y, h, [(60.0, '<arc curvature="0.01"/>'), (40.0, '<spiral curvStart="0.01" curvEnd="0"/>')])
    end2 = ET.fromstring('<geometry s="{}" x="{}" y="{}" hdg="{}" length="{}">{}</geometry>'.format(*g2[-1]))
    x, y, h = (float(np.asarray(v)) for v in _reference(end2, np.array(l2 - g2[-1][0] + g2[-1][0])))
    # Road 3 runs the other way: it starts 70 m further on and ends where road 2 ends.
    g3 = [(0.0, x + 70.0 * math.cos(h), y + 70.0 * math.sin(h), h + math.pi, 70.0, "<line/>")]
    lanes2 = lanes_xml()
    lanes3 = lanes_xml([(0.0, {1: [(0, 3.5, 0, 0, 0)], 2: [(0, 3.0, 0, 0, 0)], -1: [(0, 3.5, 0, 0, 0)]})])
    if junction:
        body = (road_xml(1, g1, l1, link='<successor elementType="junction" elementId="9"/>')
                + road_xml(2, g2, l2, link='<predecessor elementType="road" elementId="1" contactPoint="end"/>'
                           '<successor elementType="road" elementId="3" contactPoint="end"/>', junction="9")
                + road_xml(3, g3, 70.0, lanes3, link='<successor elementType="junction" elementId="9"/>')
                + '<junction id="9"><connection id="0" incomingRoad="1" connectingRoad="2" '
                  'contactPoint="start"><laneLink from="-2" to="-2"/></connection></junction>')
    else:
        body = (road_xml(1, g1, l1, link='<successor elementType="road" elementId="2" contactPoint="start"/>')
                + road_xml(2, g2, l2, lanes2, link='<predecessor elementType="road" elementId="1" contactPoint="end"/>'
                           '<successor elementType="road" elementId="3" contactPoint="end"/>')
                + road_xml(3, g3, 70.0, lanes3, link='<successor elementType="road" elementId="2" contactPoint="end"/>'))
    return write(tmp_path, body), (l1, l2, 70.0)


def test_chained_roads_and_a_road_driven_backwards(tmp_path):
    path, _ = _three_roads(tmp_path)
    road = read_opendrive(path, 1, -2)
    # Road 3 has no lane -2 of its own to the right: entered at its end, the lane is 2.
    parts = [exact_lane(path, 1, -2)[0], exact_lane(path, 2, -2)[0], exact_lane(path, 3, 2)[0]]
    parts[2] = (parts[2][0][::-1], parts[2][1][::-1])
    exact = (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
    assert road.length == pytest.approx(sum(np.sum(np.hypot(np.diff(p[0]), np.diff(p[1]))) for p in parts), abs=ACCURACY)
    assert centre_error(road, exact) < ACCURACY
    assert ends_error(road, (exact[0][0], exact[1][0]), (exact[0][-1], exact[1][-1])) < ACCURACY
    # Lane 2 of road 3 is 3.0 m wide: the boundaries follow the lanes.
    assert float(road.left_width_at(road.length - 1.0)) == pytest.approx(1.5)
    assert float(road.left_width_at(1.0)) == pytest.approx(1.5)
    assert not road.closed and road.lap_length == math.inf
    # Only the first road when links are not followed.
    first = np.sum(np.hypot(np.diff(parts[0][0]), np.diff(parts[0][1])))
    assert read_opendrive(path, 1, -2, follow_links=False).length == pytest.approx(first, abs=ACCURACY)


def test_a_junction_in_the_way_is_refused_unless_a_route_is_given(tmp_path):
    path, _ = _three_roads(tmp_path, junction=True)
    with pytest.raises(ValueError, match="junction '9'.*route"):
        read_opendrive(path, 1, -2)
    via = read_opendrive(path, 1, -2, route=[1, 2, 3])
    (tmp_path / "plain").mkdir()
    plain = read_opendrive(_three_roads(tmp_path / "plain", junction=False)[0], 1, -2)
    assert via.length == pytest.approx(plain.length, abs=1e-9)
    assert np.allclose(via.knot_curvature, plain.knot_curvature, atol=1e-12)
    with pytest.raises(ValueError, match="road '1'.*road '3'.*not linked"):
        read_opendrive(path, 1, -2, route=[1, 3])


def test_a_road_linked_to_itself_is_a_closed_circuit(tmp_path):
    radius = 100.0
    length = 2 * math.pi * radius
    link = ('<predecessor elementType="road" elementId="5" contactPoint="end"/>'
            '<successor elementType="road" elementId="5" contactPoint="start"/>')
    path = write(tmp_path, road_xml(5, [(0.0, 0.0, 0.0, 0.0, length, f'<arc curvature="{1 / radius!r}"/>')],
                                    length, link=link))
    road = read_opendrive(path, 5, -1)
    assert road.closed and road.lap_length == pytest.approx(2 * math.pi * (radius + 1.75))
    assert np.allclose(road.knot_curvature, 1.0 / (radius + 1.75))
    left = read_opendrive(path, 5, 1)  # driven the other way round, clockwise
    assert left.closed and np.allclose(left.knot_curvature, -1.0 / (radius - 1.75))


def test_left_lane_of_a_left_hand_traffic_road_runs_along_s(tmp_path):
    geometries, length = chain_geometries(0.0, 0.0, 0.0, CLOTHOID_ROAD)
    body = road_xml(1, geometries, length).replace('<road id="1"', '<road rule="LHT" id="1"')
    road = read_opendrive(write(tmp_path, body), 1, 1)
    assert road.start_x == pytest.approx(-1.75 * math.sin(0.0)) and road.start_y == pytest.approx(1.75)


# --- shipped maps -----------------------------------------------------------------

@pytest.mark.parametrize("name, road_id, lane_id, closed", [
    ("e6mini.xodr", 0, -2, False), ("e6mini.xodr", 0, 3, False), ("curves.xodr", 1, -1, False),
    ("circle_300m.xodr", 1, -1, True)])
def test_shipped_maps_within_a_centimetre(name, road_id, lane_id, closed):
    road, centre, ends, edges = _check_lane(DATA / name, road_id, lane_id)
    assert centre < ACCURACY and ends < ACCURACY and edges < ACCURACY, (centre, ends, edges)
    assert Road.from_opendrive(DATA / name, road_id, lane_id).closed == closed



@pytest.mark.parametrize("name, road_id, lane_id", [("e6mini.xodr", 0, -2), ("e6mini.xodr", 0, 3),
                                                    ("curves.xodr", 1, -1)])
def test_the_roads_samples_and_from_frenet_reach_the_lanes_true_end(name, road_id, lane_id):
    # The Road's sampled geometry ends at its length, so its last sample and
    # from_frenet(length) are the lane's end, against the independent evaluation.
    road = read_opendrive(DATA / name, road_id, lane_id, follow_links=False)
    centre, *_ = exact_lane(DATA / name, road_id, lane_id)
    end = (centre[0][0], centre[1][0]) if lane_id > 0 else (centre[0][-1], centre[1][-1])
    x, y, _ = road.from_frenet(road.length, 0.0, 0.0)
    assert math.hypot(x - end[0], y - end[1]) < 1e-3
    assert math.hypot(road.x[-1] - end[0], road.y[-1] - end[1]) < 1e-3

# --- bad files ----------------------------------------------------------------------

def test_bad_files_raise_one_value_error_naming_the_element(tmp_path):
    line = [(0.0, 0.0, 0.0, 0.0, 100.0, "<line/>")]
    ok = road_xml(1, line, 100.0)
    cases = {
        "malformed": (HEADER + ok[:-20], "malformed XML"),
        "clothoid": (HEADER + ok.replace("<line/>", '<clothoid a="1"/>') + "</OpenDRIVE>",
                     r"<clothoid> of road '1' at s=0.0: unknown geometry type"),
        "no hdg": (HEADER + ok.replace('hdg="0.0" ', "") + "</OpenDRIVE>",
                   r"<geometry> of road '1' at s=0.0: attribute 'hdg' is missing"),
        "nan": (HEADER + ok.replace('x="0.0"', 'x="nan"') + "</OpenDRIVE>", "not finite"),
        "gap": (HEADER + road_xml(1, [(0.0, 0, 0, 0, 50.0, "<line/>"), (50.0, 50.0, 0.1, 0, 50.0, "<line/>")],
                                  100.0) + "</OpenDRIVE>", r"<geometry> line of road '1' at s=50.0.*gap"),
        "root": ("<?xml version='1.0'?><OpenSCENARIO/>", "not <OpenDRIVE>"),
    }
    for label, (text, message) in cases.items():
        path = tmp_path / f"{label}.xodr"
        path.write_text(text)
        with pytest.raises(ValueError, match=message):
            read_opendrive(path)
    border = ok.replace('<lane id="-1" type="driving"><width sOffset="0" a="3.5" b="0" c="0" d="0"/>',
                        '<lane id="-1" type="driving"><border sOffset="0" a="3.5" b="0" c="0" d="0"/>')
    with pytest.raises(ValueError, match=r"<lane> -1 of road '1' at s=0.0: has <border> records"):
        read_opendrive(write(tmp_path, border, "border.xodr"), 1, -2)
    closing = ok.replace('<lane id="-2" type="driving"><width sOffset="0" a="3.0" b="0" c="0" d="0"/>',
                         '<lane id="-2" type="driving"><width sOffset="0" a="3.0" b="-0.03" c="0" d="0"/>')
    with pytest.raises(ValueError, match="lane -2 of road '1' has no width at 100.0"):
        read_opendrive(write(tmp_path, closing, "closing.xodr"), 1, -2)
    path = write(tmp_path, ok)
    with pytest.raises(ValueError, match="no road with id '2'"):
        read_opendrive(path, road_id=2)
    with pytest.raises(ValueError, match="road '1' has no lane -3"):
        read_opendrive(path, road_id=1, lane_id=-3)
    with pytest.raises(ValueError, match="lane_id must be a nonzero int"):
        read_opendrive(path, road_id=1, lane_id=0)
    with pytest.raises(ValueError, match="cannot read"):
        read_opendrive(tmp_path / "missing.xodr")
    with pytest.raises(ValueError, match="route must name at least one road"):
        read_opendrive(path, route=[])
    with pytest.raises(ValueError, match="road_id 2 is not the first road of the route"):
        read_opendrive(path, road_id=2, route=[1])
    with pytest.raises(ValueError, match=r"road '7' \(after road '1'\) is not in the map"):
        read_opendrive(path, route=[1, 7])


def test_entity_bombs_and_external_entities_are_refused(tmp_path):
    bomb = ('<?xml version="1.0"?>\n<!DOCTYPE OpenDRIVE [\n<!ENTITY a "aaaaaaaaaa">\n'
            + "".join(f'<!ENTITY {n} "{("&" + p + ";") * 10}">\n' for p, n in zip("abcdefgh", "bcdefghi"))
            + ']>\n<OpenDRIVE><header name="&i;"/></OpenDRIVE>\n')
    external = ('<?xml version="1.0"?>\n<!DOCTYPE OpenDRIVE [\n<!ENTITY secret SYSTEM "file:///etc/passwd">\n]>\n'
                '<OpenDRIVE><header name="&secret;"/></OpenDRIVE>\n')
    for label, text in (("bomb", bomb), ("external", external)):
        path = tmp_path / f"{label}.xodr"
        path.write_text(text)
        with pytest.raises(ValueError, match="refused an unsafe XML construct"):
            read_opendrive(path)
