# RLlib PPO settings per env id (python -m train --backend rllib --env ID), the RLlib
# counterpart of ppo.yml; <env id>/<name> is another entry of that env (--entry NAME).
# Keys missing from an entry take DEFAULTS of train/rllib/backend.py. Every key can be
# overridden with --hyperparams key=value (values parsed as YAML). The keys:
#   n_timesteps, train_batch_size (env steps per iteration), minibatch_size, num_epochs,
#   lr (a number or lin_<x>: linear from x to 0 over n_timesteps), gamma, lambda_,
#   clip_param, vf_clip_param, vf_loss_coeff, entropy_coeff, use_kl_loss, kl_coeff,
#   kl_target, grad_clip                      PPOConfig.training's
#   normalize        observations through RLlib's MeanStdFilter (SB3's VecNormalize)
#   vec_env          native: every EnvRunner steps its envs in the package's vector env
#                    (one compiled kernel); sync: Gymnasium's SyncVectorEnv
#   num_envs_per_env_runner, rollout_fragment_length
#   module           {pi, vf, activation, log_std_init}: train.rllib.modules.
#                    SeparateMLPModule (SB3's MlpPolicy); without it, RLlib's default
#                    model from fcnet_hiddens, fcnet_activation, vf_share_layers,
#                    free_log_std
#   env_kwargs, checkpoint_every (iterations),
#   benchmark_eval_episodes  at every checkpoint, the policy from the benchmark seeds
#                    0..N-1 (evaluations.csv; for the record, never for choosing)

# Drubble-v0: the SB3 entry's choices where RLlib has them (ppo.yml's Drubble-v0 before
# its mirror-symmetric policy, which needs the normalization inside the policy: RLlib's
# MeanStdFilter runs in the EnvRunner's connector, outside the module): 128 envs in the
# native vector env, 128 x 64 samples per iteration, 10 epochs of minibatches of 2048,
# lr linear from 1e-3, separate pi [128, 128] and vf [256, 256] networks, a free log std
# from -1, the global gradient norm clipped at 0.5, value loss weighted 0.5, no KL term.
Drubble-v0:
  n_timesteps: !!float 2.6e6
  vec_env: native
  num_envs_per_env_runner: 128
  train_batch_size: 8192
  minibatch_size: 2048
  num_epochs: 10
  lr: lin_1e-3
  gamma: 0.99
  lambda_: 0.95
  clip_param: 0.2
  vf_clip_param: 1000.0
  vf_loss_coeff: 0.5
  entropy_coeff: 0.0
  use_kl_loss: false
  grad_clip: 0.5
  normalize: true
  module: {pi: [128, 128], vf: [256, 256], activation: tanh, log_std_init: -1.0}
  checkpoint_every: 10
  benchmark_eval_episodes: 100

# DrubbleJuggle-v0: sparse bounces alone give PPO almost no signal (as for ppo.yml)
DrubbleJuggle-v0:
  env_kwargs: {shaping: true}
  gamma: 0.995
  fcnet_hiddens: [128, 128]
  n_timesteps: !!float 2e6
