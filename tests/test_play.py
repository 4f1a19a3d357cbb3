"""The human play loop (headless, SDL's dummy video driver), its controls and high scores."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
pygame = pytest.importorskip("pygame")
pytest.importorskip("platformdirs")

import gymnasium as gym  # noqa: E402

import drubble_gym  # noqa: E402, F401
from drubble_gym.play import (  # noqa: E402
    HighScores,
    NoDisplayError,
    PlayGame,
    action_from_keys,
    action_from_sticks,
    check_display,
    default_scores_path,
    keys_to_action,
)
from drubble_gym.play.__main__ import main  # noqa: E402


def key(kind: int, code: int) -> pygame.event.Event:
    return pygame.event.Event(kind, key=code)


def test_keys_map_to_the_four_axes_as_the_game():
    assert np.array_equal(action_from_keys([pygame.K_RIGHT]), [1, 0, 0, 0])
    assert np.array_equal(action_from_keys([pygame.K_LEFT]), [-1, 0, 0, 0])
    assert np.array_equal(action_from_keys([pygame.K_UP]), [0, 1, 0, 0])
    assert np.array_equal(action_from_keys([pygame.K_DOWN]), [0, -1, 0, 0])
    assert np.array_equal(action_from_keys([pygame.K_w]), [0, 0, 1, 0])
    assert np.array_equal(action_from_keys([pygame.K_s]), [0, 0, -1, 0])
    assert np.array_equal(action_from_keys([pygame.K_a]), [0, 0, 0, 1])
    assert np.array_equal(action_from_keys([pygame.K_d]), [0, 0, 0, -1])
    both = action_from_keys([pygame.K_LEFT, pygame.K_RIGHT, pygame.K_w, pygame.K_d])
    assert np.array_equal(both, [0, 0, 1, -1])
    assert np.array_equal(action_from_keys([pygame.K_x, pygame.K_SPACE]), np.zeros(4))
    assert action_from_keys([]).dtype == np.float32


def test_keys_to_action_covers_every_combination_and_the_envs_provide_it():
    table = keys_to_action()
    assert len(table) == 2 ** 8 - 1
    assert all(k == tuple(sorted(k)) for k in table)
    combo = tuple(sorted((pygame.K_UP, pygame.K_a)))
    assert np.array_equal(table[combo], [0, 1, 0, 1])
    for env_id in ("Drubble-v0", "DrubbleJuggle-v0"):
        env = gym.make(env_id)
        got = env.unwrapped.get_keys_to_action()
        assert got.keys() == table.keys()
        assert all(np.array_equal(got[k], table[k]) for k in table)
        for action in got.values():
            assert env.action_space.contains(action)


def test_sticks_as_the_games_virtual_sticks():
    # left stick right and up: run right, push up; right stick up and right: extend, tilt right
    a = action_from_sticks((0.5, -1.0), (1.0, -0.3))
    assert np.allclose(a, [0.5, 1.0, 0.3, -1.0])
    assert np.array_equal(action_from_sticks((0.05, -0.05), (0.0, 0.1)), np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        action_from_sticks((np.nan, 0.0), (0.0, 0.0))


def test_high_scores_written_and_read_back(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    path = default_scores_path()
    assert path.is_relative_to(tmp_path / "data")
    assert "site-packages" not in str(path) and not path.is_relative_to(
        os.path.dirname(drubble_gym.__file__))
    scores = HighScores()
    assert scores.best("DrubbleJuggle-v0/hard") is None
    assert scores.add("DrubbleJuggle-v0/hard", 120, bounces=3) == 0
    assert scores.add("DrubbleJuggle-v0/hard", 50, bounces=1) == 1
    assert scores.add("DrubbleJuggle-v0/hard", 900, bounces=9) == 0
    again = HighScores()
    assert [e["score"] for e in again.table("DrubbleJuggle-v0/hard")] == [900, 120, 50]
    assert again.table("DrubbleJuggle-v0/hard")[1]["bounces"] == 3
    assert json.loads(path.read_text())["DrubbleJuggle-v0/hard"][0]["bounces"] == 9
    for _ in range(12):
        again.add("Drubble-v0", 1.0)
    assert len(again.table("Drubble-v0")) == 10
    assert again.add("Drubble-v0", 0.5) is None
    with pytest.raises(ValueError, match="finite"):
        again.add("Drubble-v0", float("nan"))
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a high-score file"):
        HighScores()


# The throw of seed 0 set by Space at frames 8 (angle 60.6 deg) and 46 (speed 12.8 m/s)
# comes down ahead of the standing player: running right for the first 40 steps of the
# game (0.8 s) puts the seat under it.
ANGLE_FRAME, SPEED_FRAME, RUN_STEPS = 8, 46, 40


def juggle_script(run: bool):
    def script(frame: int) -> list:
        events = []
        if frame in (ANGLE_FRAME, SPEED_FRAME):
            events.append(key(pygame.KEYDOWN, pygame.K_SPACE))
            events.append(key(pygame.KEYUP, pygame.K_SPACE))
        if run and frame == SPEED_FRAME:
            events.append(key(pygame.KEYDOWN, pygame.K_RIGHT))
        if run and frame == SPEED_FRAME + RUN_STEPS:
            events.append(key(pygame.KEYUP, pygame.K_RIGHT))
        return events
    return script


@pytest.mark.parametrize("run", [True, False])
def test_play_loop_headless_scores_a_bounce_with_the_keys(tmp_path, run):
    scores = tmp_path / "scores.json"
    game = PlayGame("DrubbleJuggle-v0", seed=0, scores_path=scores, fps=0)
    game.run(max_frames=260, script=juggle_script(run))
    assert game.games_played == 1 and game.phase == "over"
    assert game.last_result["seed"] == 0
    assert abs(game.angle - 60.585) < 0.01 and abs(game.speed - 12.79) < 0.01
    bounces = game.last_result["bounces"]
    assert bounces == (1 if run else 0)
    table = HighScores(scores).table("DrubbleJuggle-v0/hard")
    assert len(table) == 1 and table[0]["bounces"] == bounces


def test_pause_restart_and_drubble_v0(tmp_path):
    game = PlayGame("Drubble-v0", seed=3, scores_path=tmp_path / "s.json", fps=0)
    events = {0: [key(pygame.KEYDOWN, pygame.K_SPACE)],
              10: [key(pygame.KEYDOWN, pygame.K_p)],
              30: [key(pygame.KEYDOWN, pygame.K_p)],
              40: [key(pygame.KEYDOWN, pygame.K_r)]}
    game.run(max_frames=45, script=lambda f: events.get(f, []))
    # 10 steps before the pause, none during it, 10 after, then restarted: 5 steps of the
    # restarted game's ready phase take no step
    assert game.phase == "ready" and game.steps == 0 and game.games_played == 0
    game = PlayGame("Drubble-v0", seed=3, scores_path=tmp_path / "s.json", fps=0)
    events = {0: [key(pygame.KEYDOWN, pygame.K_SPACE)], 5: [key(pygame.KEYDOWN, pygame.K_p)]}
    game.run(max_frames=50, script=lambda f: events.get(f, []))
    assert game.paused and game.steps == 5


def test_difficulty_keys_switch_the_env(tmp_path):
    game = PlayGame("DrubbleJuggle-v0", seed=1, scores_path=tmp_path / "s.json", fps=0)
    events = {2: [key(pygame.KEYDOWN, pygame.K_1)], 4: [key(pygame.KEYDOWN, pygame.K_q)]}
    game.run(max_frames=20, script=lambda f: events.get(f, []))
    assert game.quit and game.table_name == "DrubbleJuggle-v0/easy"


def test_refuses_without_a_display(monkeypatch, capsys):
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(NoDisplayError, match="no display"):
        check_display()
    assert main(["--env", "Drubble-v0"]) == 2
    assert "no display" in capsys.readouterr().err


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="unknown env id"):
        PlayGame("CartPole-v1")
    with pytest.raises(ValueError, match="seed"):
        PlayGame("Drubble-v0", seed=-1)


def test_gymnasium_play_runs_with_the_envs_keymap():
    from gymnasium.utils.play import play

    env = gym.make("DrubbleJuggle-v0", render_mode="rgb_array")
    pygame.init()
    pygame.event.post(pygame.event.Event(pygame.QUIT))
    play(env, fps=0, noop=np.zeros(4, dtype=np.float32), seed=0)


class FakeJoystick:
    def __init__(self, axes):
        self.axes = axes

    def get_numaxes(self):
        return len(self.axes)

    def get_axis(self, i):
        return self.axes[i]


def test_gamepad_sticks_read_from_the_joystick():
    from drubble_gym.play.keyboard import read_joystick

    # 4 axes: left (0, 1), right (2, 3); 6 axes (SDL game controller): right is (3, 4)
    assert np.allclose(read_joystick(FakeJoystick([1.0, 0.0, 0.0, -0.5])), [1, 0, 0.5, 0])
    six = FakeJoystick([0.0, 0.5, 0.9, -1.0, 0.0, 0.9])
    assert np.allclose(read_joystick(six), [0, -0.5, 0, 1.0])
    assert np.array_equal(read_joystick(FakeJoystick([0.3])), np.zeros(4))


def test_record_the_human_games_as_a_minari_dataset(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari")
    pytest.importorskip("h5py")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    dataset_id = "drubble/DrubbleJuggle-v0/human-test-v0"
    game = PlayGame("DrubbleJuggle-v0", seed=0, scores_path=tmp_path / "s.json", fps=0,
                    record=dataset_id)
    game.run(max_frames=260, script=juggle_script(run=True), close=False)
    game.save_screenshot(tmp_path / "shot.png")
    assert (tmp_path / "shot.png").stat().st_size > 1000
    game.close()
    data = minari.load_dataset(dataset_id)
    assert data.total_episodes == 1 and data.storage.metadata["algorithm_name"] == "human"
    episode = next(data.iterate_episodes())
    assert episode.terminations[-1] and float(np.sum(episode.rewards)) == 1.0
    assert np.array_equal(episode.actions[0], [1, 0, 0, 0])
    assert np.array_equal(episode.actions[RUN_STEPS], np.zeros(4))
    meta = next(iter(data.storage.get_episode_metadata([0])))
    env = data.recover_environment()
    obs, _ = env.reset(seed=int(meta["seed"]), options=meta["options"])
    for action in episode.actions:
        obs, *_ = env.step(action)
    assert np.array_equal(obs, episode.observations[-1])
    with pytest.raises(ValueError, match="already exists"):
        PlayGame("DrubbleJuggle-v0", record=dataset_id, scores_path=tmp_path / "s.json")


# ---------------------------------------------------------------- the two-player envs
def test_two_key_sets_one_per_player_in_the_worlds_directions(tmp_path):
    from drubble_gym.play.keyboard import TWO_PLAYER_AXES, control_keys

    left, right = TWO_PLAYER_AXES
    codes = [set(control_keys(a)) for a in TWO_PLAYER_AXES]
    assert not codes[0] & codes[1] and len(codes[0]) == len(codes[1]) == 8
    commands = {pygame.K_q, pygame.K_p, pygame.K_r, pygame.K_SPACE, pygame.K_1, pygame.K_2,
                pygame.K_3, pygame.K_ESCAPE, pygame.K_RETURN}
    assert not (codes[0] | codes[1]) & commands  # no control key is a command key
    assert np.array_equal(action_from_keys([pygame.K_d, pygame.K_RIGHT], left), [1, 0, 0, 0])
    assert np.array_equal(action_from_keys([pygame.K_d, pygame.K_j], right), [0, 0, 0, 1])
    game = PlayGame("DrubbleVolley-v0", seed=0, two_players=True, fps=0,
                    scores_path=tmp_path / "s.json")
    game.pressed = {pygame.K_d, pygame.K_RIGHT, pygame.K_j, pygame.K_i}
    a0, a1 = game.actions()  # player 1 acts in its mirrored frame: run and tilt negated
    assert np.array_equal(a0, [1, 0, 0, 0]) and np.array_equal(a1, [-1, 0, 1, -1])
    double = PlayGame("DrubbleDouble-v0", seed=0, two_players=True, fps=0,
                      scores_path=tmp_path / "s.json")
    double.pressed = {pygame.K_RIGHT}
    assert np.array_equal(double.actions()[1], [1, 0, 0, 0])  # Double is not mirrored


def _until_over(game, frames, options=None):
    """Space starts; the game is played (nobody pressing a key) until it is over.
    ``options`` restart the env's game from a reset with them (a match near its end)."""
    if options is not None:
        game.obs, _ = game.env.reset(seed=game.episode_seed, options=options)

    def script(frame):
        if frame == 0:
            return [key(pygame.KEYDOWN, pygame.K_SPACE)]
        return [pygame.event.Event(pygame.QUIT)] if game.phase == "over" else []

    game.run(max_frames=frames, script=script, close=False)


def test_volley_against_the_computer_at_a_level_keeps_the_match(tmp_path):
    scores = tmp_path / "scores.json"
    game = PlayGame("DrubbleVolley-v0", seed=4, level="hard", scores_path=scores, fps=0)
    assert game.env.unwrapped.partner.level == "hard"
    assert game.table_name == "DrubbleVolley-v0/hard/vs computer hard"
    _until_over(game, 3000, {"score": [0, 4]})  # a person who does nothing loses the point
    assert game.phase == "over" and game.last_result["points"] == [0, 5]
    assert game.last_result["won"] == "player 1" and game.last_result["score"] == -5
    table = HighScores(scores).table(game.table_name)
    assert len(table) == 1 and table[0]["other_player"] == "computer hard"
    line = game._status_lines()[1]
    assert "0 : 5, player 1 wins" in line
    game.save_screenshot(tmp_path / "volley.png")
    assert (tmp_path / "volley.png").stat().st_size > 1000
    game.close()


def test_two_people_play_volley_and_double_headless(tmp_path):
    game = PlayGame("DrubbleVolley-v0", seed=2, two_players=True, scores_path=tmp_path / "s",
                    fps=0)
    assert game.env.unwrapped.partner is None and game.other_player == "two players"
    events = {0: [key(pygame.KEYDOWN, pygame.K_SPACE)], 1: [key(pygame.KEYDOWN, pygame.K_a)]}
    game.run(max_frames=60, script=lambda f: events.get(f, []), close=False)
    assert game.phase == "playing" and game.env.unwrapped.state[0] < -12.6  # ran left
    assert "serve: player" in game._status_lines()[1]
    game.close()
    double = PlayGame("DrubbleDouble-v0", seed=2, two_players=True,
                      scores_path=tmp_path / "s", fps=0)
    _until_over(double, 3000)
    assert double.phase == "over" and double.last_result["other_player"] == "two players"
    assert HighScores(tmp_path / "s").table("DrubbleDouble-v0/hard/with two players")
    double.close()


def test_two_player_arguments_are_checked(tmp_path):
    with pytest.raises(ValueError, match="two-player envs"):
        PlayGame("DrubbleJuggle-v0", level="hard")
    with pytest.raises(ValueError, match="level is the DrubbleVolley-v0 computer's"):
        PlayGame("DrubbleDouble-v0", level="hard")
    with pytest.raises(ValueError, match="level must be one of"):
        PlayGame("DrubbleVolley-v0", level="expert")
    with pytest.raises(ValueError, match="one other player"):
        PlayGame("DrubbleVolley-v0", level="hard", two_players=True)
    with pytest.raises(ValueError, match="no such name or path"):
        PlayGame("DrubbleVolley-v0", opponent="no/such/run", scores_path=tmp_path / "s")
    with pytest.raises(SystemExit):  # argparse: one of --level, --opponent, --two-players
        main(["--env", "DrubbleVolley-v0", "--level", "hard", "--two-players"])
    assert main(["--env", "DrubbleDouble-v0", "--level", "hard"]) == 2


def test_second_gamepad_plays_player_1(tmp_path):
    game = PlayGame("DrubbleVolley-v0", seed=0, two_players=True, fps=0,
                    scores_path=tmp_path / "s.json")
    game._add_joystick(FakeJoystick([1.0, 0.0, 0.0, 0.0]))
    game._add_joystick(FakeJoystick([0.0, -1.0, 0.0, 0.0]))
    a0, a1 = game.actions()
    assert np.array_equal(a0, [1, 0, 0, 0]) and np.array_equal(a1, [0, 1, 0, 0])
    game._remove_joystick(None)
    assert game._joystick is None and game._second_joystick is None


def test_volley_against_a_trained_agent_run_folder(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    from drubble_gym.controllers import PolicyController

    run = tmp_path / "my_run"
    run.mkdir()
    env = gym.make("DrubbleVolley-v0")
    sb3.PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0).save(run / "model.zip")
    game = PlayGame("DrubbleVolley-v0", seed=1, opponent=run, scores_path=tmp_path / "s",
                    fps=0)
    assert isinstance(game.env.unwrapped.partner, PolicyController)
    assert game.other_player == "agent my_run"
    events = {0: [key(pygame.KEYDOWN, pygame.K_SPACE)]}
    game.run(max_frames=30, script=lambda f: events.get(f, []))
    assert game.steps == 30 and game.table_name.endswith("/vs agent my_run")
