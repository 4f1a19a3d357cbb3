# SAC hyperparameters per env id (RL Baselines3 Zoo style, the keys of ppo.yml;
# every other key is a SAC argument). Trained on the native vector env through
# train/sb3/vec_env.py. Results and the runs behind them: train/hyperparams/sweeps.md.
# Measured (run s1 there): NOT yet learning. 125 s on the shared 2-core box
# (load average ~10) gave 13,312 steps, about 2,000 gradient steps (60 ms each
# under that load), and a return of 10.9 on seeds 0..99 (zero action: 9.3).
# SAC's per-sample cost makes it the slowest of the four here; these settings
# are the starting point, not a tuned result.
Drubble-v0:
  n_timesteps: !!float 3e5
  n_envs: 8
  vec_env: native  # train.sb3.vec_env.make_native_vec_env
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  learning_rate: !!float 1e-3
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.02
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2
  policy_kwargs: {net_arch: [256, 256]}
  eval_freq: 20000
  n_eval_episodes: 20
  eval_seed_start: 1000
  checkpoint_freq: 50000
