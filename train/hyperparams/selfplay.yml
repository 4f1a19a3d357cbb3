# The self-play entries of the two-player envs: what `python -m train --env ID`
# runs for DrubbleVolley-v0 and DrubbleDouble-v0 (train/selfplay/entry.py).
#
# An entry is a list of stages, each a self-play run in its own folder under the
# entry's --out (default runs/<env id>), with the settings of
# train/selfplay/settings.py (any field; the others keep their defaults). A stage's
# `warm_start` may name an earlier stage: it starts from that stage's policy.
# `max_training_minutes` (Volley) is the stages' shared wall-clock budget: each
# stage's max_minutes is cut to what the earlier stages left of it, so the
# training (clone and self-play together) never runs longer; the stages' own
# setup and the final save add well under a minute.
# `select` (Volley) then keeps the last stage's best policy by its points against
# the computer player on seeds the benchmark never plays (its best_model.zip).
# The entry then exports the last stage's policies and benchmarks them on seeds
# 0..99 (games.md, games.json). The results of both entries, from clean clones,
# are in the README and docs/two_player.md ("The default entry in whole games",
# "Double's default entry").
DrubbleVolley-v0:
  max_training_minutes: 43
  stages:
    clone:
      timesteps: 0
      n_envs: 32
      points_to_win: 1
      normalize: true
      net_arch: [256, 256]
      log_std_init: -2.0
      warm_start: computer
      expert_settings: {max_send_speed: 8.5}
      bc_samples: 200000
      dagger_rounds: 5
      bc_epochs: 15
      bc_eval_serves: 50
      bc_other_players: [random, zero]
    selfplay:
      warm_start: clone
      expert_settings: {max_send_speed: 8.5}
      net_arch: [256, 256]
      log_std_init: -2.0
      normalize: true
      points_to_win: 1
      timesteps: 12000000
      n_envs: 32
      n_steps: 512
      batch_size: 2048
      n_epochs: 5
      target_kl: 0.01
      join_every: 10
      computer_share: 0.5
      learning_rate: 3.0e-5
      value_warmup_updates: 10
      bc_anchor_steps: 10
      max_minutes: 30
  select: {serves: 100, every: 5, first_seed: 1000}

DrubbleDouble-v0:
  # docs/two_player.md "Double's default entry": a clone of the computer player
  # waiting 6 m ahead of the impact (lead 6.0; the game's computer player waits 2.5 m
  # ahead, and every pass of a pair travels about that far), that also played beside
  # itself, then self-play PPO from it, the computer partner's share going from 0.5
  # to 0, the actor held near that computer player by anchor steps. The computer
  # partner of training and of the benchmark stays the game's own.
  stages:
    clone:
      timesteps: 0
      n_envs: 32
      normalize: true
      net_arch: [256, 256]
      log_std_init: -2.0
      warm_start: computer
      expert_settings: {lead: 6.0}
      bc_samples: 200000
      dagger_rounds: 3
      bc_epochs: 15
      bc_other_players: [self]
    selfplay:
      warm_start: clone
      expert_settings: {lead: 6.0}
      net_arch: [256, 256]
      log_std_init: -2.0
      normalize: true
      timesteps: 6000000
      n_envs: 32
      n_steps: 256
      batch_size: 2048
      n_epochs: 5
      target_kl: 0.01
      join_every: 10
      computer_share: 0.5
      computer_share_end: 0.0
      learning_rate: 3.0e-5
      value_warmup_updates: 10
      bc_anchor_steps: 5
      max_minutes: 25
