# rl-zoo3 hyperparameters for both bicycle-env ids: the settings of train.py's
# PPOSettings (64 envs x 64 steps, minibatches of 2,048, 4 epochs, 64x64 MlpPolicy,
# log_std_init -1, learning rate 3e-4 decaying linearly to 0, observation and reward
# normalisation). rl-zoo3 steps the 64 envs one by one in SB3's DummyVecEnv, where
# train.py steps them in one call of the native vector env, so it trains slower.
# python -m rl_zoo3.train --algo ppo --env BicyclePlanar-v0 --gym-packages bicycle_env \
#     --conf-file hyperparams/ppo.yml
BicyclePlanar-v0: &bicycle-ppo
  n_envs: 64
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True, 'gamma': 0.99}"
  n_steps: 64
  batch_size: 2048
  n_epochs: 4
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
