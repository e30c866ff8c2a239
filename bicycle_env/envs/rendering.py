"""Top-down pygame renderer for :class:`bicycle_env.envs.single_env.BicyclePlanarEnv`.

The camera is centred on the vehicle's CG at a fixed scale of
:data:`PIXELS_PER_METRE`, north-up: world +X points right on screen and world +Y
(left of a vehicle heading along +X) points up, so the world's y axis is flipped
into screen rows. Drawn, back to front: grass, the part of the road inside the
view (asphalt between the road's edges, ``Road.left_width_at``/``right_width_at``:
``lane_width`` wide on generated roads; solid edge lines, dashed centreline), or
with no road a 10 m grid; the trace of past CG positions; the vehicle as a
rectangle with its two axle wheels (the front one turned by the steer angle);
and a speed / steer text overlay when ``pygame.font`` is available.

pygame is imported lazily, when a :class:`TopDownRenderer` is made, so
``import bicycle_env`` never imports it. ``"rgb_array"`` never opens a display:
it draws on one off-screen surface that is reused for every frame.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
import sys
import warnings

import numpy as np

#: Fixed drawing scale [px/m].
PIXELS_PER_METRE = 8.0
#: Body overhang ahead of the front axle and behind the rear axle [m]; the body is
#: ``a + b + 2 * CAR_OVERHANG`` long.
CAR_OVERHANG = 0.9
#: Body width [m].
CAR_WIDTH = 1.9
#: Drawn wheel length (diameter) and width [m].
WHEEL_LENGTH = 0.7
WHEEL_WIDTH = 0.3
#: Spacing of the background grid drawn when there is no road [m].
GRID_SPACING = 10.0
#: Centreline dash length and gap [m].
DASH_LENGTH = 3.0
DASH_GAP = 3.0
#: At most this many of the latest trace points are considered.
MAX_TRACE_POINTS = 2000

GRASS_COLOUR = (92, 150, 70)
GRID_COLOUR = (120, 176, 96)
ROAD_COLOUR = (105, 105, 108)
LINE_COLOUR = (235, 235, 235)
TRACE_COLOUR = (255, 196, 0)
CAR_COLOUR = (200, 30, 45)
CAR_OUTLINE_COLOUR = (70, 10, 15)
WINDSCREEN_COLOUR = (40, 60, 90)
WHEEL_COLOUR = (20, 20, 20)
TEXT_COLOUR = (255, 255, 255)
TEXT_BACKGROUND = (0, 0, 0, 140)

RENDER_MODES = ("human", "rgb_array")
NO_DISPLAY_WARNING = ("render_mode='human': no display is available (neither DISPLAY nor WAYLAND_DISPLAY "
                      "is set), so frames are drawn off-screen and not shown; use render_mode='rgb_array' "
                      "to get them as arrays")
_warned_no_display = False


def no_display_available() -> bool:
    """True on Linux and the BSDs when no X11 or Wayland display is set and SDL's
    video driver was not chosen (``SDL_VIDEODRIVER``)."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return False
    if os.environ.get("SDL_VIDEODRIVER"):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _import_pygame():
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            'pygame is not installed, run `pip install "bicycle-env[render]"`'
        ) from e
    return pygame


def _runs(indices: np.ndarray, n: int):
    """Split sorted sample ``indices`` into runs of consecutive samples, each widened
    by one sample on both sides (clamped to [0, n-1]) so polylines reach past the
    view's edge. Yields (first, last) inclusive."""
    if indices.size == 0:
        return
    breaks = np.flatnonzero(np.diff(indices) > 1)
    starts = np.concatenate(([indices[0]], indices[breaks + 1]))
    ends = np.concatenate((indices[breaks], [indices[-1]]))
    for first, last in zip(starts.tolist(), ends.tolist()):
        yield max(first - 1, 0), min(last + 1, n - 1)


def _true_groups(mask: np.ndarray):
    """(start, stop) half-open ranges of consecutive True entries of a bool array."""
    padded = np.concatenate(([0], mask.view(np.int8), [0]))
    edges = np.flatnonzero(np.diff(padded))
    return zip(edges[0::2].tolist(), edges[1::2].tolist())


class TopDownRenderer:
    """Draws the env top-down, camera on the vehicle, at :data:`PIXELS_PER_METRE`.

    Args:
        render_mode: ``"rgb_array"`` (``render`` returns an HxWx3 uint8 array) or
            ``"human"`` (``render`` shows a window, paced at ``fps``, and returns None).
        fps: frames per second of the ``"human"`` window.
        width, height: image size [px].
        roads_kept: how many roads' drawing arrays (lane edges, dashes) are kept for
            reuse; one renderer shared by many vehicles on roads of their own draws them
            in turn, and recomputing a road's arrays costs more than drawing it.
    """

    def __init__(self, render_mode: str, fps: int, width: int = 600, height: int = 400, roads_kept: int = 1):
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
        if int(width) < 1 or int(height) < 1:
            raise ValueError(f"width and height must be >= 1 px, got {width!r} x {height!r}")
        self._pygame = pygame = _import_pygame()
        self.render_mode = render_mode
        self.fps = int(fps)
        self.width = int(width)
        self.height = int(height)
        self.scale = PIXELS_PER_METRE
        self._surf = pygame.Surface((self.width, self.height))
        self._screen = None
        self._clock = None
        # Half extents of the view [m], with room for the lane and the car outside it.
        self._half_w = 0.5 * self.width / self.scale
        self._half_h = 0.5 * self.height / self.scale
        # Per-road cache (keyed on the Road object).
        if int(roads_kept) < 1:
            raise ValueError(f"roads_kept must be >= 1, got {roads_kept!r}")
        self._roads_kept = int(roads_kept)
        # id(road) -> (road, arrays), least recently drawn first; holding the road keeps
        # its id from being reused while its entry is here.
        self._road_arrays_cache: OrderedDict[int, tuple] = OrderedDict()
        # Text overlay (None where pygame.font is unusable).
        self._font = None
        self._font_failed = False
        self._text = None
        self._text_surf = None
        self._text_bg = None

    # ------------------------------------------------------------------
    def render(self, road, state, params, steer, trace):
        """Draw one frame. ``road``: a Road or None; ``state``: (vx, vy, yaw_rate, yaw,
        x, y) [SI]; ``params``: VehicleParams (``a``, ``b``); ``steer``: front steer
        angle [rad]; ``trace``: sequence of past (x, y) [m]. Returns an (H, W, 3) uint8
        array in ``"rgb_array"`` mode, None in ``"human"`` mode."""
        pygame = self._pygame
        surf = self._surf
        vx = float(state[0])
        yaw, x0, y0 = float(state[3]), float(state[4]), float(state[5])
        steer = float(steer)

        surf.fill(GRASS_COLOUR)
        if math.isfinite(x0) and math.isfinite(y0) and math.isfinite(yaw):
            if road is None:
                self._draw_grid(x0, y0)
            else:
                self._draw_road(road, x0, y0)
            self._draw_trace(trace, x0, y0)
            self._draw_car(params, yaw, steer if math.isfinite(steer) else 0.0)
        self._draw_text(vx, steer)

        if self.render_mode == "human":
            if self._screen is None:
                self._open_window()
            self._screen.blit(surf, (0, 0))
            pygame.event.pump()
            pygame.display.flip()
            self._clock.tick(self.fps)
            return None
        pixels = pygame.surfarray.pixels3d(surf)  # (W, H, 3) view; locks the surface
        try:
            frame = np.ascontiguousarray(np.transpose(pixels, axes=(1, 0, 2)))
        finally:
            del pixels  # unlock
        return frame

    def _open_window(self) -> None:
        """Open the ``"human"`` window; without a display, draw off-screen and say so
        once per process (SDL alone would print only an XDG_RUNTIME_DIR error)."""
        pygame = self._pygame
        if no_display_available():
            os.environ["SDL_VIDEODRIVER"] = "dummy"
            global _warned_no_display
            if not _warned_no_display:
                _warned_no_display = True
                warnings.warn(NO_DISPLAY_WARNING, UserWarning, stacklevel=4)
        try:
            pygame.display.init()
            pygame.display.set_caption("BicyclePlanar")
            self._screen = pygame.display.set_mode((self.width, self.height))
        except pygame.error as err:
            raise RuntimeError(f"render_mode='human' could not open a window ({err}); "
                               "use render_mode='rgb_array' to get the frames as arrays") from err
        self._clock = pygame.time.Clock()

    def close(self):
        """Close the window, if one was opened. Safe to call more than once."""
        if self._screen is not None:
            try:
                self._pygame.display.quit()
            except Exception:  # pragma: no cover - interpreter shutdown
                pass
        self._screen = None
        self._clock = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------
    def _to_screen(self, x: np.ndarray, y: np.ndarray, x0: float, y0: float) -> list:
        pts = np.empty((len(x), 2), dtype=np.float64)
        pts[:, 0] = (x - x0) * self.scale + 0.5 * self.width
        pts[:, 1] = (y0 - y) * self.scale + 0.5 * self.height
        return pts.tolist()

    def _road_arrays(self, road):
        cached = self._road_arrays_cache.get(id(road))
        if cached is not None and cached[0] is road:
            self._road_arrays_cache.move_to_end(id(road))
            return cached[1]
        x = np.asarray(road.x, dtype=np.float64)
        y = np.asarray(road.y, dtype=np.float64)
        heading = np.asarray(road.heading, dtype=np.float64)
        s = np.asarray(road.s, dtype=np.float64)
        if road.closed:  # the last sample back to the first: the loop closes
            x, y, heading = np.append(x, x[0]), np.append(y, y[0]), np.append(heading, heading[0])
            s = np.append(s, road.length)
        # The lane's edges at each sample (constant, half the lane width, on generated roads).
        left = road.left_width_at(s)
        right = road.right_width_at(s)
        sin_h, cos_h = np.sin(heading), np.cos(heading)
        half = float(max(left.max(), right.max()))
        n = len(x)
        s_mid = (np.arange(n - 1) + 0.5) * float(road.ds)
        dash_on = np.mod(s_mid, DASH_LENGTH + DASH_GAP) < DASH_LENGTH
        arrays = (x, y, x - sin_h * left, y + cos_h * left, x + sin_h * right, y - cos_h * right, dash_on, half)
        self._road_arrays_cache[id(road)] = (road, arrays)
        while len(self._road_arrays_cache) > self._roads_kept:
            self._road_arrays_cache.popitem(last=False)
        return arrays

    def _draw_road(self, road, x0, y0):
        pygame = self._pygame
        surf = self._surf
        x, y, lx, ly, rx, ry, dash_on, half = self._road_arrays(road)
        margin = half + 1.0
        visible = np.flatnonzero((np.abs(x - x0) < self._half_w + margin)
                                 & (np.abs(y - y0) < self._half_h + margin))
        runs = list(_runs(visible, len(x)))
        line_w = max(2, int(round(0.15 * self.scale)))
        # Asphalt first for every run, so overlapping laps don't paint over lines.
        for a, b in runs:
            sl = slice(a, b + 1)
            left = self._to_screen(lx[sl], ly[sl], x0, y0)
            right = self._to_screen(rx[sl], ry[sl], x0, y0)
            right.reverse()
            pygame.draw.polygon(surf, ROAD_COLOUR, left + right)
        for a, b in runs:
            sl = slice(a, b + 1)
            pygame.draw.lines(surf, LINE_COLOUR, False, self._to_screen(lx[sl], ly[sl], x0, y0), line_w)
            pygame.draw.lines(surf, LINE_COLOUR, False, self._to_screen(rx[sl], ry[sl], x0, y0), line_w)
            centre = self._to_screen(x[sl], y[sl], x0, y0)
            for g0, g1 in _true_groups(dash_on[a:b]):
                pygame.draw.lines(surf, LINE_COLOUR, False, centre[g0:g1 + 1], line_w)

    def _draw_grid(self, x0, y0):
        pygame = self._pygame
        surf = self._surf
        s, w, h = self.scale, self.width, self.height
        gx = math.floor((x0 - self._half_w) / GRID_SPACING)
        while gx * GRID_SPACING <= x0 + self._half_w:
            px = int(round((gx * GRID_SPACING - x0) * s + 0.5 * w))
            pygame.draw.line(surf, GRID_COLOUR, (px, 0), (px, h - 1), 1)
            gx += 1
        gy = math.floor((y0 - self._half_h) / GRID_SPACING)
        while gy * GRID_SPACING <= y0 + self._half_h:
            py = int(round((y0 - gy * GRID_SPACING) * s + 0.5 * h))
            pygame.draw.line(surf, GRID_COLOUR, (0, py), (w - 1, py), 1)
            gy += 1

    def _draw_trace(self, trace, x0, y0):
        if trace is None or len(trace) < 2:
            return
        try:
            recent = trace[-MAX_TRACE_POINTS:]
        except TypeError:  # not sliceable (e.g. a deque)
            recent = list(trace)[-MAX_TRACE_POINTS:]
        pts = np.asarray(recent, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            return
        px, py = pts[:, 0], pts[:, 1]
        visible = np.flatnonzero((np.abs(px - x0) < self._half_w + 1.0)
                                 & (np.abs(py - y0) < self._half_h + 1.0))
        for a, b in _runs(visible, len(px)):
            if b > a:
                self._pygame.draw.lines(self._surf, TRACE_COLOUR, False,
                                        self._to_screen(px[a:b + 1], py[a:b + 1], x0, y0), 2)

    def _body_polygon(self, cx, cy, half_len, half_wid, angle):
        """Screen corners of a rectangle centred (cx, cy) [m, car frame rotated into the
        world but relative to the CG] with the given half extents [m], rotated by
        ``angle`` [rad]."""
        c, s = math.cos(angle), math.sin(angle)
        k = self.scale
        ox, oy = 0.5 * self.width, 0.5 * self.height
        out = []
        for u, v in ((half_len, half_wid), (half_len, -half_wid), (-half_len, -half_wid),
                     (-half_len, half_wid)):
            wx = cx + u * c - v * s
            wy = cy + u * s + v * c
            out.append((ox + wx * k, oy - wy * k))
        return out

    def _draw_car(self, params, yaw, steer):
        pygame = self._pygame
        surf = self._surf
        a, b = float(params.a), float(params.b)
        c, s = math.cos(yaw), math.sin(yaw)
        front, rear = a + CAR_OVERHANG, b + CAR_OVERHANG
        # Body: centred (front - rear) / 2 ahead of the CG.
        mid = 0.5 * (front - rear)
        body = self._body_polygon(mid * c, mid * s, 0.5 * (front + rear), 0.5 * CAR_WIDTH, yaw)
        pygame.draw.polygon(surf, CAR_COLOUR, body)
        pygame.draw.polygon(surf, CAR_OUTLINE_COLOUR, body, 1)
        # Windscreen, between the CG and the front axle.
        ws = 0.5 * a
        pygame.draw.polygon(surf, WINDSCREEN_COLOUR,
                            self._body_polygon(ws * c, ws * s, 0.18 * a, 0.4 * CAR_WIDTH, yaw))
        # Single-track wheels on the centreline: rear along the body, front steered.
        hl, hw = 0.5 * WHEEL_LENGTH, 0.5 * WHEEL_WIDTH
        pygame.draw.polygon(surf, WHEEL_COLOUR, self._body_polygon(-b * c, -b * s, hl, hw, yaw))
        pygame.draw.polygon(surf, WHEEL_COLOUR, self._body_polygon(a * c, a * s, hl, hw, yaw + steer))

    def _get_font(self):
        pygame = self._pygame
        if self._font_failed:
            return None
        try:
            if not pygame.font.get_init():
                pygame.font.init()
                self._font = None
            if self._font is None:
                self._font = pygame.font.Font(None, 20)
                self._text = None
        except Exception:  # no SDL_ttf / no default font: render without text
            self._font_failed = True
            self._font = None
        return self._font

    def _draw_text(self, vx, steer):
        font = self._get_font()
        if font is None:
            return
        text = f"{vx * 3.6:6.1f} km/h   steer {math.degrees(steer):+5.1f}\N{DEGREE SIGN}"
        try:
            if text != self._text:
                self._text_surf = font.render(text, True, TEXT_COLOUR)
                self._text = text
                tw, th = self._text_surf.get_size()
                bw, bh = self._text_bg.get_size() if self._text_bg is not None else (0, 0)
                if tw + 12 > bw or th + 8 > bh:  # grow only: at most a few allocations
                    self._text_bg = self._pygame.Surface((max(bw, tw + 12), max(bh, th + 8)),
                                                         self._pygame.SRCALPHA)
                    self._text_bg.fill(TEXT_BACKGROUND)
            # Only the box this text needs, so that a frame does not depend on what
            # was drawn before (a shared renderer draws many vehicles in turn).
            tw, th = self._text_surf.get_size()
            self._surf.blit(self._text_bg, (6, 6), area=(0, 0, tw + 12, th + 8))
            self._surf.blit(self._text_surf, (12, 10))
        except Exception:
            self._font_failed = True
            self._font = None
