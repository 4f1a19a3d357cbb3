"""Tests for drubble_gym.rendering (run headless with the SDL dummy video driver)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("pygame")

from gymnasium.error import DependencyNotInstalled

from drubble_gym.rendering import (
    BALL_COLOR,
    PLAYER_COLOR,
    SEAT_COLOR,
    TARGET_COLOR,
    DrubbleRenderer,
)

W, H, PPM = 800, 450, 70.0
REST = np.array([0.0, 1.112, 1.449, 0.0, 0.0, 0.0, 0.0, 0.0])


def _state(**kw: float) -> np.ndarray:
    s = REST.copy()
    for i, name in enumerate(("x", "y", "l", "theta")):
        if name in kw:
            s[i] = kw[name]
    return s


def _mask(frame: np.ndarray, color: tuple[int, int, int]) -> np.ndarray:
    return np.all(frame == np.asarray(color, dtype=np.uint8), axis=-1)


def _centroid(mask: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    assert rows.size > 0, "colour not found in frame"
    return float(cols.mean()), float(rows.mean())


def _ground_row(frame: np.ndarray) -> int:
    """First row (from the top) of the grass: pixel rows below are the ground strip."""
    col = frame[:, 5, :].astype(int)
    green = (col[:, 1] > col[:, 0] + 40) & (col[:, 1] > col[:, 2] + 40)
    return int(np.argmax(green))


@pytest.fixture
def renderer():
    r = DrubbleRenderer("rgb_array", fps=30)
    yield r
    r.close()


def test_frame_shape_and_dtype(renderer: DrubbleRenderer) -> None:
    frame = renderer.draw(REST, target=(0.0, 3.2), hud="t = 0.00 s")
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (H, W, 3)
    assert frame.dtype == np.uint8
    assert frame.flags["C_CONTIGUOUS"]
    # The frame is a copy: drawing again must not change a previously returned frame.
    before = frame.copy()
    renderer.draw(_state(theta=0.7))
    np.testing.assert_array_equal(frame, before)


def test_custom_size() -> None:
    r = DrubbleRenderer("rgb_array", fps=30, width=320, height=240, pixels_per_metre=30.0)
    frame = r.draw(REST)
    assert frame is not None and frame.shape == (240, 320, 3)
    r.close()


def test_different_states_give_different_frames(renderer: DrubbleRenderer) -> None:
    a = renderer.draw(REST)
    b = renderer.draw(_state(y=0.7, theta=0.5, l=1.1))
    assert a is not None and b is not None
    assert np.count_nonzero(np.any(a != b, axis=-1)) > 500


def test_ground_near_bottom_and_six_metres_visible(renderer: DrubbleRenderer) -> None:
    frame = renderer.draw(REST)
    g = _ground_row(frame)
    assert H - 60 < g < H - 10
    assert g / PPM >= 5.9  # heights up to ~6 m fit above the ground


@pytest.mark.parametrize("x", [0.0, 1000.0, -1234.5])
def test_camera_follows_player(renderer: DrubbleRenderer, x: float) -> None:
    frame = renderer.draw(_state(x=x))
    g = _ground_row(frame)
    # Torso (shirt) centre is about 0.3 m above the centre of mass.
    row = int(round(g - (1.112 + 0.3) * PPM))
    col = W // 2
    patch = frame[row - 6 : row + 7, col - 6 : col + 7]
    assert _mask(patch, PLAYER_COLOR).any()
    cx, _ = _centroid(_mask(frame, PLAYER_COLOR))
    assert abs(cx - W / 2) < 5


def test_ground_ticks_scroll(renderer: DrubbleRenderer) -> None:
    a = renderer.draw(_state(x=0.0))
    b = renderer.draw(_state(x=0.5))
    g = _ground_row(a)
    ground_a, ground_b = a[g + 3 :], b[g + 3 :]
    assert np.any(ground_a != ground_b)


def test_seat_drawn_at_true_position(renderer: DrubbleRenderer) -> None:
    for theta in (0.0, 0.4, -0.3):
        s = _state(theta=theta)
        frame = renderer.draw(s)
        g = _ground_row(frame)
        l, d = s[2], 0.3
        seat_x = -l * np.sin(theta)
        seat_y = s[1] + d + l * np.cos(theta)
        cx, cy = _centroid(_mask(frame, SEAT_COLOR))
        assert abs(cx - (W / 2 + seat_x * PPM)) < 3
        assert abs(cy - (g - seat_y * PPM)) < 3


def test_stool_tilt_direction(renderer: DrubbleRenderer) -> None:
    """theta > 0 tilts the stool to the left (toward -x)."""
    frame = renderer.draw(_state(theta=0.5))
    cx, _ = _centroid(_mask(frame, SEAT_COLOR))
    assert cx < W / 2 - 30


def test_ball_drawn_only_when_given(renderer: DrubbleRenderer) -> None:
    no_ball = renderer.draw(REST)
    assert not _mask(no_ball, BALL_COLOR).any()

    frame = renderer.draw(REST, ball=(1.0, 4.5))
    g = _ground_row(frame)
    mask = _mask(frame, BALL_COLOR)
    bx, by = _centroid(mask)
    px, _ = _centroid(_mask(frame, PLAYER_COLOR))
    # Ball is 1 m to the right of the player and 4.5 m above the ground.
    assert abs((bx - px) - 1.0 * PPM) < 3
    assert abs(by - (g - 4.5 * PPM)) < 3
    assert mask[int(round(by)), int(round(bx))]
    # Roughly a disc of radius 0.2 m = 14 px.
    assert np.pi * 10**2 < mask.sum() < np.pi * 15**2


def test_ball_and_player_both_framed(renderer: DrubbleRenderer) -> None:
    frame = renderer.draw(_state(x=10.0), ball=(14.0, 3.0))
    assert _mask(frame, BALL_COLOR).any()
    assert _mask(frame, PLAYER_COLOR).any()


def test_ball_above_frame_is_indicated(renderer: DrubbleRenderer) -> None:
    frame = renderer.draw(REST, ball=(0.5, 12.0))
    mask = _mask(frame, BALL_COLOR)
    assert mask.any()
    rows, _ = np.nonzero(mask)
    assert rows.max() < 40  # only the small arrow at the top edge


def test_ball_far_to_the_side_is_indicated(renderer: DrubbleRenderer) -> None:
    frame = renderer.draw(REST, ball=(-40.0, 2.0))
    mask = _mask(frame, BALL_COLOR)
    assert mask.any()
    _, cols = np.nonzero(mask)
    assert cols.max() < 40
    assert _mask(frame, PLAYER_COLOR).any()  # the player stays in frame


def test_ball_path_dots(renderer: DrubbleRenderer) -> None:
    from drubble_gym.rendering import PATH_COLOR

    t = np.linspace(0.0, 0.8, 6)
    path = np.c_[1.0 + 1.5 * t, 4.5 + 3.0 * t - 4.9 * t**2]
    without = renderer.draw(REST, ball=(1.0, 4.5))
    with_path = renderer.draw(REST, ball=(1.0, 4.5), ball_path=path)
    assert not _mask(without, PATH_COLOR).any()
    assert _mask(with_path, PATH_COLOR).any()
    # Degenerate paths are ignored gracefully.
    renderer.draw(REST, ball_path=np.zeros((0, 2)))
    renderer.draw(REST, ball_path=np.array([[np.nan, 1.0], [1.0, np.inf], [1e30, 1.0]]))


def test_target_marker(renderer: DrubbleRenderer) -> None:
    without = renderer.draw(REST)
    frame = renderer.draw(REST, target=(2.0, 3.2))
    assert not _mask(without, TARGET_COLOR).any()
    g = _ground_row(frame)
    cx, cy = _centroid(_mask(frame, TARGET_COLOR))
    assert abs(cx - (W / 2 + 2.0 * PPM)) < 3
    assert abs(cy - (g - 3.2 * PPM)) < 3


def test_hud_text(renderer: DrubbleRenderer) -> None:
    a = renderer.draw(REST)
    b = renderer.draw(REST, hud="step 12  reward 3.40")
    region = (slice(0, 40), slice(0, 300))
    assert np.any(a[region] != b[region])
    renderer.draw(REST, hud="two\nlines")


EXTREME_STATES = [
    _state(theta=np.pi / 2),
    _state(theta=-np.pi / 2),
    _state(theta=np.pi),
    _state(l=0.25),
    _state(l=3.0, theta=1.2),
    _state(y=0.2),
    _state(y=4.0, l=3.0),
    _state(x=1e4),
    _state(x=-1e4, y=0.2, l=0.25, theta=-np.pi / 2),
    _state(x=1e300, y=1e300, l=-1e300, theta=1e300),
    _state(l=0.0),
    _state(y=-5.0),
    np.full(8, 1e308),
]


@pytest.mark.parametrize("state", EXTREME_STATES)
def test_extreme_states_do_not_crash(renderer: DrubbleRenderer, state: np.ndarray) -> None:
    frame = renderer.draw(state, target=(state[0], 3.0), hud="extreme", ball=(state[0] + 1, 5.0))
    assert frame is not None and frame.shape == (H, W, 3) and frame.dtype == np.uint8


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state_skips_player(renderer: DrubbleRenderer, bad: float) -> None:
    s = REST.copy()
    s[3] = bad
    frame = renderer.draw(s, ball=(np.nan, 1.0), target=(np.nan, np.nan), hud="nan")
    assert frame is not None and frame.shape == (H, W, 3)
    assert not _mask(frame, PLAYER_COLOR).any()
    assert not _mask(frame, BALL_COLOR).any()
    # The renderer recovers on the next finite state.
    assert _mask(renderer.draw(REST), PLAYER_COLOR).any()


def test_float32_and_list_inputs(renderer: DrubbleRenderer) -> None:
    frame = renderer.draw(REST.astype(np.float32).tolist(), ball=[1.0, 2.0], target=[0, 3])
    assert frame is not None and _mask(frame, BALL_COLOR).any()


def test_human_mode_dummy_driver() -> None:
    r = DrubbleRenderer("human", fps=1000)
    assert r.draw(REST, hud="human") is None
    assert r.draw(_state(theta=0.3), ball=(1.0, 4.0)) is None
    r.close()
    # Drawing after close re-opens the window.
    assert r.draw(REST) is None
    r.close()
    r.close()  # idempotent


def test_draw_after_close_rgb(renderer: DrubbleRenderer) -> None:
    renderer.draw(REST)
    renderer.close()
    frame = renderer.draw(REST)
    assert frame is not None and _mask(frame, PLAYER_COLOR).any()


def test_survives_pygame_quit_elsewhere(renderer: DrubbleRenderer) -> None:
    import pygame

    renderer.draw(REST, hud="a")
    pygame.quit()  # e.g. another env's close()
    frame = renderer.draw(REST, hud="b")
    assert frame is not None


def test_invalid_render_mode() -> None:
    with pytest.raises(ValueError):
        DrubbleRenderer("ansi", fps=30)


def test_missing_pygame_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)
    r = DrubbleRenderer("rgb_array", fps=30)
    with pytest.raises(DependencyNotInstalled, match="drubble-gym\\[render\\]"):
        r.draw(REST)
