# SAC on CableRobot-v1, in rl-zoo3's hyperparameter layout (see ppo.yml).
cdpr_env/CableRobot-v1: &gains
  n_envs: 4
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(log_std_init=-2, net_arch=[256, 256])"

cdpr_env/CableRobotResidual-v1: &residual
  n_envs: 4
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(log_std_init=-2, net_arch=[256, 256])"

# v3 (v2's release limit, symlog observations): the same hyperparameters.
cdpr_env/CableRobot-v3: *gains
cdpr_env/CableRobotResidual-v3: *residual
# v4 (v3 with the widened boundary layer): the same hyperparameters.
cdpr_env/CableRobot-v4: *gains
cdpr_env/CableRobotResidual-v4: *residual
