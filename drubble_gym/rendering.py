"""Pygame renderer for the dRuBbLe environments.

A side view of the game: a stick-figure player runs about holding a bar stool overhead and
bounces a kick ball off its seat.  World coordinates are SI units with x to the right, y up
and the ground at y = 0.  The player state vector is

    s = (x, y, l, theta, x_dot, y_dot, l_dot, theta_dot)

with the centre of mass at ``(x, y)``, the wrist pivot at ``(x, y + d)`` and the seat centre at
``(x - l sin(theta), y + d + l cos(theta))``; the seat is a segment of half-width
``seat_half_width`` along ``e_x = (cos(theta), sin(theta))``.

The renderer follows the style of Gymnasium's ``classic_control`` renderers: pygame is imported
lazily at the first :meth:`DrubbleRenderer.draw` call, ``"rgb_array"`` mode draws into an
offscreen surface and returns a ``(height, width, 3)`` ``uint8`` frame, and ``"human"`` mode
draws into a window, pumps events and ticks a clock at ``fps``.

The drawing is purely cosmetic: the body proportions (torso, limbs, stool legs) are chosen to
look right and are not part of the dynamics.  Only the centre of mass, the stool seat and the
ball are drawn at their true positions.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

__all__ = [
    "BALL_COLOR",
    "PLAYER_COLOR",
    "SEAT_COLOR",
    "TARGET_COLOR",
    "DrubbleRenderer",
]

Color = tuple[int, int, int]
Point = tuple[float, float]

# --------------------------------------------------------------------------------------------
# Colours.  The exact RGB values of the shirt, the ball and the seat are exported so that tests
# can look for them in rendered frames; no other element uses them.
# --------------------------------------------------------------------------------------------
SKY_TOP: Color = (105, 165, 235)
SKY_BOTTOM: Color = (200, 230, 252)
CLOUD_COLOR: Color = (250, 252, 255)
GRASS_COLOR: Color = (86, 170, 72)
GRASS_EDGE_COLOR: Color = (52, 128, 48)
SHADOW_COLOR: Color = (64, 138, 56)
TICK_COLOR: Color = (235, 245, 225)
LABEL_COLOR: Color = (250, 252, 245)
PLAYER_COLOR: Color = (38, 104, 206)  # shirt
SECOND_PLAYER_COLOR: Color = (214, 92, 28)  # shirt of the second player (two-player modes)
NET_COLOR: Color = (236, 236, 240)
NET_OUTLINE_COLOR: Color = (70, 70, 84)
WALL_COLOR: Color = (150, 132, 112)
TURN_COLOR: Color = (255, 214, 0)
PANTS_COLOR: Color = (44, 48, 78)
SKIN_COLOR: Color = (241, 196, 152)
OUTLINE_COLOR: Color = (40, 34, 30)
SHOE_COLOR: Color = (30, 30, 34)
SEAT_COLOR: Color = (158, 98, 44)
STOOL_LEG_COLOR: Color = (104, 64, 32)
BALL_COLOR: Color = (222, 54, 46)
BALL_OUTLINE_COLOR: Color = (120, 26, 22)
BALL_HIGHLIGHT_COLOR: Color = (246, 150, 140)
PATH_COLOR: Color = (70, 64, 110)
PATH_OUTLINE_COLOR: Color = (245, 245, 255)
TARGET_COLOR: Color = (255, 204, 0)
TARGET_OUTLINE_COLOR: Color = (110, 80, 0)
HUD_TEXT_COLOR: Color = (20, 24, 32)

# --------------------------------------------------------------------------------------------
# Cosmetic body proportions, in metres.
# --------------------------------------------------------------------------------------------
HIP_HALF_WIDTH = 0.08
FOOT_HALF_SPREAD = 0.19
THIGH_LENGTH = 0.58
SHIN_LENGTH = 0.58
JUMP_HEIGHT = 1.3  # centre-of-mass height above which the feet leave the ground
TORSO_LENGTH = 0.55
SHOULDER_HALF_WIDTH = 0.13
NECK_LENGTH = 0.07
HEAD_RADIUS = 0.14
UPPER_ARM_LENGTH = 0.34
FOREARM_LENGTH = 0.34
STOOL_LEG_LENGTH = 0.6  # nominal length of the stool legs below the seat (along -e_y)
STOOL_LEG_FRACTION = 0.42  # stool legs are at most this fraction of l (short l: shorter legs)
SEAT_THICKNESS = 0.09

# Ranges used to keep pixel coordinates bounded for absurd (but finite) inputs.
_Y_DRAW_RANGE = (-20.0, 200.0)
_L_DRAW_RANGE = (0.0, 50.0)
_CLIP_MARGIN_PX = 60.0


def _lerp_color(a: Color, b: Color, t: float) -> Color:
    return (
        int(round(a[0] + (b[0] - a[0]) * t)),
        int(round(a[1] + (b[1] - a[1]) * t)),
        int(round(a[2] + (b[2] - a[2]) * t)),
    )


def _is_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _ball_point(ball: Sequence[float] | None) -> Point | None:
    """The ball's ``(x, y)`` centre, or None when there is no ball or it is not finite."""
    if ball is None:
        return None
    b = np.asarray(ball, dtype=np.float64).reshape(-1)
    if b.size >= 2 and _is_finite(float(b[0]), float(b[1])):
        return (float(b[0]), float(b[1]))
    return None


def _two_link_joint(a: Point, b: Point, len1: float, len2: float, outward_from: float) -> Point:
    """Middle joint (knee/elbow) of a two-segment limb from ``a`` to ``b``.

    If the limb cannot reach, it is drawn straight (stretched).  Otherwise, of the two possible
    joint positions, the one farther (horizontally) from ``outward_from`` is returned, so knees
    and elbows bend away from the body axis.
    """
    dx, dy = b[0] - a[0], b[1] - a[1]
    dist = math.hypot(dx, dy)
    total = len1 + len2
    if dist < 1e-9:
        return (a[0] - len1 if a[0] <= outward_from else a[0] + len1, a[1])
    if dist >= total:
        f = len1 / total
        return (a[0] + f * dx, a[1] + f * dy)
    ux, uy = dx / dist, dy / dist
    along = (len1 * len1 - len2 * len2 + dist * dist) / (2.0 * dist)
    h = math.sqrt(max(len1 * len1 - along * along, 0.0))
    px, py = -uy, ux
    c1 = (a[0] + along * ux + h * px, a[1] + along * uy + h * py)
    c2 = (a[0] + along * ux - h * px, a[1] + along * uy - h * py)
    return c1 if abs(c1[0] - outward_from) >= abs(c2[0] - outward_from) else c2


def _clip_segment(
    p: Point, q: Point, xmin: float, ymin: float, xmax: float, ymax: float
) -> tuple[Point, Point] | None:
    """Liang-Barsky clipping of the segment ``p``-``q`` to a rectangle (``None`` if outside)."""
    x0, y0 = p
    dx, dy = q[0] - x0, q[1] - y0
    t0, t1 = 0.0, 1.0
    for pk, qk in ((-dx, x0 - xmin), (dx, xmax - x0), (-dy, y0 - ymin), (dy, ymax - y0)):
        if pk == 0.0:
            if qk < 0.0:
                return None
            continue
        r = qk / pk
        if pk < 0.0:
            if r > t1:
                return None
            t0 = max(t0, r)
        else:
            if r < t0:
                return None
            t1 = min(t1, r)
    return (x0 + t0 * dx, y0 + t0 * dy), (x0 + t1 * dx, y0 + t1 * dy)


def _hash01(k: int, salt: int) -> float:
    """Deterministic pseudo-random number in [0, 1) for scenery placement."""
    h = (k * 374761393 + salt * 668265263) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    return ((h ^ (h >> 16)) & 0xFFFFFF) / float(0x1000000)


class DrubbleRenderer:
    """Draws dRuBbLe frames with pygame.

    Args:
        render_mode: ``"human"`` (window) or ``"rgb_array"`` (returns frames).
        fps: frames per second the ``"human"`` window is ticked at (``<= 0``: unlimited).
        width, height: frame size in pixels.
        seat_half_width: half-width of the stool seat, metres.
        wrist_offset: height ``d`` of the wrist pivot above the centre of mass, metres.
        ball_radius: ball radius, metres.
        pixels_per_metre: fixed drawing scale.

    The camera follows the player horizontally (the player is centred; when a ball is given,
    the camera frames both while keeping the player well inside the frame).  The vertical
    framing is fixed: the ground is near the bottom and, at the default size, heights up to
    6 m are visible.  A ball outside the frame is indicated by an arrow at the frame edge.
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"]}

    def __init__(
        self,
        render_mode: str,
        fps: float,
        width: int = 800,
        height: int = 450,
        seat_half_width: float = 0.35,
        wrist_offset: float = 0.3,
        ball_radius: float = 0.2,
        pixels_per_metre: float = 70.0,
    ) -> None:
        if render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if width <= 0 or height <= 0:
            raise ValueError(f"width and height must be positive, got {width}x{height}")
        if not (math.isfinite(pixels_per_metre) and pixels_per_metre > 0):
            raise ValueError(f"pixels_per_metre must be positive, got {pixels_per_metre}")
        self.render_mode = render_mode
        self.fps = float(fps)
        self.width = int(width)
        self.height = int(height)
        self.seat_half_width = float(seat_half_width)
        self.wrist_offset = float(wrist_offset)
        self.ball_radius = float(ball_radius)
        self.ppm = float(pixels_per_metre)
        # Pixel row of the ground line (y = 0); 30 px of grass at the default height.
        self.ground_px = self.height - max(12, int(round(self.height / 15.0)))

        self._pygame: Any = None
        self._gfxdraw: Any = None
        self.screen: Any = None  # display surface in "human" mode
        self.surface: Any = None  # canvas every frame is drawn into
        self.clock: Any = None
        self._background: Any = None
        self._font: Any = None
        self._small_font: Any = None
        self._label_cache: dict[str, Any] = {}
        self._cam_x = 0.0
        self._player_x: float | None = None

    # ----------------------------------------------------------------------------------------
    # Set-up / tear-down
    # ----------------------------------------------------------------------------------------
    def _ensure_init(self) -> None:
        if self._pygame is None:
            os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
            try:
                import pygame
                from pygame import gfxdraw
            except ImportError as e:
                raise DependencyNotInstalled(
                    'pygame is not installed, run `pip install "drubble-gym[render]"`'
                ) from e
            self._pygame = pygame
            self._gfxdraw = gfxdraw
        pygame = self._pygame
        if self.surface is None:
            if self.render_mode == "human":
                pygame.display.init()
                self.screen = pygame.display.set_mode((self.width, self.height))
                pygame.display.set_caption("dRuBbLe")
            self.surface = pygame.Surface((self.width, self.height))
            self._background = self._make_background()
        if self.clock is None:
            self.clock = pygame.time.Clock()
        # Fonts are (re)created whenever the font module is not initialised, e.g. because some
        # other code called pygame.quit() in the meantime.
        if self._font is None or not pygame.font.get_init():
            pygame.font.init()
            self._font = pygame.font.Font(None, max(10, int(round(self.height / 20.0))))
            self._small_font = pygame.font.Font(None, max(9, int(round(self.height / 23.0))))
            self._label_cache.clear()

    def close(self) -> None:
        """Close the window (``"human"``) and drop all pygame resources of this renderer.

        ``pygame.quit()`` is deliberately not called so that other renderers in the same process
        keep working; the display is shut down in ``"human"`` mode.
        """
        if self._pygame is not None and self.screen is not None:
            self._pygame.display.quit()
        self.screen = None
        self.surface = None
        self.clock = None
        self._background = None
        self._font = None
        self._small_font = None
        self._label_cache.clear()

    # ----------------------------------------------------------------------------------------
    # Coordinate helpers
    # ----------------------------------------------------------------------------------------
    def _to_px(self, p: Point) -> Point:
        return (
            self.width / 2.0 + (p[0] - self._cam_x) * self.ppm,
            self.ground_px - p[1] * self.ppm,
        )

    def _px_len(self, metres: float, minimum: int = 1) -> int:
        return max(minimum, int(round(metres * self.ppm)))

    def _on_canvas(self, px: Point, margin: float) -> bool:
        return -margin <= px[0] <= self.width + margin and -margin <= px[1] <= self.height + margin

    def _line(self, color: Color, a: Point, b: Point, width_m: float) -> None:
        """Thick world-space line with round caps, clipped to the canvas."""
        pa, pb = self._to_px(a), self._to_px(b)
        m = _CLIP_MARGIN_PX
        clipped = _clip_segment(pa, pb, -m, -m, self.width + m, self.height + m)
        if clipped is None:
            return
        (x0, y0), (x1, y1) = clipped
        w = self._px_len(width_m)
        p0 = (int(round(x0)), int(round(y0)))
        p1 = (int(round(x1)), int(round(y1)))
        pygame = self._pygame
        pygame.draw.line(self.surface, color, p0, p1, w)
        if w >= 3:
            r = w // 2
            pygame.draw.circle(self.surface, color, p0, r)
            pygame.draw.circle(self.surface, color, p1, r)

    def _disc(self, color: Color, c: Point, radius_m: float, outline: Color | None = None) -> None:
        pc = self._to_px(c)
        r = self._px_len(radius_m)
        if not self._on_canvas(pc, r + 2):
            return
        x, y = int(round(pc[0])), int(round(pc[1]))
        self._gfxdraw.filled_circle(self.surface, x, y, r, color)
        self._gfxdraw.aacircle(self.surface, x, y, r, outline if outline is not None else color)

    def _polygon(self, color: Color, pts: Sequence[Point], outline: Color | None = None) -> None:
        px = [self._to_px(p) for p in pts]
        if not any(self._on_canvas(p, _CLIP_MARGIN_PX) for p in px):
            return
        ipx = [(int(round(x)), int(round(y))) for x, y in px]
        self._gfxdraw.filled_polygon(self.surface, ipx, color)
        self._gfxdraw.aapolygon(self.surface, ipx, outline if outline is not None else color)

    # ----------------------------------------------------------------------------------------
    # Drawing
    # ----------------------------------------------------------------------------------------
    def draw(
        self,
        state: Any,
        *,
        target: Sequence[float] | None = None,
        hud: str = "",
        ball: Sequence[float] | None = None,
        ball_path: Any = None,
        others: Sequence[Any] = (),
        net: tuple[float, float] | None = None,
        walls: tuple[float, float] | None = None,
        camera_x: float | None = None,
        active: int | None = None,
    ) -> np.ndarray | None:
        """Draw one frame.

        Args:
            state: player state ``(x, y, l, theta, x_dot, y_dot, l_dot, theta_dot)``; only the
                first four entries are used.  If any of them is not finite the player is not
                drawn (the scenery still is).
            target: optional ``(x, y)`` target marker in world coordinates.
            hud: text shown at the top-left (``"\\n"`` separates lines).
            ball: optional ``(x, y)`` ball centre.
            ball_path: optional ``(K, 2)`` array of predicted ball positions, drawn as dots.
            others: further players' states (two-player modes), drawn in
                ``SECOND_PLAYER_COLOR``.
            net: optional ``(half_width, top_y)``: a post at ``x = 0`` of that half-width
                whose top is a half-disc of that radius centred at ``(0, top_y)``.
            walls: optional ``(x_left, x_right)`` back walls.
            camera_x: a fixed camera centre (m) instead of following the player.
            active: index of the player whose turn it is (0: ``state``, 1: ``others[0]``),
                marked with a triangle over the head.

        Returns:
            ``(height, width, 3)`` ``uint8`` frame in ``"rgb_array"`` mode, ``None`` in
            ``"human"`` mode.
        """
        self._ensure_init()
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        if s.size < 4:
            raise ValueError(f"state must have at least 4 entries, got shape {np.shape(state)}")
        px_, py_, pl, pth = (float(v) for v in s[:4])
        player_ok = _is_finite(px_, py_, pl, pth)
        ball_xy = _ball_point(ball)

        self._player_x = px_ if player_ok else None
        if camera_x is not None and math.isfinite(camera_x):
            self._cam_x = float(camera_x)
        else:
            self._update_camera(self._player_x, ball_xy)
        players = [(s, PLAYER_COLOR)] + [(np.asarray(o, dtype=np.float64).reshape(-1),
                                          SECOND_PLAYER_COLOR) for o in others]
        players = [(q, c) for q, c in players if q.size >= 4 and _is_finite(*map(float, q[:4]))]
        self._draw_scene(players, ball_xy, target=target, hud=hud, ball_path=ball_path,
                         net=net, walls=walls, active=active)
        return self._present()

    def _draw_scene(self, players: list[tuple[np.ndarray, Color]], ball_xy: Point | None, *,
                    target: Sequence[float] | None, hud: str, ball_path: Any,
                    net: tuple[float, float] | None, walls: tuple[float, float] | None,
                    active: int | None) -> None:
        """Paint the frame onto the surface, back to front: sky, clouds, ground, walls,
        net, shadows, target, ball path, the (finite) ``players`` in their colours, the
        turn marker over ``players[active]``, the ball, the HUD."""
        self.surface.blit(self._background, (0, 0))
        self._draw_clouds()
        self._draw_ground()
        if walls is not None:
            self._draw_walls(walls)
        if net is not None:
            self._draw_net(*net)
        for q, _ in players:
            self._draw_shadow(float(q[0]), max(float(q[1]), 0.0), 0.45)
        if ball_xy is not None:
            self._draw_shadow(ball_xy[0], max(ball_xy[1], 0.0), self.ball_radius * 1.3)
        if target is not None:
            self._draw_target(target)
        if ball_path is not None:
            self._draw_ball_path(ball_path)
        for q, color in players:
            self._draw_player(float(q[0]), float(q[1]), float(q[2]), float(q[3]), color)
        if active is not None and 0 <= active < len(players):
            self._draw_turn_marker(players[active][0])
        if ball_xy is not None:
            self._draw_ball(ball_xy)
        if hud:
            self._draw_hud(hud)

    def _present(self) -> np.ndarray | None:
        """The painted surface: shown on the window (``"human"``, paced to ``fps``; None)
        or returned as a ``(height, width, 3)`` ``uint8`` frame."""
        pygame = self._pygame
        if self.render_mode == "human":
            self.screen.blit(self.surface, (0, 0))
            pygame.event.pump()
            self.clock.tick(self.fps if self.fps > 0 and math.isfinite(self.fps) else 0)
            pygame.display.flip()
            return None
        frame = np.transpose(np.array(pygame.surfarray.pixels3d(self.surface)), axes=(1, 0, 2))
        return np.ascontiguousarray(frame, dtype=np.uint8)

    def _update_camera(self, player_x: float | None, ball_xy: Point | None) -> None:
        if player_x is None:
            if ball_xy is not None:
                self._cam_x = ball_xy[0]
            return  # otherwise keep the last camera position
        cam = player_x
        if ball_xy is not None:
            # Frame both, but keep the player at least 20 % of the width inside the frame.
            slack = max(0.0, (0.5 - 0.2) * self.width / self.ppm)
            cam = min(max(0.5 * (player_x + ball_xy[0]), player_x - slack), player_x + slack)
        self._cam_x = cam

    def _make_background(self) -> Any:
        pygame = self._pygame
        bg = pygame.Surface((self.width, self.height))
        top = max(1, self.ground_px)
        for row in range(self.ground_px):
            pygame.draw.line(
                bg, _lerp_color(SKY_TOP, SKY_BOTTOM, row / top), (0, row), (self.width, row)
            )
        bg.fill(GRASS_COLOR, pygame.Rect(0, self.ground_px, self.width, self.height))
        edge = max(2, self.height // 150)
        bg.fill(GRASS_EDGE_COLOR, pygame.Rect(0, self.ground_px, self.width, edge))
        return bg

    def _draw_clouds(self) -> None:
        """A few puffy clouds with parallax (they scroll at a fraction of the camera speed)."""
        parallax, spacing = 0.25, 7.0
        cam = self._cam_x * parallax
        half_w = self.width / (2.0 * self.ppm)
        if not math.isfinite(cam) or abs(cam) > 1e12:
            return
        k0 = math.floor((cam - half_w) / spacing) - 1
        k1 = math.floor((cam + half_w) / spacing) + 1
        for k in range(k0, k1 + 1):
            if _hash01(k, 1) < 0.35:
                continue
            cx = k * spacing + spacing * _hash01(k, 2)
            cy = 3.6 + 2.2 * _hash01(k, 3)
            size = 0.3 + 0.25 * _hash01(k, 4)
            sx = self.width / 2.0 + (cx - cam) * self.ppm
            sy = self.ground_px - cy * self.ppm
            for dx, dy, r in ((-1.1, 0.15, 0.7), (0.0, -0.1, 1.0), (1.05, 0.12, 0.75)):
                rr = self._px_len(r * size)
                x = int(round(sx + dx * size * self.ppm))
                y = int(round(sy + dy * size * self.ppm))
                if -rr <= x <= self.width + rr and -rr <= y <= self.height + rr:
                    self._gfxdraw.filled_circle(self.surface, x, y, rr, CLOUD_COLOR)
                    self._gfxdraw.aacircle(self.surface, x, y, rr, CLOUD_COLOR)

    def _label(self, text: str, font: Any, color: Color) -> Any:
        key = f"{id(font)}|{color}|{text}"
        surf = self._label_cache.get(key)
        if surf is None:
            if len(self._label_cache) > 256:
                self._label_cache.clear()
            surf = font.render(text, True, color)
            self._label_cache[key] = surf
        return surf

    def _draw_ground(self) -> None:
        """Distance ticks every metre, labelled every 5 m; they scroll with the camera."""
        pygame = self._pygame
        half_w = self.width / (2.0 * self.ppm)
        left = self._cam_x - half_w
        k0 = math.floor(left)
        n = int(math.ceil(2.0 * half_w)) + 2
        g = self.ground_px
        small, big = max(3, self.height // 75), max(6, self.height // 37)
        for i in range(n):
            k = k0 + i
            sx = int(round(self.width / 2.0 + (k - self._cam_x) * self.ppm))
            if sx < -40 or sx > self.width + 40:
                continue
            major = k % 5 == 0
            pygame.draw.line(
                self.surface, TICK_COLOR, (sx, g), (sx, g + (big if major else small)), 2
            )
            if major:
                label = self._label(
                    f"{k:d}" if abs(k) < 10**9 else f"{k:.3g}", self._small_font, LABEL_COLOR
                )
                rect = label.get_rect()
                rect.midleft = (sx + 4, g + (self.height - g) // 2 + 1)
                self.surface.blit(label, rect)

    def _draw_shadow(self, x: float, height: float, half_width_m: float) -> None:
        """Soft ellipse on the ground, smaller the higher the object is."""
        pygame = self._pygame
        shrink = 1.0 / (1.0 + 0.25 * min(height, 100.0))
        w = max(2, int(round(2 * half_width_m * shrink * self.ppm)))
        h = max(2, int(round(0.1 * shrink * self.ppm)))
        cx, _ = self._to_px((x, 0.0))
        if not -w <= cx <= self.width + w:
            return
        rect = pygame.Rect(0, 0, w, h)
        rect.center = (int(round(cx)), self.ground_px + h // 2 + 1)
        pygame.draw.ellipse(self.surface, SHADOW_COLOR, rect)

    def _draw_target(self, target: Sequence[float]) -> None:
        t = np.asarray(target, dtype=np.float64).reshape(-1)
        if t.size < 2 or not _is_finite(float(t[0]), float(t[1])):
            return
        tx, ty = float(t[0]), float(t[1])
        pc = self._to_px((tx, ty))
        r = self._px_len(0.16, 4)
        if not self._on_canvas(pc, r + 4):
            return
        x, y = int(round(pc[0])), int(round(pc[1]))
        gd, pygame = self._gfxdraw, self._pygame
        for rr, col in ((r + 2, TARGET_OUTLINE_COLOR), (r, TARGET_COLOR)):
            pygame.draw.circle(self.surface, col, (x, y), rr, 3 if rr == r else 5)
        gd.aacircle(self.surface, x, y, r + 3, TARGET_OUTLINE_COLOR)
        arm = r + 6
        pygame.draw.line(self.surface, TARGET_OUTLINE_COLOR, (x - arm, y), (x + arm, y), 2)
        pygame.draw.line(self.surface, TARGET_OUTLINE_COLOR, (x, y - arm), (x, y + arm), 2)

    def _draw_ball_path(self, ball_path: Any) -> None:
        try:
            pts = np.asarray(ball_path, dtype=np.float64).reshape(-1, 2)
        except (TypeError, ValueError):
            return
        r = self._px_len(0.05, 2)
        for bx, by in pts:
            if not _is_finite(float(bx), float(by)):
                continue
            pc = self._to_px((float(bx), float(by)))
            if not self._on_canvas(pc, r + 1):
                continue
            x, y = int(round(pc[0])), int(round(pc[1]))
            self._gfxdraw.filled_circle(self.surface, x, y, r, PATH_COLOR)
            self._gfxdraw.aacircle(self.surface, x, y, r, PATH_OUTLINE_COLOR)

    def _draw_net(self, half_width: float, top_y: float) -> None:
        post = [(-half_width, 0.0), (half_width, 0.0), (half_width, top_y), (-half_width, top_y)]
        self._polygon(NET_COLOR, post, NET_OUTLINE_COLOR)
        self._disc(NET_COLOR, (0.0, top_y), half_width, NET_OUTLINE_COLOR)
        for k in range(1, int(top_y / 0.5)):  # the mesh
            self._line(NET_OUTLINE_COLOR, (-half_width, 0.5 * k), (half_width, 0.5 * k), 0.02)

    def _draw_walls(self, walls: tuple[float, float]) -> None:
        height = (self.ground_px + 10) / self.ppm
        for x, outward in ((walls[0], -1.0), (walls[1], 1.0)):
            self._polygon(WALL_COLOR, [(x, 0.0), (x + outward, 0.0), (x + outward, height),
                                       (x, height)], NET_OUTLINE_COLOR)

    def _draw_turn_marker(self, state: np.ndarray) -> None:
        x = float(state[0])
        top = float(state[1]) + self.wrist_offset + max(float(state[2]), 0.0) + 0.35
        size = max(0.12, 6.0 / self.ppm)
        self._polygon(TURN_COLOR, [(x - size, top + 1.6 * size), (x + size, top + 1.6 * size),
                                   (x, top)], OUTLINE_COLOR)

    def _draw_player(self, x: float, y: float, l: float, theta: float,
                     shirt_color: Color = PLAYER_COLOR) -> None:
        """The player at hips ``(x, y)`` holding its stool (length ``l``, tilt ``theta``),
        ``y`` and ``l`` clamped to the drawable ranges: legs, torso and head, arms, then
        the stool and the hands gripping its legs."""
        y = min(max(y, _Y_DRAW_RANGE[0]), _Y_DRAW_RANGE[1])
        l = min(max(l, _L_DRAW_RANGE[0]), _L_DRAW_RANGE[1])
        leg_tops, leg_bots, seat_poly, leg_len = self._stool_geometry(x, y, l, theta)
        hands = leg_bots
        self._draw_legs(x, y)
        shoulders = self._draw_torso(x, y, shirt_color)
        # Arms up to the hands holding the stool legs.
        for shoulder, hand in zip(shoulders, hands, strict=True):
            elbow = _two_link_joint(shoulder, hand, UPPER_ARM_LENGTH, FOREARM_LENGTH, x)
            self._line(shirt_color, shoulder, elbow, 0.085)  # sleeve
            self._line(SKIN_COLOR, elbow, hand, 0.07)
        self._draw_stool(leg_tops, leg_bots, seat_poly, leg_len)
        for hand in hands:
            self._disc(SKIN_COLOR, hand, 0.055, OUTLINE_COLOR)

    def _stool_geometry(self, x: float, y: float, l: float, theta: float
                        ) -> tuple[list[Point], list[Point], list[Point], float]:
        """``(leg tops, leg bottoms (the hands), seat polygon, leg length)`` of the stool of
        a player at hips ``(x, y)``: its legs hang from under the seat toward the hands
        (splaying slightly)."""
        st, ct = math.sin(theta), math.cos(theta)
        ey = (-st, ct)  # stool axis, pointing from the wrist pivot to the seat
        ex = (ct, st)  # along the seat
        pivot = (x, y + self.wrist_offset)
        seat = (pivot[0] + l * ey[0], pivot[1] + l * ey[1])
        hw = self.seat_half_width
        leg_len = min(STOOL_LEG_LENGTH, STOOL_LEG_FRACTION * l)

        def along(base: Point, a: float, b: float) -> Point:
            return (base[0] + a * ex[0] + b * ey[0], base[1] + a * ex[1] + b * ey[1])

        leg_tops = [along(seat, sgn * 0.62 * hw, -0.5 * SEAT_THICKNESS) for sgn in (-1, 1)]
        leg_bots = [along(seat, sgn * 0.85 * hw, -leg_len) for sgn in (-1, 1)]
        seat_poly = [
            along(seat, -hw, -0.5 * SEAT_THICKNESS),
            along(seat, hw, -0.5 * SEAT_THICKNESS),
            along(seat, hw, 0.5 * SEAT_THICKNESS),
            along(seat, -hw, 0.5 * SEAT_THICKNESS),
        ]
        return leg_tops, leg_bots, seat_poly, leg_len

    def _draw_legs(self, x: float, y: float) -> None:
        """Legs and shoes from the hips at ``(x, y)``: feet on the ground while in contact,
        hanging at full length when jumping."""
        hips = [(x - HIP_HALF_WIDTH, y), (x + HIP_HALF_WIDTH, y)]
        airborne = y > JUMP_HEIGHT
        foot_y = y - JUMP_HEIGHT if airborne else 0.0
        feet = [(x - FOOT_HALF_SPREAD, foot_y), (x + FOOT_HALF_SPREAD, foot_y)]
        for hip, foot, sgn in zip(hips, feet, (-1, 1), strict=True):
            knee = _two_link_joint(hip, foot, THIGH_LENGTH, SHIN_LENGTH, x)
            self._line(PANTS_COLOR, hip, knee, 0.11)
            self._line(PANTS_COLOR, knee, foot, 0.1)
            self._line(
                SHOE_COLOR,
                (foot[0] - sgn * 0.03, foot[1] + 0.03),
                (foot[0] + sgn * 0.13, foot[1] + 0.03),
                0.07,
            )

    def _draw_torso(self, x: float, y: float, shirt_color: Color) -> list[Point]:
        """Neck, shirt and head above the hips at ``(x, y)``; the two shoulders."""
        shoulder_y = y + TORSO_LENGTH
        shoulders = [(x - SHOULDER_HALF_WIDTH, shoulder_y), (x + SHOULDER_HALF_WIDTH, shoulder_y)]
        head = (x, shoulder_y + NECK_LENGTH + HEAD_RADIUS)
        shirt = [
            (x - HIP_HALF_WIDTH - 0.05, y - 0.05),
            (x + HIP_HALF_WIDTH + 0.05, y - 0.05),
            (x + SHOULDER_HALF_WIDTH + 0.03, shoulder_y + 0.02),
            (x - SHOULDER_HALF_WIDTH - 0.03, shoulder_y + 0.02),
        ]
        self._line(SKIN_COLOR, (x, shoulder_y), head, 0.07)
        self._polygon(shirt_color, shirt)
        self._disc(SKIN_COLOR, head, HEAD_RADIUS, OUTLINE_COLOR)
        return shoulders

    def _draw_stool(self, leg_tops: list[Point], leg_bots: list[Point],
                    seat_poly: list[Point], leg_len: float) -> None:
        """The stool's legs, its foot rung (legs longer than 0.2 m) and its seat."""
        for top, bot in zip(leg_tops, leg_bots, strict=True):
            self._line(STOOL_LEG_COLOR, top, bot, 0.055)
        if leg_len > 0.2:
            f = 0.6
            rung = [
                (t[0] + f * (b[0] - t[0]), t[1] + f * (b[1] - t[1]))
                for t, b in zip(leg_tops, leg_bots, strict=True)
            ]
            self._line(STOOL_LEG_COLOR, rung[0], rung[1], 0.04)
        self._polygon(SEAT_COLOR, seat_poly, STOOL_LEG_COLOR)

    def _draw_ball(self, ball_xy: Point) -> None:
        pc = self._to_px(ball_xy)
        r = self._px_len(self.ball_radius, 2)
        if self._on_canvas(pc, 0.0):
            x, y = int(round(pc[0])), int(round(pc[1]))
            gd = self._gfxdraw
            gd.filled_circle(self.surface, x, y, r, BALL_COLOR)
            gd.aacircle(self.surface, x, y, r, BALL_OUTLINE_COLOR)
            hr = max(1, r // 4)
            gd.filled_circle(self.surface, x - r // 3, y - r // 3, hr, BALL_HIGHLIGHT_COLOR)
            gd.aacircle(self.surface, x - r // 3, y - r // 3, hr, BALL_HIGHLIGHT_COLOR)
            return
        self._draw_offscreen_indicator(ball_xy, pc)

    def _draw_offscreen_indicator(self, ball_xy: Point, pc: Point) -> None:
        """Arrow at the frame edge pointing toward an off-frame ball, with its height/distance."""
        pygame = self._pygame
        m = 14.0
        cx = min(max(pc[0], m), self.width - m)
        cy = min(max(pc[1], m), self.ground_px - m)
        dx, dy = pc[0] - cx, pc[1] - cy
        norm = math.hypot(dx, dy)
        if norm < 1e-9 or not math.isfinite(norm):
            return
        ux, uy = dx / norm, dy / norm
        size = 11.0
        tip = (cx + ux * size * 0.6, cy + uy * size * 0.6)
        base = (cx - ux * size * 0.6, cy - uy * size * 0.6)
        left = (base[0] - uy * size * 0.6, base[1] + ux * size * 0.6)
        right = (base[0] + uy * size * 0.6, base[1] - ux * size * 0.6)
        pts = [(int(round(p[0])), int(round(p[1]))) for p in (tip, left, right)]
        self._gfxdraw.filled_polygon(self.surface, pts, BALL_COLOR)
        self._gfxdraw.aapolygon(self.surface, pts, BALL_OUTLINE_COLOR)
        if abs(uy) >= abs(ux):  # above (or below) the frame: show the height
            text = f"{ball_xy[1]:.1f} m" if abs(ball_xy[1]) < 1e6 else "far"
        else:
            ref = self._player_x if self._player_x is not None else self._cam_x
            dist = ball_xy[0] - ref
            text = f"{dist:+.1f} m" if abs(dist) < 1e6 else "far"
        label = self._label(text, self._small_font, HUD_TEXT_COLOR)
        rect = label.get_rect()
        off_x = size + 2 + rect.width / 2.0
        off_y = size + 2 + rect.height / 2.0
        rect.center = (int(round(cx - ux * off_x)), int(round(cy - uy * off_y)))
        rect.clamp_ip(pygame.Rect(0, 0, self.width, self.ground_px))
        self.surface.blit(label, rect)

    def _draw_hud(self, hud: str) -> None:
        pygame = self._pygame
        lines = [self._font.render(line, True, HUD_TEXT_COLOR) for line in hud.split("\n")]
        pad = 5
        w = max(s.get_width() for s in lines) + 2 * pad
        h = sum(s.get_height() for s in lines) + 2 * pad
        box = pygame.Surface((min(w, self.width), min(h, self.height)), pygame.SRCALPHA)
        box.fill((255, 255, 255, 150))
        self.surface.blit(box, (4, 4))
        yy = 4 + pad
        for s in lines:
            self.surface.blit(s, (4 + pad, yy))
            yy += s.get_height()
