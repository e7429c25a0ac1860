# PPO scheduling around the tuned constant (training/train.py --around fixed_gains).
# The tracking cost of a step depends far more on the episode's reference than
# on the gains, and step-to-step jitter of the gains costs tracking by itself,
# so: the agent acts every 0.2 s (agent_dt; the controller still runs at 1 kHz,
# 100 decisions per 20 s episode), large batches (64 envs x 128 steps), small
# steps (learning rate 1e-4, clip 0.1) and narrow exploration (std 0.14).
cdpr_env/CableRobot-v1:
  n_envs: 64
  n_timesteps: !!float 4e5
  env_kwargs:
    agent_dt: 0.2
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 128
  batch_size: 1024
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.1
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[128, 128]))"
