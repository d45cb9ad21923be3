# Residual PPO on the tuned INDI, robust_residual_pid's recipe with only the base changed (the same zero-init
# correction, beta 0.3, CAPS gain penalty, delay randomization in a third of the envs and margin-aware selection):
# what learning adds on top of the classical law that already estimates the disturbance.
#   .venv/bin/python scripts/train_residual.py --hyperparams experiments/robust_residual_indi --seeds 0-4 --out DIR
QuadAttitude-v0:
  algo: ppo
  max_wall_s: 120        # training wall-clock budget [s], selection evaluations included
  mix: ["default:85"]    # of 256 envs; the other 171 on `default` as it is
  mix_kwargs:
    - {disturbances: {latency: {enabled: true, actuation_s: [0.0, 0.025], sensing_s: [0.0, 0.025]}}}
  select: {every: 500000, episodes: 8}
  env_kwargs:
    scenario: default
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: indi
        base_params: tuned
        beta: 0.3            # bounded authority: the correction is at most 0.3 of the full torque
        include_base_action: true
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term)
        fine_scale: 0.01     # tanh(error / 10 mrad) features
        action_history: 5    # 5 x 10 ms: spans the widest delay drawn (25 ms on each side)
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 256
  n_timesteps: !!float 1.5e6   # the step budget; max_wall_s stops it earlier on a slower machine
  policy: 'agents.regularized.ZeroInitGainPenaltyPolicy'   # zero output layer, priced feedback gain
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
  policy_kwargs: "dict(gain_penalty=0.01, gain_sigma=0.05, log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
