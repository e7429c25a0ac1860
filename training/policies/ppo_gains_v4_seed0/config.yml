cdpr_env/CableRobot-v4:
  batch_size: 512
  clip_range: 0.2
  ent_coef: 0.0
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: 0.0003
  max_grad_norm: 0.5
  n_envs: 16
  n_epochs: 10
  n_steps: 256
  n_timesteps: 1000000.0
  normalize: '{''norm_obs'': True, ''norm_reward'': True}'
  policy: MlpPolicy
  policy_kwargs: dict(log_std_init=-1.5, net_arch=dict(pi=[64, 64], vf=[64, 64]))
