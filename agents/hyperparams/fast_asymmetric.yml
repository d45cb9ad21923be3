# Robust learned control from scratch in two minutes: PPO on the batched native vector env with an asymmetric
# actor-critic. The critic also sees the true state and the episode's draw (agents.asymmetric.PrivilegedObservation:
# true error, rates, disturbance torque, inertia, per-rotor c_T, rotor lag, latencies, sensor biases); the actor
# sees only the observation and the history features it computes itself, so the exported policy needs nothing a
# flight controller lacks. Training envs: `default`, `hard`, `default` with latency to 25 ms, `default` with step
# references. No imitation, no warm start, no classical base.
#   python scripts/train_ppo.py --hyperparams fast_asymmetric --seed S --out DIR
#   python scripts/train_ppo.py --hyperparams fast_asymmetric --seeds 0-4 --out DIR      # a training-seed study
# Mixture chosen on validation seeds 10000+ (docs/learning.md); 64x64 tanh actor (fits a flight controller).
# Budget: 3 M env steps, about what one seed trained alone reaches in 120 s on a 2-core machine.
QuadAttitude-v0:
  algo: ppo
  max_wall_s: 120        # training wall-clock budget [s], learning-curve evaluations included
  mix: ["hard:96", "default:48", "default:32"]   # of 256 envs; the other 80 on `default`
  mix_kwargs:                  # on top of the run's env_kwargs, per mix entry
    - {}                       # `hard`: rotor loss, +-30 % inertia, 2-10 / 4-15 ms latency, strong gusts
    - {disturbances: {latency: {actuation_s: [0.001, 0.025], sensing_s: [0.002, 0.026]}}}   # latency to 25 / 26 ms
    - {reference: {kind: steps}}                                                            # steps and doublets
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
