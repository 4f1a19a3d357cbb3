"""The play loop: a human plays a dRuBbLe env in a pygame window.

One loop iteration is one frame: the events are read, the action of the keys (and of a
gamepad's sticks) held down is applied for one env step, and the env's ``rgb_array``
frame (the renderer's scene and HUD) is shown above a panel with the controls and the
game's state. The window is ticked at the env's ``render_fps`` (50 frames a second at
the default ``dt``, i.e. real time).

Phases of a game of ``DrubbleJuggle-v0``, as in the original game:

1. *angle*: the throw angle sweeps back and forth between 11° and 79°; Space sets it.
2. *speed*: the throw speed sweeps between 2.5 and 17.5 m/s; Space sets it and the ball
   is thrown. In either phase, Enter takes the seeded throw (the env's own random one)
   instead. The predicted flight of the ball is drawn while aiming.
3. *playing*: until the episode ends (the ball touches the ground, the stool is dropped,
   or the time is up).
4. *over*: the score is entered into the high scores; Space plays again.

Envs without a throw (``Drubble-v0``, and the two-player ``DrubbleVolley-v0`` and
``DrubbleDouble-v0``) start in *ready* (Space starts) and have no aim. In the two-player
envs the person is player 0 and the other player is the computer (``level=`` picks the
Volley computer's level), a trained agent (``opponent=`` a run folder or model .zip), or a
second person on the same keyboard (``two_players=True``, :data:`keyboard.TWO_PLAYER_AXES`;
a second gamepad plays player 1). Their results are kept beside the high scores, one table
per env and other player: the point difference of a Volley match, Double's shared score.
Always: P or Esc pauses, R restarts the game (a new aim, the same start), Q or closing
the window quits, 1 / 2 / 3 choose the difficulty easy / hard / silly before a throw.
"""

from __future__ import annotations

import math
import os
import secrets
import sys
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np

from ..envs.juggle import DrubbleJuggleEnv
from . import keyboard
from .recording import EpisodeRecorder
from .scores import HighScores

__all__ = ["DIFFICULTY_KEYS", "NoDisplayError", "PlayGame", "TWO_PLAYER_ENVS", "check_display"]

#: the two-player envs and the ``make`` keyword of their other player
TWO_PLAYER_ENVS = {"DrubbleVolley-v0": "opponent", "DrubbleDouble-v0": "partner"}
VOLLEY = "DrubbleVolley-v0"

ANGLE_RANGE_DEG = (45.0 * 0.25, 45.0 * 1.75)  # the game: (pi / 4) * (1 ± 0.75)
SPEED_RANGE = (10.0 * 0.25, 10.0 * 1.75)  # the game: 10 m/s * (1 ± 0.75)
SWEEP_RATE = 3.0  # rad of sweep phase per second of game time, as the game
DIFFICULTY_KEYS = {"1": "easy", "2": "hard", "3": "silly"}
PANEL_HEIGHT = 96
PANEL_COLOR = (28, 32, 44)
PANEL_TEXT = (236, 238, 244)
PANEL_ACCENT = (255, 204, 0)


class NoDisplayError(RuntimeError):
    """There is no display to open the game's window on."""


def check_display() -> None:
    """Raise :class:`NoDisplayError` when no window can be opened.

    On Linux a window needs ``DISPLAY`` (X11) or ``WAYLAND_DISPLAY``; SDL's ``dummy`` or
    ``offscreen`` video driver (``SDL_VIDEODRIVER``) runs without one, drawing into memory.
    """
    if os.environ.get("SDL_VIDEODRIVER", "").lower() in ("dummy", "offscreen"):
        return
    if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise NoDisplayError(
            "no display to open the dRuBbLe window on (neither DISPLAY nor WAYLAND_DISPLAY "
            "is set). Run it on a desktop session, or set SDL_VIDEODRIVER=dummy to run "
            "the game loop without a window.")


def _check_other_player(env_id: str, level: str | None, opponent: Any, two_players: bool,
                        record: str | None) -> None:
    """Refuse (``ValueError``) the other-player arguments an env or each other do not allow."""
    if env_id not in TWO_PLAYER_ENVS and (level is not None or opponent is not None
                                          or two_players):
        raise ValueError(f"level, opponent and two_players are for the two-player envs "
                         f"{sorted(TWO_PLAYER_ENVS)}, not {env_id!r}")
    if level is not None:
        from ..controllers.volley_ai import VOLLEY_LEVELS

        if env_id != VOLLEY:
            raise ValueError(f"level is the {VOLLEY} computer's; {env_id!r} has one computer "
                             f"partner")
        if level not in VOLLEY_LEVELS:
            raise ValueError(f"level must be one of {sorted(VOLLEY_LEVELS)}, got {level!r}")
    if sum((level is not None, opponent is not None, bool(two_players))) > 1:
        raise ValueError("give one other player: level, opponent or two_players")
    if two_players and record is not None:
        raise ValueError("record plays one person's games; not with two_players")


def _instance_id(joystick: Any) -> int | None:
    get = getattr(joystick, "get_instance_id", None)
    return get() if callable(get) else None


def _sweep(phase: float, low: float, high: float) -> float:
    mid, half = 0.5 * (low + high), 0.5 * (high - low)
    return mid + half * math.sin(phase)


class PlayGame:
    """A human game of a dRuBbLe env.

    Args:
        env_id: a registered env id (``"DrubbleJuggle-v0"``, ``"Drubble-v0"``, ...).
        difficulty: for envs with a ``difficulty`` keyword; ``None``: the env's default.
        seed: the first game's seed (game ``k`` uses ``seed + k``); ``None``: random.
        record: a Minari dataset id; the games played are recorded and saved as that
            dataset when the game quits (``minari`` must be installed; the id must be new).
        scores_path: the high-score file; ``None``: ``high_scores.json`` in the user data
            directory.
        fps: frames per second (``None``: the env's ``render_fps``; ``0``: unlimited).
        level: ``DrubbleVolley-v0``: the computer player's level (``"easy"``, ``"normal"``,
            ``"hard"``; ``None``: its default).
        opponent: two-player envs: a trained agent as the other player: ``"agent"`` (the
            env's shipped one), a run folder, a model ``.zip`` or a portable ``.npz``.
        two_players: two-player envs: a second person plays player 1 on the same keyboard.
    """

    def __init__(self, env_id: str = "DrubbleJuggle-v0", *, difficulty: str | None = None,
                 seed: int | None = None, record: str | None = None,
                 scores_path: str | os.PathLike[str] | None = None,
                 fps: float | None = None, level: str | None = None,
                 opponent: str | os.PathLike[str] | None = None,
                 two_players: bool = False) -> None:
        import drubble_gym  # noqa: F401  (registers the env ids)

        known = sorted(k for k, spec in gym.registry.items()
                       if str(spec.entry_point).startswith("drubble_gym"))
        if env_id not in known:
            raise ValueError(f"unknown env id {env_id!r}; dRuBbLe envs: {known}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)
                                 or seed < 0):
            raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
        if fps is not None and not (math.isfinite(fps) and fps >= 0):
            raise ValueError(f"fps must be >= 0 or None, got {fps!r}")
        _check_other_player(env_id, level, opponent, two_players, record)
        self.env_id = env_id
        self.level = level
        self.opponent = None if opponent is None else os.fspath(opponent)
        self.two_players = bool(two_players)
        self.difficulty = difficulty
        self.seed = secrets.randbits(31) if seed is None else seed
        self.record = record
        self.scores = HighScores(scores_path)
        self._fps = fps
        self.games_played = 0
        self.last_result: dict[str, Any] | None = None
        self.message = ""
        self.quit = False
        self.paused = False
        self.pressed: set[int] = set()
        self._collector: Any = None
        self._pygame: Any = None
        self._screen: Any = None
        self._font: Any = None
        self._joystick: Any = None
        self._second_joystick: Any = None
        if record is not None:
            self._check_new_dataset(record)
        self._make_env()

    # ------------------------------------------------------------------ env
    def _make_env(self) -> None:
        kwargs: dict[str, Any] = {"render_mode": "rgb_array"}
        if self.difficulty is not None:
            kwargs["difficulty"] = self.difficulty
        if self.env_id in TWO_PLAYER_ENVS:
            kwargs[TWO_PLAYER_ENVS[self.env_id]] = self._other_player()
        env = gym.make(self.env_id, **kwargs)
        self.has_throw = isinstance(env.unwrapped, DrubbleJuggleEnv)
        if self.record is not None:
            self._collector = EpisodeRecorder(env)
            env = self._collector
        self.env = env
        fps = self._fps if self._fps is not None else env.metadata.get("render_fps", 50)
        self.fps = float(fps)
        task = env.unwrapped.task
        self.game_dt = float(task.game_dt if hasattr(task, "game_dt") else task.dt)
        self.new_game()

    def _other_player(self) -> Any:
        """The two-player env's other player: None (a person), an agent's path, the
        computer at ``level``, or the env's default computer."""
        if self.two_players:
            return None
        if self.opponent is not None:
            return self.opponent
        if self.level is not None:
            from ..controllers.volley_ai import VolleyAIController

            return VolleyAIController(level=self.level, difficulty=self.difficulty)
        return "game_ai"

    @property
    def other_player(self) -> str | None:
        """Who player 1 is, in words (None in the one-player envs)."""
        if self.env_id not in TWO_PLAYER_ENVS:
            return None
        if self.two_players:
            return "two players"
        if self.opponent == "agent":
            return "shipped agent"
        if self.opponent is not None:
            return f"agent {os.path.basename(self.opponent.rstrip(os.sep))}"
        if self.env_id == VOLLEY:
            from ..controllers.volley_ai import DEFAULT_LEVEL

            return f"computer {self.level or DEFAULT_LEVEL}"
        return "computer"

    @staticmethod
    def _check_new_dataset(dataset_id: str) -> None:
        try:
            import minari
        except ImportError as e:
            raise ValueError('--record needs minari: pip install "drubble-gym[datasets]"') from e
        if dataset_id in minari.list_local_datasets():
            raise ValueError(f"the Minari dataset {dataset_id!r} already exists; choose another "
                             f"id or delete it (`minari delete {dataset_id}`)")

    @property
    def table_name(self) -> str:
        """The high-score table of this env and difficulty."""
        difficulty = getattr(self.env.unwrapped.task, "difficulty", None)
        name = self.env_id if difficulty is None else f"{self.env_id}/{difficulty}"
        other = self.other_player
        if other is None:
            return name
        return f"{name}/{'vs' if self.env_id == VOLLEY else 'with'} {other}"

    @property
    def episode_seed(self) -> int:
        return self.seed + self.games_played

    def new_game(self) -> None:
        """Start a game (aim, or ready) from this game's seed."""
        self.phase = "angle" if self.has_throw else "ready"
        self.sweep = 0.0
        self.angle = _sweep(0.0, *ANGLE_RANGE_DEG)
        self.speed = _sweep(0.0, *SPEED_RANGE)
        self.total_reward = 0.0
        self.steps = 0
        self.info: dict[str, Any] = {}
        self.obs, _ = self.env.reset(seed=self.episode_seed, options=self._aim_options())

    def _aim_options(self) -> dict[str, Any] | None:
        return {"throw": (self.angle, self.speed)} if self.has_throw else None

    def _throw(self, seeded: bool) -> None:
        options = None if seeded else self._aim_options()
        self.obs, _ = self.env.reset(seed=self.episode_seed, options=options)
        self.phase = "playing"

    def _finish(self) -> None:
        info = self.info
        if self.env_id == VOLLEY:
            points = [int(v) for v in info.get("score", (0, 0))]
            score = points[0] - points[1]
            won = "player 0" if score > 0 else "player 1" if score < 0 else "nobody"
            details = {"points": points, "won": won}
        elif "bounces" in info:
            score = float(info.get("score", 0))
            details = {"bounces": int(info.get("bounces", 0)),
                       "distance": round(float(info.get("distance", 0.0)), 2),
                       "max_height": round(float(info.get("max_height", 0.0)), 2)}
        else:
            score = round(self.total_reward, 2)
            details = {}
        details.update(seed=self.episode_seed, steps=self.steps,
                       end=info.get("termination", "time up"))
        if self.other_player is not None:
            details["other_player"] = self.other_player
        rank = self.scores.add(self.table_name, score, **details)
        self.last_result = {"score": score, "rank": rank, **details}
        head = (f"{details['points'][0]} : {details['points'][1]}, {details['won']} wins"
                if self.env_id == VOLLEY else f"score {score:g}")
        self.message = head + (f"  -  #{rank + 1} in the high scores!" if rank is not None
                               else "")
        self.phase = "over"
        self.games_played += 1

    # ------------------------------------------------------------------ input
    def action(self) -> np.ndarray:
        """The action of the keys held down plus the gamepad's sticks, clipped."""
        a = keyboard.action_from_keys(self.pressed)
        if self._joystick is not None:
            a = a + keyboard.read_joystick(self._joystick)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def actions(self) -> tuple[np.ndarray, np.ndarray]:
        """Two people's actions: each one's key set plus its gamepad (the first pad player
        0's, the second player 1's), clipped; in Volley player 1's in its mirrored frame
        (run and tilt negated), so that every key acts in the world's direction."""
        out = []
        for axes, pad in zip(keyboard.TWO_PLAYER_AXES, (self._joystick, self._second_joystick)):
            a = keyboard.action_from_keys(self.pressed, axes)
            if pad is not None:
                a = a + keyboard.read_joystick(pad)
            out.append(np.clip(a, -1.0, 1.0).astype(np.float32))
        if self.env_id == VOLLEY:
            out[1][[0, 3]] *= -1.0
        return out[0], out[1]

    def _press_action_button(self) -> None:
        if self.phase == "angle":
            self.phase = "speed"
        elif self.phase == "speed":
            self._throw(seeded=False)
        elif self.phase == "ready":
            self.phase = "playing"
        elif self.phase == "over":
            self.new_game()

    def handle_event(self, event: Any) -> None:
        """Apply one pygame event to the game."""
        pygame = self._pygame
        if event.type == pygame.QUIT:
            self.quit = True
        elif event.type == pygame.KEYDOWN:
            self.pressed.add(event.key)
            name = pygame.key.name(event.key)
            if name in ("q",):
                self.quit = True
            elif name in ("p", "escape"):
                self.paused = not self.paused
            elif name == "r":
                self.paused = False
                self.new_game()
            elif name == "space" and not self.paused:
                self._press_action_button()
            elif name in ("return", "enter") and self.phase in ("angle", "speed"):
                self._throw(seeded=True)
            elif name in DIFFICULTY_KEYS and self.phase in ("angle", "speed", "ready", "over"):
                self._set_difficulty(DIFFICULTY_KEYS[name])
        elif event.type == pygame.KEYUP:
            self.pressed.discard(event.key)
        elif event.type == pygame.JOYDEVICEADDED:
            self._add_joystick(pygame.joystick.Joystick(event.device_index))
        elif event.type == pygame.JOYDEVICEREMOVED:
            self._remove_joystick(getattr(event, "instance_id", None))
        elif event.type == pygame.JOYBUTTONDOWN:
            if event.button == 0 and not self.paused:
                self._press_action_button()
            elif event.button in (6, 7):  # back / start
                self.paused = not self.paused

    def _add_joystick(self, joystick: Any) -> None:
        if self._joystick is None:
            self._joystick = joystick
        elif self._second_joystick is None and self.two_players:
            self._second_joystick = joystick

    def _remove_joystick(self, instance_id: int | None) -> None:
        """Forget the pad removed (all pads when the event does not say which)."""
        for name in ("_joystick", "_second_joystick"):
            pad = getattr(self, name)
            if pad is not None and (instance_id is None or _instance_id(pad) == instance_id):
                setattr(self, name, None)

    def _set_difficulty(self, difficulty: str) -> None:
        if not self.has_throw or difficulty == getattr(self.env.unwrapped.task,
                                                       "difficulty", None):
            return
        if self.record is not None:
            self.message = "the difficulty is fixed while recording (one env per dataset)"
            return
        self.env.close()
        self.difficulty = difficulty
        self._make_env()
        self.message = f"difficulty: {difficulty}"

    # ------------------------------------------------------------------ frame
    def update(self) -> None:
        """Advance the game by one frame (no drawing)."""
        if self.paused or self.quit:
            return
        if self.phase in ("angle", "speed"):
            self.sweep += SWEEP_RATE * self.game_dt
            if self.phase == "angle":
                self.angle = _sweep(self.sweep, *ANGLE_RANGE_DEG)
            else:
                self.speed = _sweep(self.sweep, *SPEED_RANGE)
            self.obs, _ = self.env.reset(seed=self.episode_seed, options=self._aim_options())
        elif self.phase == "playing":
            if self.two_players:
                step = self.env.unwrapped.step_both(*self.actions())
            else:
                step = self.env.step(self.action())
            self.obs, reward, terminated, truncated, self.info = step
            self.total_reward += float(reward)
            self.steps += 1
            if terminated or truncated:
                self._finish()

    def _status_lines(self) -> list[str]:
        best = self.scores.best(self.table_name)
        best_text = f"best {best:g}" if best is not None else "no high score yet"
        head = f"{self.table_name}   game {self.games_played + 1}   {best_text}"
        if self.paused:
            state = "PAUSED - P / Esc to resume, R to restart, Q to quit"
        elif self.phase == "angle":
            state = (f"throw angle {self.angle:4.1f} deg - Space sets it "
                     "(Enter: seeded throw; 1/2/3: easy/hard/silly)")
        elif self.phase == "speed":
            state = (f"angle {self.angle:4.1f} deg   throw speed {self.speed:4.1f} m/s - "
                     "Space throws (Enter: seeded throw)")
        elif self.phase == "ready":
            state = "Space starts - bring the seat to the target and hold it"
        elif self.phase == "over":
            state = f"GAME OVER: {self.message} - Space plays again, Q quits"
        else:
            state = self._playing_line() + "   P pause   R restart   Q quit"
        return [head, state]

    def _playing_line(self) -> str:
        info = self.info
        if self.env_id == VOLLEY:
            p0, p1 = info.get("score", (0, 0))
            server = info.get("server", self.env.unwrapped._batch.records["server"][0])
            if self.two_players:
                return f"player 0  {p0} : {p1}  player 1   serve: player {server}"
            return f"you {p0} : {p1} {self.other_player}   serve: player {server}"
        if self.has_throw or "bounces" in info:
            return f"bounces {info.get('bounces', 0)}   score {info.get('score', 0)}"
        return f"return {self.total_reward:7.2f}"

    def draw(self) -> None:
        """Draw the current frame into the window."""
        pygame = self._pygame
        frame = self.env.render()
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self._screen.blit(surface, (0, 0))
        top = frame.shape[0]
        width = frame.shape[1]
        pygame.draw.rect(self._screen, PANEL_COLOR, (0, top, width, PANEL_HEIGHT))
        for i, line in enumerate(self._status_lines()):
            color = PANEL_ACCENT if i == 1 else PANEL_TEXT
            self._screen.blit(self._font.render(line, True, color), (10, top + 6 + 20 * i))
        legend = keyboard.two_player_legend() if self.two_players else keyboard.controls_legend()
        for i, line in enumerate(legend):
            x = 10 + (i % 2) * (width // 2)
            y = top + 50 + 20 * (i // 2)
            self._screen.blit(self._font.render(line, True, PANEL_TEXT), (x, y))
        pygame.display.flip()

    def open_window(self) -> None:
        """Open the window (pygame display) and the gamepad, if one is connected."""
        check_display()
        from .keyboard import _pygame

        pygame = _pygame()
        self._pygame = pygame
        frame = self.env.render()
        try:
            pygame.display.init()
            self._screen = pygame.display.set_mode(
                (frame.shape[1], frame.shape[0] + PANEL_HEIGHT))
        except pygame.error as e:
            raise NoDisplayError(f"cannot open the dRuBbLe window: {e}") from e
        pygame.display.set_caption(f"dRuBbLe - {self.env_id}")
        pygame.font.init()
        self._font = pygame.font.SysFont("dejavusans,freesans,arial", 17)
        pygame.joystick.init()
        for i in range(min(2, pygame.joystick.get_count())):
            self._add_joystick(pygame.joystick.Joystick(i))
        self._clock = pygame.time.Clock()

    def run(self, max_frames: int | None = None,
            script: Callable[[int], Iterable[Any]] | None = None, close: bool = True) -> None:
        """Play until the player quits (or for ``max_frames`` frames), then :meth:`close`
        (unless ``close=False``, e.g. to :meth:`save_screenshot` the last frame).

        ``script(frame)`` (for tests and demos) returns pygame events that are posted to the
        event queue before frame ``frame`` reads it.
        """
        if self._screen is None:
            self.open_window()
        pygame = self._pygame
        frame_index = 0
        completed = False
        try:
            while not self.quit and (max_frames is None or frame_index < max_frames):
                if script is not None:
                    for event in script(frame_index):
                        pygame.event.post(event)
                for event in pygame.event.get():
                    self.handle_event(event)
                self.update()
                self.draw()
                if self.fps > 0:
                    self._clock.tick(self.fps)
                frame_index += 1
            completed = True
        finally:
            if close or not completed:
                self.close()

    def save_screenshot(self, path: str | os.PathLike[str]) -> None:
        """Save the window's current frame as an image (PNG by the file name)."""
        if self._screen is None:
            raise RuntimeError("the window is not open (run(..., close=False) keeps it)")
        self._pygame.image.save(self._screen, os.fspath(path))

    def close(self) -> None:
        """Save the recording (if any), close the env and the window."""
        if self._collector is not None:
            self._save_recording()
            self._collector = None
        self.env.close()
        if self._pygame is not None and self._screen is not None:
            self._pygame.display.quit()
            self._screen = None

    def _save_recording(self) -> None:
        recorder = self._collector
        recorder.end_episode()
        if recorder.num_episodes == 0:
            print(f"nothing recorded: no game was played, dataset {self.record!r} not created",
                  file=sys.stderr)
            return
        from drubble_gym import __version__

        played = recorder.num_episodes
        recorder.save(
            self.record,
            algorithm_name="human",
            author="drubble-gym player",
            author_email="n/a",
            code_permalink=f"drubble-gym {__version__}: python -m drubble_gym.play",
            description=(f"Human games of {self.table_name} played with the keyboard / "
                         "gamepad (python -m drubble_gym.play --record). An episode "
                         "interrupted by a restart or by quitting is marked truncated."),
        )
        print(f"recorded {played} game(s) as the Minari dataset {self.record!r}",
              file=sys.stderr)
