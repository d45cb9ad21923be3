# Learned control from scratch in two minutes: PPO on the batched native vector env, no imitation, no warm start,
# no classical base; the policy sees the observation plus the history features it computes itself.
#   python scripts/train_ppo.py --hyperparams fast --seed S --out DIR
#   python scripts/train_ppo.py --hyperparams fast --seeds 0-4 --out DIR      # a training-seed study
# Recipe chosen on validation seeds 10000+ (docs/learning.md); 64x64 tanh actor (fits a flight controller).
QuadAttitude-v0:
  algo: ppo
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
  n_envs: 256
  n_timesteps: !!float 1.5e6   # the step budget; max_wall_s stops it earlier on a slower machine
  policy: 'MlpPolicy'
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
