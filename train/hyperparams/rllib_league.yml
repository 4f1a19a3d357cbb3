# League self-play on Ray RLlib: what `python -m train --backend rllib --self-play
# --env DrubbleVolley-v0` trains (train/rllib/league.py; every key is checked there).
#
# One shared PPO module ("main") plays both sides of the PettingZoo form, each side
# seeing its own mirrored view. Per episode its opponent is the computer player
# (`computer_share`), itself (`self_share`) or one of the frozen snapshots of the pool
# (the rest; the computer while the pool is empty). A snapshot joins the pool every
# `snapshot_every` training iterations; the pool keeps the newest `pool_max`.
# Training stops after `n_timesteps` env steps or `max_minutes` of wall-clock,
# whichever comes first. `env_kwargs` are the training envs' (one-point games, as the
# SB3 self-play entry of selfplay.yml: the score entries are then held at 0, as
# drubble_gym.controllers.run_files.fixed_observation says for such a run); the
# observation statistics that the module normalizes with come from `stats_steps`
# steps of the computer player against itself with action noise, frozen for the run.
# The final evaluation plays `eval_games` whole games to 5 (env defaults) against the
# computer player at each of `eval_levels`, on seeds from `eval_first_seed`, which
# the training envs never reset with.
DrubbleVolley-v0:
  n_timesteps: 20000000
  max_minutes: 30
  env_kwargs: {points_to_win: 1}
  train_batch_size: 8000
  minibatch_size: 500
  num_epochs: 5
  lr: 3.0e-4
  gamma: 0.99
  lambda_: 0.95
  clip_param: 0.2
  vf_clip_param: 10.0
  entropy_coeff: 0.0
  fcnet_hiddens: [256, 256]
  fcnet_activation: tanh
  snapshot_every: 5
  pool_max: 8
  computer_share: 0.4
  self_share: 0.2
  computer_level: normal
  checkpoint_every: 10
  stats_steps: 20000
  eval_games: 20
  eval_first_seed: 100000
  eval_levels: [easy, normal, hard]
