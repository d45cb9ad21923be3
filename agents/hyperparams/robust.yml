# Learned control from scratch, aimed at delay: the `fast` recipe (PPO on the batched native vector env, no
# imitation, no warm start, no classical base) with
# - delay randomization: a quarter of the envs fly `default` with its actuation and sensing latency ranges
#   widened to 0-25 ms each, and the action history spans them;
# - `train`'s wide randomization in 107 of the 256 envs (without it the policy crashes on `hard`:
#   experiments/robust_default_mix.yml);
# - margin-aware selection (agents.selection): the checkpoint with the best worst-case delay cell against the
#   PID, on validation seeds, is the result.
# The CAPS gain penalty (agents.regularized) is off: screened on seed 0 (validation seeds 10000..), 0.01 scored
# worse in every delay cell than 0 (experiments/robust_gain_penalty.yml).
#   python scripts/train_ppo.py --hyperparams robust --seed S --out DIR
#   python scripts/train_ppo.py --hyperparams robust --seeds 0-4 --out DIR      # a training-seed study
QuadAttitude-v0:
  algo: ppo
  max_wall_s: 60         # training wall-clock budget [s], selection evaluations included
  mix: ["train:107", "default:64"]   # of 256 envs; the other 85 on `default` as it is
  mix_kwargs:
    - {}
    - {disturbances: {latency: {enabled: true, actuation_s: [0.0, 0.025], sensing_s: [0.0, 0.025]}}}
  select: {every: 500000, episodes: 8}
  env_kwargs:
    scenario: default
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term)
        fine_scale: 0.01     # tanh(error / 10 mrad) features
        action_history: 5    # 5 x 10 ms: spans the widest delay drawn (25 ms on each side)
    - agents.wrappers.ScaledAction:
        scale: 1.0           # full authority
    - agents.wrappers.PrecisionReward:
        sigma: 0.02
        weight: 1.0
  n_envs: 256
  n_timesteps: !!float 4e6   # the step budget; max_wall_s stops it earlier on a slower machine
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
