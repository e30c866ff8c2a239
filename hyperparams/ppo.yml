# rl-zoo3 hyperparameters for both bicycle-env ids: the settings of train.py's
# PPOSettings (8 envs x 512 steps, 64x64 MlpPolicy, log_std_init -1, learning rate
# 3e-4 decaying linearly to 0, observation and reward normalisation).
# python -m rl_zoo3.train --algo ppo --env BicyclePlanar-v0 --gym-packages bicycle_env \
#     --conf-file hyperparams/ppo.yml
BicyclePlanar-v0: &bicycle-ppo
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'gamma': 0.99}"
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  learning_rate: lin_3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0)"

BicyclePlanarNonlinear-v0:
  <<: *bicycle-ppo
