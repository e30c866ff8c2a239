"""OpenDRIVE maps: the centre of one lane, chained across roads, as a :class:`Road`.

:func:`read_opendrive` (also ``Road.from_opendrive``) reads an ASAM OpenDRIVE file
(``.xodr``, revisions 1.4 to 1.8) and follows one lane from a start road along the
successor/predecessor links. What it reads:

* the plan view of each road (its reference line): ``line``, ``arc``, ``spiral``
  (curvature linear in s), ``poly3`` (local v(u), s the arc length) and
  ``paramPoly3`` (u(p), v(p) with ``pRange`` ``arcLength``, p = s - s0, or
  ``normalized``, p = (s - s0) / length);
* ``laneOffset`` records and the lane ``width`` records (cubic in ds from each
  ``sOffset``) of every lane section, which place the chosen lane's centre at
  t(s) = offset + (the widths of the lanes between it and the centre lane) + half its own
  width, to the left (lane id > 0) or right (lane id < 0) of the reference line;
* lane links between lane sections and between roads, the road links with their
  ``contactPoint`` (a road entered at its end is driven from its end to its start),
  and, given a ``route`` of road ids, the connecting roads inside junctions.

Not read: elevation, superelevation and lane heights (the model is planar, so a map
with hills or banked curves is read as its plan view: the road's arc length is the
plan-view arc length), ``border`` records instead of widths (refused), road marks,
objects, signals and speed records.

The result. The lane centre is the offset curve c(s) = r(s) + t(s) n(s) of the
reference line r; its heading phi(s) = theta(s) + atan2(t', rho (1 - kappa t)) and
curvature are known in closed form at every s (rho = |dr/ds|, 1 except for a
``paramPoly3``, whose parameter is not exactly its arc length). A :class:`Road` is a
curvature profile piecewise linear in its own arc length, so the reader splits the
lane into segments and gives each segment the straight line in arc length that has
the same integral and first moment as the true curvature (its L2 projection onto
linear functions, from 8-point Gauss-Legendre quadrature). Matching the integral
makes the heading exact at every knot, so errors do not accumulate along the road;
matching the first moment cancels the first-order position error of each segment. With
E the largest curvature error inside a segment of length h (sampled at its nodes) and
K the largest curvature there, the position error the segment adds at its end is at
most h^3 E (K / 4 + E / 8), the heading error inside it at most h E / 2, and the
position error inside it at most h^2 E / 2 more than at its start. Each smooth piece
(between geometry, lane-section, width and offset records) is split into 2^k equal
segments until the sum of the first bound plus the largest third is below
``POSITION_TOLERANCE`` and the boundary offsets, interpolated linearly between
knots, are within ``WIDTH_TOLERANCE`` of their cubic; ``LanePiece.error_bound`` is
the sum over the pieces plus the largest third bound. Lines and arcs at a constant offset, and spirals
on the reference line, are a single exact segment. Consecutive geometries, roads
and lane centres must join within ``JOIN_POSITION_TOLERANCE`` and
``JOIN_HEADING_TOLERANCE``: a heading kink cannot be a curvature profile.

The road's boundaries (see ``Road.boundary_s``) are half the lane width on either
side, times cos(atan2(t', rho (1 - kappa t))) where the offset changes along s (the
width measured across the lane centre instead of across the reference line).

Map files are untrusted input: the XML is parsed with ``defusedxml``, which refuses
every entity declaration, so entity-expansion bombs and external entities never
expand. Every bad file raises one ``ValueError`` that names the element, with its
road id and s where it has them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..road import DEFAULT_SAMPLE_SPACING, Road, RoadFormat, knots_from_segments, register_road_format

#: Bound [m] on the position error each smooth piece adds (see the module docstring).
POSITION_TOLERANCE = 1e-4
#: Largest error [m] of a boundary offset interpolated linearly between knots.
WIDTH_TOLERANCE = 1e-3
#: Largest gap [m] and heading kink [rad] between consecutive geometries, roads or
#: lane centres that is read as a join (files written in floating point have ~1e-8).
JOIN_POSITION_TOLERANCE = 1e-3
JOIN_HEADING_TOLERANCE = 1e-5
#: A piece starts with segments at most this long [m] or turning this much [rad],
#: so the quadrature nodes of the error estimate resolve the curvature.
MAX_START_SEGMENT = 50.0
MAX_START_TURN = 0.25
#: Pieces are halved at most this many times (2^14 segments per piece).
MAX_REFINEMENTS = 14

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(8)
_FINE_NODES, _FINE_WEIGHTS = np.polynomial.legendre.leggauss(16)


def _wrap(angle):
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------------------
# Parsed records.
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Cubic:
    """a + b ds + c ds^2 + d ds^3 with ds = s - s0 (a laneOffset or width record)."""

    s0: float
    a: float
    b: float
    c: float
    d: float

    def eval(self, s):
        """(value, d/ds, d2/ds2) at s."""
        u = np.asarray(s, dtype=np.float64) - self.s0
        return (self.a + u * (self.b + u * (self.c + u * self.d)),
                self.b + u * (2.0 * self.c + 3.0 * self.d * u),
                2.0 * self.c + 6.0 * self.d * u)


@dataclass(frozen=True)
class Geometry:
    """One plan-view record: starts at s0 [m], (x, y) [m], heading hdg [rad]."""

    road_id: str
    s0: float
    x: float
    y: float
    hdg: float
    length: float
    kind: str
    coefficients: tuple = ()  # spiral: (k0, k1); arc: (k,); poly3: (a, b, c, d);
    # paramPoly3: (aU, bU, cU, dU, aV, bV, cV, dV, scale), p = scale (s - s0)

    def where(self) -> str:
        return f"<geometry> {self.kind} of road {self.road_id!r} at s={self.s0!r}"

    def position(self, s):
        """Reference line (x, y) [m] at s [m] (arrays)."""
        u = np.asarray(s, dtype=np.float64) - self.s0
        cos0, sin0 = math.cos(self.hdg), math.sin(self.hdg)
        if self.kind == "line" or (self.kind == "arc" and self.coefficients[0] == 0.0):
            return self.x + u * cos0, self.y + u * sin0
        if self.kind == "arc":
            k = self.coefficients[0]
            theta = self.hdg + k * u
            return self.x + (np.sin(theta) - sin0) / k, self.y - (np.cos(theta) - cos0) / k
        if self.kind == "spiral":
            k0, k1 = self.coefficients
            x, y = _spiral_position(self.hdg, k0, (k1 - k0) / self.length, u)
            return self.x + x, self.y + y
        if self.kind == "poly3":
            a, b, c, d = self.coefficients
            lu = _poly3_u_of_arc_length(b, c, d, u)
            v = a + lu * (b + lu * (c + lu * d))
            return self.x + lu * cos0 - v * sin0, self.y + lu * sin0 + v * cos0
        au, bu, cu, du, av, bv, cv, dv, scale = self.coefficients
        p = scale * u
        pu = au + p * (bu + p * (cu + p * du))
        pv = av + p * (bv + p * (cv + p * dv))
        return self.x + pu * cos0 - pv * sin0, self.y + pu * sin0 + pv * cos0

    def evaluate(self, s):
        """Reference line at s [m] (arrays): heading theta [rad], rho = |dr/ds|,
        d rho/ds [1/m], curvature kappa [1/m] and d kappa/ds [1/m^2], in closed form."""
        u = np.asarray(s, dtype=np.float64) - self.s0
        zero = np.zeros_like(u)
        one = np.ones_like(u)
        if self.kind == "line" or (self.kind == "arc" and self.coefficients[0] == 0.0):
            return self.hdg + zero, one, zero, zero, zero
        if self.kind == "arc":
            k = self.coefficients[0]
            return self.hdg + k * u, one, zero, k + zero, zero
        if self.kind == "spiral":
            k0, k1 = self.coefficients
            rate = (k1 - k0) / self.length
            return self.hdg + u * (k0 + 0.5 * rate * u), one, zero, k0 + rate * u, rate + zero
        if self.kind == "poly3":
            _, b, c, d = self.coefficients
            lu = _poly3_u_of_arc_length(b, c, d, u)
            dv = b + lu * (2.0 * c + 3.0 * d * lu)
            ddv = 2.0 * c + 6.0 * d * lu
            stretch = 1.0 + dv * dv
            kappa = ddv / stretch**1.5
            # d kappa/du, and du/ds = 1 / sqrt(1 + v'^2).
            dkappa = (6.0 * d / stretch**1.5 - 3.0 * dv * ddv * ddv / stretch**2.5) / np.sqrt(stretch)
            return self.hdg + np.arctan(dv), one, zero, kappa, dkappa
        au, bu, cu, du, av, bv, cv, dv, scale = self.coefficients
        p = scale * u
        d1u, d1v = bu + p * (2.0 * cu + 3.0 * du * p), bv + p * (2.0 * cv + 3.0 * dv * p)
        d2u, d2v = 2.0 * cu + 6.0 * du * p, 2.0 * cv + 6.0 * dv * p
        d3u, d3v = 6.0 * du, 6.0 * dv
        speed2 = d1u * d1u + d1v * d1v
        speed = np.sqrt(speed2)
        cross = d1u * d2v - d1v * d2u
        kappa = cross / speed**3
        dkappa_dp = ((d1u * d3v - d1v * d3u) * speed2 - 3.0 * cross * (d1u * d2u + d1v * d2v)) / speed**5
        return (self.hdg + np.arctan2(d1v, d1u), scale * speed,
                scale * scale * (d1u * d2u + d1v * d2v) / speed, kappa, scale * dkappa_dp)


def _spiral_position(hdg, k0, rate, u):
    # The clothoid's position has no elementary closed form (Fresnel integrals):
    # 16-point Gauss-Legendre on the exact quadratic heading over panels at most 2 m
    # long and turning at most 0.05 rad, summed up to each u, is exact to rounding.
    u = np.asarray(u, dtype=np.float64)
    flat = u.ravel()
    reach = float(np.max(np.abs(flat))) if flat.size else 0.0
    kmax = abs(k0) + abs(rate) * reach
    panels = max(1, int(math.ceil(reach / 2.0)), int(math.ceil(reach * kmax / 0.05)))
    cuts = np.unique(np.concatenate((np.linspace(-reach, reach, 2 * panels + 1), flat, [0.0])))
    half = 0.5 * np.diff(cuts)
    t = (cuts[:-1] + half)[:, None] + half[:, None] * _FINE_NODES[None, :]
    theta = hdg + t * (k0 + 0.5 * rate * t)
    w = half[:, None] * _FINE_WEIGHTS[None, :]
    x = np.concatenate(([0.0], np.cumsum(np.sum(w * np.cos(theta), axis=1))))
    y = np.concatenate(([0.0], np.cumsum(np.sum(w * np.sin(theta), axis=1))))
    zero = np.searchsorted(cuts, 0.0)
    at = np.searchsorted(cuts, flat)
    return (x[at] - x[zero]).reshape(u.shape), (y[at] - y[zero]).reshape(u.shape)


def _poly3_u_of_arc_length(b, c, d, arc):
    # Invert s(u) = int_0^u sqrt(1 + v'(t)^2) dt by Newton's method (s(u) by
    # 16-point Gauss-Legendre; the integrand is smooth).
    arc = np.asarray(arc, dtype=np.float64)
    lu = arc / math.sqrt(1.0 + b * b)
    for _ in range(50):
        t = 0.5 * lu[..., None] * (1.0 + _FINE_NODES)
        slope = b + t * (2.0 * c + 3.0 * d * t)
        s_of_u = 0.5 * lu * np.sum(_FINE_WEIGHTS * np.sqrt(1.0 + slope * slope), axis=-1)
        dv = b + lu * (2.0 * c + 3.0 * d * lu)
        step = (s_of_u - arc) / np.sqrt(1.0 + dv * dv)
        lu = lu - step
        if np.all(np.abs(step) < 1e-12 * (1.0 + np.abs(arc))):
            break
    return lu


@dataclass(frozen=True)
class Lane:
    lane_id: int
    widths: tuple  # Cubic records, s0 in road s
    predecessor: int | None
    successor: int | None
    has_border: bool
    lane_type: str = "driving"


@dataclass(frozen=True)
class LaneSection:
    s0: float
    lanes: dict  # lane id -> Lane


@dataclass(frozen=True)
class Link:
    element_type: str  # "road" or "junction"
    element_id: str
    contact_point: str | None  # "start", "end" or None


@dataclass(frozen=True)
class RoadRecord:
    road_id: str
    length: float
    junction: str
    geometries: tuple
    lane_offsets: tuple
    sections: tuple
    predecessor: Link | None
    successor: Link | None
    left_hand_traffic: bool

    def section_at(self, s: float) -> int:
        """Index of the lane section holding road s [m]."""
        return max([i for i, section in enumerate(self.sections) if section.s0 <= s], default=0)


@dataclass(frozen=True)
class OpenDriveMap:
    roads: dict  # road id -> RoadRecord
    junctions: dict  # junction id -> list of (incoming road, connecting road, contact, lane links)


# ---------------------------------------------------------------------------
# Parsing.
# ---------------------------------------------------------------------------

def _number(element, key: str, where: str, default: float | None = None) -> float:
    text = element.get(key)
    if text is None:
        if default is not None:
            return default
        raise ValueError(f"{where}: attribute {key!r} is missing")
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{where}: attribute {key}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{where}: attribute {key}={text!r} is not finite")
    return value


def _lane_number(text: str | None, where: str) -> int | None:
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{where}: lane id {text!r} is not an integer") from None


def parse_opendrive(path) -> OpenDriveMap:
    """Parse an OpenDRIVE file into plain records (hardened XML parser)."""
    import defusedxml.ElementTree as safe_xml
    from defusedxml import DefusedXmlException
    from xml.etree.ElementTree import ParseError

    path = Path(path)
    try:
        root = safe_xml.parse(str(path)).getroot()
    except DefusedXmlException as err:
        raise ValueError(f"{path}: refused an unsafe XML construct (entity declarations, "
                         f"external entities and DTDs are not read): {err}") from None
    except ParseError as err:
        raise ValueError(f"{path}: malformed XML: {err}") from None
    except OSError as err:
        raise ValueError(f"{path}: cannot read the file: {err}") from None
    if root.tag != "OpenDRIVE":
        raise ValueError(f"{path}: the root element is <{root.tag}>, not <OpenDRIVE>")
    roads = {}
    for element in root.findall("road"):
        record = _parse_road(element)
        if record.road_id in roads:
            raise ValueError(f"<road> id {record.road_id!r} appears twice")
        roads[record.road_id] = record
    if not roads:
        raise ValueError(f"{path}: no <road> elements")
    junctions = {}
    for element in root.findall("junction"):
        junction_id = element.get("id")
        connections = []
        for connection in element.findall("connection"):
            where = f"<connection> {connection.get('id')!r} of junction {junction_id!r}"
            links = {}
            for lane_link in connection.findall("laneLink"):
                links[_lane_number(lane_link.get("from"), where)] = _lane_number(lane_link.get("to"), where)
            connections.append((connection.get("incomingRoad"), connection.get("connectingRoad"),
                                connection.get("contactPoint"), links))
        junctions[junction_id] = connections
    return OpenDriveMap(roads, junctions)


def _parse_link(link, kind: str, where: str) -> Link | None:
    element = None if link is None else link.find(kind)
    if element is None:
        return None
    element_type = element.get("elementType", "road")
    element_id = element.get("elementId")
    if element_id is None or element_type not in ("road", "junction"):
        raise ValueError(f"<{kind}> of {where}: needs elementType road or junction and an "
                         f"elementId, got {element.attrib}")
    contact = element.get("contactPoint")
    if contact not in (None, "start", "end"):
        raise ValueError(f"<{kind}> of {where}: contactPoint {contact!r} is not start or end")
    return Link(element_type, element_id, contact)


def _parse_road(element) -> RoadRecord:
    road_id = element.get("id")
    if road_id is None:
        raise ValueError("<road> without an id attribute")
    where = f"road {road_id!r}"
    length = _number(element, "length", f"<road> {road_id!r}")
    if length <= 0:
        raise ValueError(f"<road> {road_id!r}: length {length!r} must be positive")
    plan_view = element.find("planView")
    if plan_view is None or not plan_view.findall("geometry"):
        raise ValueError(f"<road> {road_id!r}: no <planView> with <geometry> records")
    geometries = [_parse_geometry(g, road_id) for g in plan_view.findall("geometry")]
    geometries.sort(key=lambda g: g.s0)
    end = geometries[-1].s0 + geometries[-1].length
    if abs(geometries[0].s0) > JOIN_POSITION_TOLERANCE or end < length - JOIN_POSITION_TOLERANCE:
        raise ValueError(f"<planView> of road {road_id!r}: the geometries cover s={geometries[0].s0!r} "
                         f"to {end!r}, not the road's length 0 to {length!r}")
    lanes = element.find("lanes")
    if lanes is None:
        raise ValueError(f"<road> {road_id!r}: no <lanes>")
    offsets = tuple(sorted((Cubic(*(_number(o, k, f"<laneOffset> of {where}", 0.0 if k != "s" else None)
                                     for k in ("s", "a", "b", "c", "d")))
                            for o in lanes.findall("laneOffset")), key=lambda c: c.s0))
    sections = []
    for section in lanes.findall("laneSection"):
        s0 = _number(section, "s", f"<laneSection> of {where}")
        section_where = f"<laneSection> of {where} at s={s0!r}"
        by_id = {}
        for side in ("left", "center", "right"):
            group = section.find(side)
            for lane in ([] if group is None else group.findall("lane")):
                lane_id = _lane_number(lane.get("id"), section_where)
                if lane_id is None:
                    raise ValueError(f"<lane> without an id in {section_where}")
                lane_where = f"<lane> {lane_id} of {section_where}"
                widths = tuple(sorted(
                    (Cubic(s0 + _number(w, "sOffset", f"<width> of {lane_where}"),
                           *(_number(w, k, f"<width> of {lane_where}", 0.0) for k in "abcd"))
                     for w in lane.findall("width")), key=lambda c: c.s0))
                link = lane.find("link")
                pred = None if link is None or link.find("predecessor") is None else \
                    _lane_number(link.find("predecessor").get("id"), lane_where)
                succ = None if link is None or link.find("successor") is None else \
                    _lane_number(link.find("successor").get("id"), lane_where)
                by_id[lane_id] = Lane(lane_id, widths, pred, succ, lane.find("border") is not None,
                                      lane.get("type", "none"))
        sections.append(LaneSection(s0, by_id))
    if not sections:
        raise ValueError(f"<lanes> of road {road_id!r}: no <laneSection>")
    sections.sort(key=lambda section: section.s0)
    link = element.find("link")
    return RoadRecord(road_id, length, element.get("junction", "-1"), tuple(geometries), offsets,
                      tuple(sections), _parse_link(link, "predecessor", where),
                      _parse_link(link, "successor", where), element.get("rule", "RHT") == "LHT")


def _parse_geometry(element, road_id: str) -> Geometry:
    where = f"<geometry> of road {road_id!r}"
    s0 = _number(element, "s", where)
    where = f"<geometry> of road {road_id!r} at s={s0!r}"
    x, y, hdg, length = (_number(element, key, where) for key in ("x", "y", "hdg", "length"))
    if length <= 0:
        raise ValueError(f"{where}: length {length!r} must be positive")
    if len(element) != 1:
        raise ValueError(f"{where}: needs exactly one geometry type element, got "
                         f"{[child.tag for child in element]}")
    shape = element[0]
    kind = shape.tag
    where = f"<{kind}> of road {road_id!r} at s={s0!r}"
    if kind == "line":
        coefficients = ()
    elif kind == "arc":
        coefficients = (_number(shape, "curvature", where),)
    elif kind == "spiral":
        coefficients = (_number(shape, "curvStart", where), _number(shape, "curvEnd", where))
    elif kind == "poly3":
        coefficients = tuple(_number(shape, key, where) for key in "abcd")
    elif kind == "paramPoly3":
        p_range = shape.get("pRange", "normalized")
        if p_range not in ("arcLength", "normalized"):
            raise ValueError(f"{where}: pRange {p_range!r} is not arcLength or normalized")
        coefficients = tuple(_number(shape, key + axis, where) for axis in "UV" for key in "abcd") + (
            1.0 if p_range == "arcLength" else 1.0 / length,)
        if coefficients[1] == 0.0 and coefficients[5] == 0.0:
            raise ValueError(f"{where}: the curve has no tangent at its start (bU = bV = 0)")
    else:
        raise ValueError(f"{where}: unknown geometry type <{kind}> (known: line, arc, spiral, "
                         f"poly3, paramPoly3)")
    return Geometry(road_id, s0, x, y, hdg, length, kind, coefficients)


# ---------------------------------------------------------------------------
# One lane of one road.
# ---------------------------------------------------------------------------

@dataclass
class LanePiece:
    """A lane centre over an interval of road s: curvature knots over its own arc
    length, boundary knots, and its exact end poses."""

    knot_s: np.ndarray
    knot_curvature: np.ndarray
    boundary_s: np.ndarray
    boundary_left: np.ndarray
    boundary_right: np.ndarray
    start_pose: tuple  # x, y, heading
    end_pose: tuple
    error_bound: float  # bound on the centreline's position error [m] (module docstring)

    @property
    def length(self) -> float:
        return float(self.knot_s[-1])

    def reversed(self) -> "LanePiece":
        """The same lane driven from its end to its start."""
        length = self.length
        return LanePiece(length - self.knot_s[::-1], -self.knot_curvature[::-1],
                         length - self.boundary_s[::-1], self.boundary_right[::-1],
                         self.boundary_left[::-1],
                         (self.end_pose[0], self.end_pose[1], self.end_pose[2] + math.pi),
                         (self.start_pose[0], self.start_pose[1], self.start_pose[2] + math.pi),
                         self.error_bound)


class _LaneOffsetFunction:
    """t(s) of a lane centre and the lane width w(s) over one smooth interval."""

    def __init__(self, road: RoadRecord, section: LaneSection, lane_id: int, s_mid: float):
        where = f"lane {lane_id} of road {road.road_id!r} at s={section.s0!r}"
        self.sign = 1.0 if lane_id > 0 else -1.0
        self.offset = _record_at(road.lane_offsets, s_mid)
        self.inner = []
        step = 1 if lane_id > 0 else -1
        for other in range(step, lane_id + step, step):
            lane = section.lanes.get(other)
            if lane is None:
                raise ValueError(f"<laneSection> of road {road.road_id!r} at s={section.s0!r}: "
                                 f"no lane {other} (needed to place lane {lane_id})")
            if not lane.widths:
                kind = "has <border> records, which are not read" if lane.has_border else "has no <width>"
                raise ValueError(f"<lane> {other} of road {road.road_id!r} at s={section.s0!r}: {kind}")
            self.inner.append(_record_at(lane.widths, s_mid) or lane.widths[0])
        self.own = self.inner.pop()
        self.where = where

    def evaluate(self, s):
        """(t, t', t'', w) at road s (arrays)."""
        t, dt, ddt = (np.zeros_like(np.asarray(s, dtype=np.float64)) for _ in range(3))
        if self.offset is not None:
            t, dt, ddt = self.offset.eval(s)
        for record in self.inner:
            value, d1, d2 = record.eval(s)
            t, dt, ddt = t + self.sign * value, dt + self.sign * d1, ddt + self.sign * d2
        w, dw, ddw = self.own.eval(s)
        return t + 0.5 * self.sign * w, dt + 0.5 * self.sign * dw, ddt + 0.5 * self.sign * ddw, w


def _record_at(records, s):
    """The record in force at s (the last starting at or before it), or None."""
    active = [record for record in records if record.s0 <= s]
    return active[-1] if active else None


def _lane_positions(geometry: Geometry, offset: _LaneOffsetFunction, s):
    """(x, y, heading) arrays of the lane centre at road s [m] (an array)."""
    s = np.asarray(s, dtype=np.float64)
    x, y = geometry.position(s)
    theta = geometry.evaluate(s)[0]
    t = offset.evaluate(s)[0]
    return x - t * np.sin(theta), y + t * np.cos(theta), _lane_centre(geometry, offset, s)[0]


def _lane_pose(geometry: Geometry, offset: _LaneOffsetFunction, s: float) -> tuple:
    """(x, y, heading) of the lane centre at road s [m]."""
    return tuple(float(value[0]) for value in _lane_positions(geometry, offset, np.array([s])))


def _lane_centre(geometry: Geometry, offset: _LaneOffsetFunction, s):
    """Lane centre at road s (arrays): heading phi, speed |dc/ds|, dphi/ds, width w,
    boundary half width across the lane centre."""
    theta, rho, drho, kappa, dkappa = geometry.evaluate(s)
    t, dt, ddt, w = offset.evaluate(s)
    along = rho * (1.0 - kappa * t)
    if np.any(along <= 0.0):
        bad = np.ravel(s)[np.argmax(np.ravel(along) <= 0.0)]
        raise ValueError(f"{offset.where}: the lane centre lies beyond the centre of curvature of "
                         f"the reference line near s={float(bad)!r} (offset {float(np.max(np.abs(t)))!r} m)")
    dalong = drho * (1.0 - kappa * t) - rho * (dkappa * t + kappa * dt)
    speed2 = along * along + dt * dt
    phi = theta + np.arctan2(dt, along)
    dphi = kappa * rho + (along * ddt - dt * dalong) / speed2
    cos_tilt = along / np.sqrt(speed2)
    return phi, np.sqrt(speed2), dphi, w, 0.5 * w * cos_tilt


def _segment_fit(geometry, offset, s0, s1):
    """Fit one segment [s0, s1] of road s: (arc length h, a, b of kappa = a + b u,
    max curvature error E, max |kappa|, half widths at both ends, max half-width
    interpolation error)."""
    half = 0.5 * (s1 - s0)
    nodes = s0 + half * (1.0 + _GAUSS_NODES)
    _, speed, dphi, _, half_width = _lane_centre(geometry, offset, nodes)
    # Arc length from s0 to each node: Gauss-Legendre on [s0, node], all nodes at once.
    inner_half = 0.5 * (nodes - s0)
    inner = s0 + inner_half[:, None] * (1.0 + _GAUSS_NODES[None, :])
    inner_speed = _lane_centre(geometry, offset, inner)[1]
    arc_nodes = inner_half * np.sum(_GAUSS_WEIGHTS[None, :] * inner_speed, axis=1)
    h = half * float(np.sum(_GAUSS_WEIGHTS * speed))
    ends = _lane_centre(geometry, offset, np.array([s0, s1]))
    turn_estimate = half * float(np.sum(_GAUSS_WEIGHTS * dphi))
    turn = turn_estimate + float(_wrap(ends[0][1] - ends[0][0] - turn_estimate))
    moment = half * float(np.sum(_GAUSS_WEIGHTS * dphi * arc_nodes))
    _, (a, k_end) = knots_from_segments([h], [turn], [moment])
    b = (k_end - a) / h
    kappa_nodes = dphi / speed
    error = float(np.max(np.abs(kappa_nodes - (a + b * arc_nodes))))
    half_interp = ends[4][0] + (ends[4][1] - ends[4][0]) * arc_nodes / h
    width_error = float(np.max(np.abs(half_width - half_interp)))
    return h, a, b, error, float(np.max(np.abs(kappa_nodes))), ends[4], width_error


def _smooth_pieces(road: RoadRecord, lane_ids: list[int]):
    """(s_a, s_b, geometry, lane offset function, section index) of each interval of
    road s on which the lane centre is smooth: between geometry, laneOffset,
    lane-section and width records."""
    breaks = {0.0, road.length}
    breaks.update(g.s0 for g in road.geometries)
    breaks.update(o.s0 for o in road.lane_offsets)
    for section, lane_id in zip(road.sections, lane_ids):
        breaks.add(section.s0)
        step = 1 if lane_id > 0 else -1
        for other in range(step, lane_id + step, step):
            lane = section.lanes.get(other)
            if lane is not None:
                breaks.update(w.s0 for w in lane.widths)
    edges = np.array(sorted(b for b in breaks if 0.0 <= b <= road.length))
    edges = edges[np.concatenate(([True], np.diff(edges) > 1e-9))]
    for s_a, s_b in zip(edges[:-1], edges[1:]):
        s_mid = 0.5 * (s_a + s_b)
        geometry = max((g for g in road.geometries if g.s0 <= s_mid), key=lambda g: g.s0)
        section_index = road.section_at(s_mid)
        offset = _LaneOffsetFunction(road, road.sections[section_index], lane_ids[section_index], s_mid)
        yield float(s_a), float(s_b), geometry, offset, section_index


def lane_piece(road: RoadRecord, lane_ids: list[int]) -> LanePiece:
    """The centre of a lane along the whole of ``road`` (driven along s), its id in
    each lane section given by ``lane_ids``."""
    knot_s, knot_k, b_s, b_left = [], [], [], []
    arc = 0.0
    bound = 0.0
    inside_bound = 0.0
    previous_end = None
    for s_a, s_b, geometry, offset, section_index in _smooth_pieces(road, lane_ids):
        start = _lane_pose(geometry, offset, s_a)
        if previous_end is not None:
            _check_join(previous_end, start, f"road {road.road_id!r} at s={s_a!r} ({geometry.where()}): "
                                             f"the centre of lane {lane_ids[section_index]}")
        else:
            start_pose = start
        reference_turn = abs(float(np.diff(geometry.evaluate(np.array([s_a, s_b]))[0])[0]))
        n = max(1, int(math.ceil((s_b - s_a) / MAX_START_SEGMENT)),
                int(math.ceil(reference_turn / MAX_START_TURN)))
        for _ in range(MAX_REFINEMENTS + 1):
            cuts = np.linspace(s_a, s_b, n + 1)
            fits = [_segment_fit(geometry, offset, c0, c1) for c0, c1 in zip(cuts[:-1], cuts[1:])]
            piece_bound = sum(h**3 * e * (k / 4.0 + e / 8.0) for h, _, _, e, k, _, _ in fits)
            inside = max(0.5 * h * h * e for h, _, _, e, _, _, _ in fits)
            width_error = max(f[6] for f in fits)
            if piece_bound + inside <= POSITION_TOLERANCE and width_error <= WIDTH_TOLERANCE:
                break
            n *= 2
        else:
            raise ValueError(f"{geometry.where()}: the lane centre of lane {lane_ids[section_index]} "
                             f"could not be fitted within {POSITION_TOLERANCE} m "
                             f"(bound {piece_bound!r} m, width error {width_error!r} m)")
        bound += piece_bound
        inside_bound = max(inside_bound, inside)
        for h, a, b, _, _, half_widths, _ in fits:
            knot_s += [arc, arc + h]
            knot_k += [a, a + b * h]
            b_s += [arc, arc + h]
            b_left += [half_widths[0], half_widths[1]]
            arc += h
        previous_end = _lane_pose(geometry, offset, s_b)
    knot_s, knot_k = _drop_redundant_knots(np.array(knot_s), np.array(knot_k))
    b_s, b_left = _drop_redundant_knots(np.array(b_s), np.array(b_left))
    return LanePiece(knot_s, knot_k, b_s, b_left, b_left.copy(), start_pose, previous_end,
                     bound + inside_bound)


def _drop_redundant_knots(knot_s, values, tolerance=1e-12):
    """Knots without those that change nothing: a repeat with no step, and a knot on
    the straight line through its two neighbours."""
    keep = np.ones(len(knot_s), dtype=bool)
    keep[1:] = ~((knot_s[1:] == knot_s[:-1]) & (np.abs(values[1:] - values[:-1]) <= tolerance))
    knot_s, values = knot_s[keep], values[keep]
    keep = np.ones(len(knot_s), dtype=bool)
    span = knot_s[2:] - knot_s[:-2]
    inside = (knot_s[1:-1] > knot_s[:-2]) & (knot_s[2:] > knot_s[1:-1])
    line = values[:-2] + (values[2:] - values[:-2]) * (knot_s[1:-1] - knot_s[:-2]) / np.where(span > 0, span, 1.0)
    keep[1:-1] = ~(inside & (np.abs(values[1:-1] - line) <= tolerance))
    return knot_s[keep], values[keep]


def _check_join(end_pose, start_pose, what: str) -> None:
    gap = math.hypot(start_pose[0] - end_pose[0], start_pose[1] - end_pose[1])
    kink = abs(float(_wrap(start_pose[2] - end_pose[2])))
    if gap > JOIN_POSITION_TOLERANCE or kink > JOIN_HEADING_TOLERANCE:
        raise ValueError(f"{what} does not join the one before: gap {gap:.3g} m, heading kink "
                         f"{kink:.3g} rad (tolerances {JOIN_POSITION_TOLERANCE} m, "
                         f"{JOIN_HEADING_TOLERANCE} rad)")


# ---------------------------------------------------------------------------
# Chaining roads.
# ---------------------------------------------------------------------------

def lane_ids_along(road: RoadRecord, lane_id: int, forward: bool) -> list[int]:
    """The lane's id in each lane section of ``road``, entering with ``lane_id``
    (at s = 0 when ``forward``, else at the end), following the lane links."""
    order = range(len(road.sections)) if forward else range(len(road.sections) - 1, -1, -1)
    ids = [0] * len(road.sections)
    current = lane_id
    first = True
    for i in order:
        section = road.sections[i]
        if not first:
            previous = road.sections[i - 1 if forward else i + 1].lanes[current]
            linked = previous.successor if forward else previous.predecessor
            current = linked if linked is not None else current
        if current == 0 or current not in section.lanes:
            raise ValueError(f"<laneSection> of road {road.road_id!r} at s={section.s0!r}: no lane "
                             f"{current} (lane {lane_id} entering the road)")
        ids[i] = current
        first = False
    return ids


def _next_road(odr: OpenDriveMap, road: RoadRecord, forward: bool, lane_id: int,
               route_next: str | None):
    """(next road, its entry lane id, forward on it) leaving ``road`` at its end when
    ``forward`` else at its start in lane ``lane_id``; None at a dead end."""
    link = road.successor if forward else road.predecessor
    end_name = "end" if forward else "start"
    exit_section = road.sections[-1 if forward else 0]
    lane = exit_section.lanes[lane_id]
    lane_link = lane.successor if forward else lane.predecessor
    if route_next is None:
        if link is None:
            return None
        if link.element_type == "junction":
            raise ValueError(f"road {road.road_id!r} ends ({end_name}) at junction "
                             f"{link.element_id!r}: give a route of road ids through it")
        target = link.element_id
    else:
        target = route_next
    if target not in odr.roads:
        raise ValueError(f"road {target!r} (after road {road.road_id!r}) is not in the map")
    nxt = odr.roads[target]
    contact = None
    if link is not None and link.element_type == "road" and link.element_id == target:
        contact = link.contact_point
    back_links = [("start", nxt.predecessor), ("end", nxt.successor)]
    if contact is None:  # the next road's own links say which of its ends touches this road
        ends = [end for end, back in back_links if back is not None and back.element_type == "road"
                and back.element_id == road.road_id]
        if len(ends) == 1:
            contact = ends[0]
    if contact is None and link is not None and link.element_type == "junction":
        ends = [c for incoming, connecting, c, _ in odr.junctions.get(link.element_id, [])
                if incoming == road.road_id and connecting == target]
        contact = ends[0] if ends else None
    if contact is None:
        raise ValueError(f"road {road.road_id!r} ({end_name}) and road {target!r} are not linked "
                         f"(no successor/predecessor or junction connection between them)")
    next_forward = contact == "start"
    entry_section = nxt.sections[0 if next_forward else -1]
    entry_id = None
    if link is not None and link.element_type == "road" and link.element_id == target:
        entry_id = lane_link
    back = nxt.predecessor if next_forward else nxt.successor
    if entry_id is None and back is not None and back.element_type == "road" \
            and back.element_id == road.road_id:  # lanes of the next road linking back to this lane
        matches = [other.lane_id for other in entry_section.lanes.values()
                   if (other.predecessor if next_forward else other.successor) == lane_id]
        entry_id = matches[0] if len(matches) == 1 else None
    if entry_id is None and link is not None and link.element_type == "junction":
        for incoming, connecting, _, lane_links in odr.junctions.get(link.element_id, []):
            if incoming == road.road_id and connecting == target and lane_id in lane_links:
                entry_id = lane_links[lane_id]
    if entry_id is None:  # no lane links: same lane, counted from the other side if reversed
        entry_id = lane_id if next_forward == forward else -lane_id
    return nxt, entry_id, next_forward


def read_opendrive(path, road_id: str | None = None, lane_id: int = -1, *,
                   route=None, follow_links: bool = True, name: str | None = None,
                   sample_spacing: float = DEFAULT_SAMPLE_SPACING) -> Road:
    """The centre of one lane of an OpenDRIVE map as a :class:`Road`.

    Arguments:
        path: the ``.xodr`` file.
        road_id: the road to start on (the ``id`` attribute; ints are converted); the
            first road of the file when None.
        lane_id: the lane on that road, as numbered in the lane section where the
            drive starts (negative to the right of the reference line, positive to the
            left; 0, the centre lane, has no width and is refused). In right-hand
            traffic (the road's ``rule``, RHT by default) right lanes are driven along
            s from the first lane section, left lanes against s from the end of the
            last; LHT the other way round. Lane links carry the lane into the next
            section and road (without them it keeps its id, negated where the next
            road runs the other way).
        route: road ids to drive in order (the first must be ``road_id`` when both are
            given); needed to pass through a junction, whose connecting roads are
            listed like any other road. Without it the reader follows the links from
            road to road until a dead end, a junction (refused, naming it, unless
            ``follow_links`` is False) or the start road again (a circuit: the
            result has ``closed=True``).
        follow_links: False: only the start road (or only the route).
        name: the road's name (default ``"<file stem>:<road id>:<lane id>"``).
        sample_spacing: of the Road's sampled geometry [m].

    Elevation, superelevation and lane heights are ignored (planar model). The Road's
    boundaries are the chosen lane's edges (``boundary_left``/``boundary_right``) and
    its ``lane_width`` the narrowest width of the lane.
    """
    odr = parse_opendrive(path)
    if route is not None:
        route = [str(r) for r in route]
        if not route:
            raise ValueError("route must name at least one road")
        if road_id is not None and str(road_id) != route[0]:
            raise ValueError(f"road_id {road_id!r} is not the first road of the route {route}")
        road_id = route[0]
    if road_id is None:
        road_id = next(iter(odr.roads))
    road_id = str(road_id)
    if road_id not in odr.roads:
        raise ValueError(f"{path}: no road with id {road_id!r} (roads: {sorted(odr.roads)[:20]})")
    if not isinstance(lane_id, (int, np.integer)) or lane_id == 0:
        raise ValueError(f"lane_id must be a nonzero int (0 is the centre lane), got {lane_id!r}")
    road = odr.roads[road_id]
    lane_id = int(lane_id)
    if lane_id not in road.sections[0].lanes and lane_id not in road.sections[-1].lanes:
        raise ValueError(f"road {road_id!r} has no lane {lane_id} (lanes: "
                         f"{sorted(road.sections[0].lanes)})")
    forward = (lane_id < 0) != road.left_hand_traffic
    steps = [(road, lane_id, forward)]
    closed = False
    visited = {(road.road_id, forward)}
    while follow_links or (route is not None and len(steps) < len(route)):
        road, entry_id, forward = steps[-1]
        ids = lane_ids_along(road, entry_id, forward)
        exit_id = ids[-1] if forward else ids[0]
        if route is not None:
            if len(steps) == len(route):
                break
            step = _next_road(odr, road, forward, exit_id, route[len(steps)])
        else:
            step = _next_road(odr, road, forward, exit_id, None)
        if step is None:
            break
        if route is None and (step[0].road_id, step[2]) in visited:
            if (step[0].road_id, step[2]) != (steps[0][0].road_id, steps[0][2]) or step[1] != steps[0][1]:
                raise ValueError(f"the links from road {road_id!r} come back to road "
                                 f"{step[0].road_id!r} without closing a loop at the start")
            closed = True
            break
        visited.add((step[0].road_id, step[2]))
        steps.append(step)
    pieces = []
    for road, entry_id, forward in steps:
        ids = lane_ids_along(road, entry_id, forward)
        piece = lane_piece(road, ids)
        narrow = np.flatnonzero(piece.boundary_left <= 0.0)
        if len(narrow):
            raise ValueError(f"lane {entry_id} of road {road.road_id!r} has no width at "
                             f"{float(piece.boundary_s[narrow[0]]):.3f} m along its centre from the "
                             f"road's start (a lane that opens or closes): pick a lane that is "
                             f"open all along")
        pieces.append(piece if forward else piece.reversed())
    for (before, after), (road, entry_id, _) in zip(zip(pieces[:-1], pieces[1:]), steps[1:]):
        _check_join(before.end_pose, after.start_pose, f"lane {entry_id} of road {road.road_id!r}")
    if closed:
        _check_join(pieces[-1].end_pose, pieces[0].start_pose,
                    f"the circuit's start (lane {steps[0][1]} of road {steps[0][0].road_id!r})")
    knot_s, knot_k, b_s, b_l, b_r = [], [], [], [], []
    arc = 0.0
    for piece in pieces:
        knot_s.append(arc + piece.knot_s)
        knot_k.append(piece.knot_curvature)
        b_s.append(arc + piece.boundary_s)
        b_l.append(piece.boundary_left)
        b_r.append(piece.boundary_right)
        arc += piece.length
    b_l, b_r = np.concatenate(b_l), np.concatenate(b_r)
    x, y, heading = pieces[0].start_pose
    return Road(np.concatenate(knot_s), np.concatenate(knot_k), lane_width=2.0 * float(min(b_l.min(), b_r.min())),
                start_x=float(x), start_y=float(y), start_heading=float(_wrap(heading)),
                name=name or f"{Path(path).stem}:{steps[0][0].road_id}:{steps[0][1]}",
                sample_spacing=sample_spacing, boundary_s=np.concatenate(b_s), boundary_left=b_l,
                boundary_right=b_r, closed=closed)


def map_lane_borders(odr: OpenDriveMap, spacing: float = 0.5) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Every lane border of every road, sampled about every ``spacing`` metres of
    reference line: (x [m], y [m], type of the lane outside it) per border and lane
    section, the centre lane (reference line plus laneOffset) with type ``"centre"``. For drawing a map;
    lanes with ``border`` records instead of widths are left out."""
    lines = []
    for road in odr.roads.values():
        ends = [section.s0 for section in road.sections[1:]] + [road.length]
        for section, end in zip(road.sections, ends):
            if end <= section.s0:
                continue
            s = np.linspace(section.s0, end, max(2, int(math.ceil((end - section.s0) / spacing)) + 1))
            x, y, theta = np.empty_like(s), np.empty_like(s), np.empty_like(s)
            starts = np.array([g.s0 for g in road.geometries])
            which = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(starts) - 1)
            for index in np.unique(which):
                mask = which == index
                geometry = road.geometries[index]
                x[mask], y[mask] = geometry.position(s[mask])
                theta[mask] = geometry.evaluate(s[mask])[0]
            offset = np.zeros_like(s)
            for i, record in enumerate(road.lane_offsets):
                mask = s >= record.s0 if i else np.ones_like(s, dtype=bool)
                offset = np.where(mask, record.eval(s)[0], offset)
            lines.append((x - offset * np.sin(theta), y + offset * np.cos(theta), "centre"))
            for step in (1, -1):
                t = offset.copy()
                lane_id = step
                while lane_id in section.lanes and section.lanes[lane_id].widths:
                    lane = section.lanes[lane_id]
                    width = np.zeros_like(s)
                    for i, record in enumerate(lane.widths):
                        mask = s >= record.s0 if i else np.ones_like(s, dtype=bool)
                        width = np.where(mask, record.eval(s)[0], width)
                    t = t + step * width
                    lines.append((x - t * np.sin(theta), y + t * np.cos(theta), lane.lane_type))
                    lane_id += step
    return lines


def lane_centre_points(odr: OpenDriveMap, road_id, lane_id: int, spacing: float = 0.1):
    """(x [m], y [m]) of the centre of lane ``lane_id`` (its id in the first lane
    section, followed by the lane links) of one road, every ``spacing`` metres or
    less of road s, placed directly from the closed-form plan view and offsets
    (not through a curvature profile): the reference a Road is measured against."""
    road = odr.roads[str(road_id)]
    ids = lane_ids_along(road, int(lane_id), True)
    xs, ys = [], []
    for s_a, s_b, geometry, offset, _ in _smooth_pieces(road, ids):
        s = np.linspace(s_a, s_b, int(math.ceil((s_b - s_a) / spacing)) + 1)
        x, y, _ = _lane_positions(geometry, offset, s)
        xs.append(x if not xs else x[1:])
        ys.append(y if not ys else y[1:])
    return np.concatenate(xs), np.concatenate(ys)


register_road_format(RoadFormat("opendrive", (".xodr",), read_opendrive, "an OpenDRIVE map"))
