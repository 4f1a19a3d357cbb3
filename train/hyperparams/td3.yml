# TD3 hyperparameters per env id (RL Baselines3 Zoo style, the keys of ppo.yml;
# noise_type: normal | ornstein-uhlenbeck and noise_std give the action noise,
# every other key is a TD3 argument). Trained on the native vector env through
# train/vec_env.py. Results and the runs behind them: train/hyperparams/sweeps.md.
Drubble-v0:
  n_timesteps: !!float 3e5
  n_envs: 8
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  learning_rate: !!float 1e-3
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: {net_arch: [256, 256]}
  eval_freq: 20000
  n_eval_episodes: 20
  eval_seed_start: 1000
  checkpoint_freq: 50000
