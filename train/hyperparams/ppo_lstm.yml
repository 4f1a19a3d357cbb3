# RecurrentPPO (sb3-contrib, MlpLstmPolicy) hyperparameters per env id: python -m train
# --algo ppo_lstm, the RL Baselines3 Zoo's name and file (hyperparams/ppo_lstm.yml). The
# keys that are not RecurrentPPO arguments are ppo.yml's (see its header). The policy is
# an LSTM on the (normalized) observation, then an MLP for the action and one for the
# value (policy_kwargs: lstm_hidden_size, n_lstm_layers, enable_critic_lstm,
# shared_lstm, net_arch); its state starts from zeros at each episode start, in
# training (the vector env's done flags), in the evaluations and wherever the run's
# policy is loaded (drubble_gym.controllers.PolicyController, the portable export).
# batch_size counts samples, cut by RecurrentPPO into sequences of at most n_steps.

# Drubble-v0: ppo.yml's entry (native vector env of 128 envs, 128 x 64 samples per
# rollout, 10 epochs of minibatches of 2048, lr lin_1e-3, no reward normalization) with
# a 64-unit LSTM for the actor and one for the critic in place of the mirror-symmetric
# MLP (the mirror does not reach through an LSTM), and smaller heads after it.
# Throughput against PPO's entry: train/hyperparams/sweeps.md ("A recurrent policy").
Drubble-v0: &drubble
  n_timesteps: !!float 3.6e6
  n_envs: 128
  vec_env: native  # train.sb3.vec_env.make_native_vec_env: all envs in one kernel
  policy: MlpLstmPolicy
  normalize: {norm_obs: true, norm_reward: false}
  n_steps: 64
  batch_size: 2048
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_1e-3
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {lstm_hidden_size: 64, enable_critic_lstm: true,
                  net_arch: {pi: [64], vf: [128]}, log_std_init: -1.0}
  eval_freq: 200000
  n_eval_episodes: 20
  eval_seed_start: 1000
  benchmark_eval_episodes: 100
  checkpoint_freq: 500000

# Drubble-v0, robust entry (python -m train --algo ppo_lstm --env Drubble-v0 --entry
# robust; its run in runs/Drubble-v0-robust): the entry above trained across the
# drubble-v1 protocol's axes with ppo.yml's robust ranges, each disturbance drawn per
# episode, on training seeds 10000.. (the memory of issue #21: a delay or a lag hidden
# from the current observation). Its runs and protocol scores: rppo_robust in
# train/hyperparams/sweeps.md ("A recurrent policy").
Drubble-v0/robust:
  <<: *drubble
  seed: 10000
  env_kwargs: {param_spread: [0, 0.2], observation_noise_std: [0, 0.03], action_delay: [0, 2],
               actuator_time_constant: [0, 0.04], torque_noise_mul: [0, 0.2],
               torque_noise_add: [0, 0.1], push_rate: [0, 1], push_impulse: [0, 50]}
