# SAC with the inputs and wall-clock budget of fast.yml (the method table's off-policy entry).
#   python scripts/train_ppo.py --hyperparams fast_sac --seeds 0-4 --out DIR
QuadAttitude-v0:
  algo: sac
  max_wall_s: 120        # training wall-clock budget [s], learning-curve evaluations included
  env_kwargs:
    scenario: default
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term)
        fine_scale: 0.01     # tanh(error / 10 mrad) features
        action_history: 3    # the actions still in flight under latency
    - agents.wrappers.ScaledAction:
        scale: 1.0           # full authority
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 32
  n_timesteps: !!float 1e8   # the wall-clock budget ends the run
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  buffer_size: 1000000
  learning_starts: 10000
  batch_size: 512
  train_freq: 1
  gradient_steps: 8          # 8 updates per 32 transitions
  gamma: 0.98
  tau: 0.01
  learning_rate: !!float 1e-3
  ent_coef: auto
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[64, 64])"
