# RecurrentPPO (sb3-contrib, LSTM actor and critic) with ppo.yml's wrappers.
#   python scripts/train_ppo.py --algo recurrent_ppo --hyperparams recurrent_ppo --scenario train --out runs/rppo
QuadAttitude-v0:
  env_kwargs:
    scenario: train        # the domain-randomized preset (quad_attitude_env.scenarios._train)
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term); measured: 0.424 -> 0.390 deg
        fine_scale: 0.01     # tanh(error / 10 mrad) features; measured with the integral: 0.390 -> 0.290 deg
        action_history: 3    # a_{t-2..t-4}: the actions still in flight under up to 26 ms of latency
    - agents.wrappers.ScaledAction:
        scale: 0.4            # 0.2 cannot hold a rotor at 60 %: its roll torque is ~0.21 of the authority
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 8
  n_timesteps: !!float 3e6
  policy: 'MlpLstmPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 512
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_7e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.2, lstm_hidden_size=64, net_arch=dict(pi=[64], vf=[64]), activation_fn=nn.Tanh)"
