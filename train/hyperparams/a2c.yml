# A2C hyperparameters per env id (RL Baselines3 Zoo style, the keys of ppo.yml;
# every other key is an A2C argument). Trained on the native vector env through
# train/sb3/vec_env.py. Results and the runs behind them: train/hyperparams/sweeps.md.
# Measured (run a1 there, n_timesteps 3e6 with a 180 s limit): 1.8M steps in
# 180 s of training on the shared 2-core box (load average ~9), return 368 at
# 135 s and 354 at 180 s on seeds 0..99 (LQR 458.0). The cheapest learner per
# sample of the four (one gradient step per 64 x 16 samples).
Drubble-v0:
  n_timesteps: !!float 5e6
  n_envs: 64
  vec_env: native  # train.sb3.vec_env.make_native_vec_env
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 16
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_7e-4
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_rms_prop: true
  normalize_advantage: false
  policy_kwargs: {net_arch: {pi: [128, 128], vf: [256, 256]}, log_std_init: -1.0, ortho_init: false}
  eval_freq: 100000
  n_eval_episodes: 20
  eval_seed_start: 1000
  checkpoint_freq: 500000
