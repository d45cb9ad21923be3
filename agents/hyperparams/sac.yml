# SAC with ppo.yml's wrappers (off-policy, one gradient step per vector step of 8 envs).
#   python scripts/train_ppo.py --algo sac --hyperparams sac --scenario train --out runs/sac
QuadAttitude-v0:
  env_kwargs:
    scenario: train
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0
        fine_scale: 0.01
        action_history: 3
    - agents.wrappers.ScaledAction:
        scale: 0.4            # 0.2 cannot hold a rotor at 60 %: its roll torque is ~0.21 of the authority
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 8
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: !!float 7.3e-4
  buffer_size: 500000
  batch_size: 256
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.98
  tau: 0.02
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[64, 64])"
