# Residual PPO on the shipped robust PPN-PI, warm-started by imitating the robust cascade PID (DAgger: the
# correction starts as (PID - PPN-PI) / beta), then refined as fast_imitation is: small step size and exploration,
# latency-randomized envs, delay-aware selection.
#   python scripts/train_residual.py --hyperparams fast_residual_imitation --imitate pid --seed S --out DIR
QuadAttitude-v0:
  algo: ppo
  max_wall_s: 600        # a wall-clock cap [s] (imitation and selection included); the step budget ends it first
  mix: ["train:107", "default:64"]   # of 256 envs; the other 85 on `default`
  mix_kwargs:
    - {}
    - {disturbances: {latency: {actuation_s: [0.008, 0.028], sensing_s: [0.002, 0.016]}}}
  select: {every: 500000, episodes: 8}   # keep the best worst-case delay cell (agents.selection)
  env_kwargs:
    scenario: default
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: ppn_pi
        base_params: tuned
        beta: 1.0            # the PID it imitates saturates (|a| = 1) where PPN-PI asks for ~0.2
        include_base_action: true
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term)
        fine_scale: 0.01     # tanh(error / 10 mrad) features
        action_history: 3    # the actions still in flight under latency
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 256
  n_timesteps: !!float 7e6   # the delay cells keep improving to ~6.5 M steps (seed 0, validation seeds)
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 32
  batch_size: 4096
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-3.5, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
