# PPO on CableRobot-v1, in rl-zoo3's hyperparameter layout (one key per env ID):
#   python -m rl_zoo3.train --algo ppo --env cdpr_env/CableRobot-v1 \
#       --gym-packages cdpr_env --conf-file training/hyperparams/ppo.yml
# training/train.py reads the same file and trains on the native vector env.
# log_std_init = -1.5 (std 0.22 instead of SB3's 1): exploration that does not
# sit on the corners of the [-1, 1] box from the first update.
cdpr_env/CableRobot-v1: &gains
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

cdpr_env/CableRobotResidual-v1: &residual
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

# v3 (v2's release limit, symlog observations): the same hyperparameters.
cdpr_env/CableRobot-v3: *gains
cdpr_env/CableRobotResidual-v3: *residual
# v4 (v3 with the widened boundary layer): the same hyperparameters.
cdpr_env/CableRobot-v4: *gains
cdpr_env/CableRobotResidual-v4: *residual
