# Residual PPO on the robust PPN-PI, warm-started by imitating the robust cascade PID
# (scripts/train_residual.py --imitate pid; agents.imitation: the correction starts as (PID - PPN-PI) / beta),
# then trained on a mixture of default and train episodes (--mix train:4). beta 1: the PID saturates (|a| = 1)
# holding a rotor at 60 % where PPN-PI asks for ~0.2.
QuadAttitude-v0:
  env_kwargs:
    scenario: default
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: ppn_pi
        base_params: tuned
        beta: 1.0
        include_base_action: true
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term)
        fine_scale: 0.01     # tanh(error / 10 mrad) features
        action_history: 3    # a_{t-2..t-4}: the actions in flight under latency
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 12           # the shipped runs: --mix train:5 default:3 leaves 4 on --scenario
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_1e-4
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-3.5, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
