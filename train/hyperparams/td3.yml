# TD3 hyperparameters per env id (RL Baselines3 Zoo style, the keys of ppo.yml;
# noise_type: normal | ornstein-uhlenbeck and noise_std give the action noise,
# every other key is a TD3 argument). Trained on the native vector env through
# train/sb3/vec_env.py. Results and the runs behind them: train/hyperparams/sweeps.md.
# Measured (run t1 there): NOT learning in a short run. 180 s on the shared
# 2-core box (load average ~10): 43,136 steps (~5,000 gradient steps), return
# -1.2 on seeds 0..99 (zero action: 9.3). A starting point, not a tuned result.
Drubble-v0:
  n_timesteps: !!float 3e5
  n_envs: 8
  vec_env: native  # train.sb3.vec_env.make_native_vec_env
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  learning_rate: !!float 1e-3
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: {net_arch: [128, 128]}
  eval_freq: 20000
  n_eval_episodes: 20
  eval_seed_start: 1000
  checkpoint_freq: 50000
