# residual.yml with beta 0.3 (three times the correction authority) (the beta comparison of docs/learning.md).
QuadAttitude-v0:
  env_kwargs:
    scenario: train        # the domain-randomized preset (quad_attitude_env.scenarios._train)
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: ppn_pi
        base_params: tuned
        beta: 0.3
        include_base_action: true
    - agents.wrappers.HistoryFeatures:
        action_history: 3    # a_{t-2..t-4}: the actions still in flight under up to 26 ms of latency
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 8
  n_timesteps: !!float 3e6
  policy: 'agents.residual.ZeroInitMlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_7e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
