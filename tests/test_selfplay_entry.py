"""The self-play envs' default entry (train/selfplay/entry.py): stages, then selection."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from train.selfplay import entry  # noqa: E402

TINY = """
DrubbleVolley-v0:
  max_training_minutes: 5
  stages:
    clone: {timesteps: 0, n_envs: 2, points_to_win: 1, normalize: true, net_arch: [16, 16],
            warm_start: computer, bc_samples: 200, dagger_rounds: 1, bc_epochs: 1,
            bc_eval_serves: 0}
    selfplay: {warm_start: clone, net_arch: [16, 16], normalize: true, points_to_win: 1,
               timesteps: 64, n_envs: 2, n_steps: 32, batch_size: 64, join_every: 1}
  select: {serves: 1, every: 1, first_seed: 1000}
"""


def test_the_entry_runs_its_stages_and_keeps_the_best(tmp_path):
    path = tmp_path / "selfplay.yml"
    path.write_text(TINY)
    last = entry.run_entry("DrubbleVolley-v0", tmp_path / "runs", seed=0, path=path,
                           report_games=4, league_games=1)
    assert last == tmp_path / "runs" / "selfplay"
    assert (tmp_path / "runs" / "clone" / "model.zip").is_file()
    for name in ("model.zip", "best_model.zip", "best.json", "policy.npz", "best_policy.npz",
                 "games.md", "games_elo.png"):
        assert (last / name).is_file(), name
    import json

    run = json.loads((last / "run.json").read_text())
    assert 0 < run["max_minutes"] <= 5  # the stage's share of the entry's budget
    assert run["warm_start"]["from"] == str(tmp_path / "runs" / "clone")
    # the whole-game report of the kept policy, with the clone and a snapshot in its league
    games = json.loads((last / "games.json").read_text())
    assert games["which"] == "best" and games["games"] == 4
    assert games["against"]["computer (hard)"]["games"] == 4
    assert {"policy", "clone (warm start)", "snapshot 0"} <= set(games["elo"])
    assert "| clone (warm start) |" in (last / "games.md").read_text()


def test_a_bad_entry_is_refused_by_name(tmp_path):
    path = tmp_path / "e.yml"
    path.write_text("DrubbleVolley-v0:\n  stages:\n    a: {warm_start: b}\n")
    with pytest.raises(ValueError, match="starts from 'b', which is not an earlier stage"):
        entry.load_entry("DrubbleVolley-v0", path)
    path.write_text("DrubbleVolley-v0:\n  stages:\n    a: {n_env: 3}\n")
    with pytest.raises(ValueError, match=r"unknown settings \['n_env'\]"):
        entry.load_entry("DrubbleVolley-v0", path)
    with pytest.raises(ValueError, match="no self-play entry"):
        entry.load_entry("Drubble-v0", path)
    path.write_text("DrubbleVolley-v0:\n  stages: {a: {}}\n  budget: 3\n")
    with pytest.raises(ValueError, match=r"has \['budget'\]"):
        entry.load_entry("DrubbleVolley-v0", path)
    for bad in ("0", "-2", "true", "soon"):
        path.write_text("DrubbleVolley-v0:\n  stages: {a: {}}\n"
                        f"  max_training_minutes: {bad}\n")
        with pytest.raises(ValueError, match="max_training_minutes must be a positive number"):
            entry.load_entry("DrubbleVolley-v0", path)
    # the committed entries load; Volley's training has its budget of the Volley issue
    for env_id in ("DrubbleVolley-v0", "DrubbleDouble-v0"):
        stages = entry.load_entry(env_id).stages
        assert stages and all(s.env_id == env_id for s in stages.values())
    budget = entry.load_entry("DrubbleVolley-v0").max_training_minutes
    assert budget is not None and budget < 45


def test_a_stage_gets_what_is_left_of_the_budget():
    from train.selfplay.settings import SelfPlaySettings

    ppo = SelfPlaySettings(timesteps=1000, max_minutes=30.0)
    assert entry.stage_budget(ppo, None) is ppo
    assert entry.stage_budget(ppo, 12.5).max_minutes == 12.5
    assert entry.stage_budget(ppo, 40.0).max_minutes == 30.0
    assert entry.stage_budget(SelfPlaySettings(timesteps=1000), 7.0).max_minutes == 7.0
    # spent: a moment, so that the stage still writes its run; a clone-only stage is not cut
    assert 0 < entry.stage_budget(ppo, -3.0).max_minutes <= 1 / 60
    clone = SelfPlaySettings(timesteps=0)
    assert entry.stage_budget(clone, 5.0) is clone
