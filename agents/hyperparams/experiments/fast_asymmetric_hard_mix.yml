# The asymmetric critic on fast_robust.yml's mixture (128 of 256 envs on `hard`), a step on the way to
# fast_asymmetric.yml, which adds envs with a wider latency range and step references. 5-seed study in
# docs/learning.md: beats the PID on `default` and never crashes on `hard` in 5 of 5 seeds, but is worse than the PID
# in 6-8 robustness cells (latency beyond `hard`'s, steps, chirps).
#   python scripts/train_ppo.py --hyperparams agents/hyperparams/experiments/fast_asymmetric_hard_mix.yml --seeds 0-4 --out DIR
QuadAttitude-v0:
  algo: ppo
  max_wall_s: 120        # training wall-clock budget [s], learning-curve evaluations included
  mix: ["hard:128"]      # 128 of the 256 envs on `hard` (the same env_kwargs), the rest on `default`
  env_kwargs:
    scenario: default
    reward:
      angle_scale: 0.5
      smoothness_weight: 0.5   # 10x default: a chattering torque command costs
      effort_weight: 0.05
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
    - agents.asymmetric.PrivilegedObservation   # the critic's extra inputs (outermost); the actor's are zeroed
  n_envs: 256
  n_timesteps: !!float 3e6     # the step budget; max_wall_s stops it earlier on a slower machine
  policy: 'agents.asymmetric.AsymmetricActorCriticPolicy'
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
