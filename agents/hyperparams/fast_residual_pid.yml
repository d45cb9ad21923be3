# Residual PPO on the shipped robust cascade PID, from zero (beta = 0.3); otherwise as fast_residual.yml.
#   python scripts/train_residual.py --hyperparams fast_residual_pid --seeds 0-4 --out DIR
QuadAttitude-v0:
  algo: ppo
  max_wall_s: 120        # training wall-clock budget [s], learning-curve evaluations included
  env_kwargs:
    scenario: default
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: pid
        base_params: tuned
        beta: 0.3            # bounded authority: the correction is at most 0.3 of the full torque
        include_base_action: true
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term)
        fine_scale: 0.01     # tanh(error / 10 mrad) features
        action_history: 3    # the actions still in flight under latency
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 256
  n_timesteps: !!float 1.5e6   # the step budget; max_wall_s stops it earlier on a slower machine
  policy: 'agents.residual.ZeroInitMlpPolicy'   # zero output layer: the untrained agent is the base
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 32
  batch_size: 4096
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_3e-3
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
