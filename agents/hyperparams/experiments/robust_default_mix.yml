# An experiment (robust.yml without `train` in the mix, with the gain penalty): learned control from scratch that keeps its delay margin: the `fast` recipe (PPO on the batched native vector
# env, no imitation, no warm start, no classical base) with three additions aimed at the loop's gain:
# - the CAPS spatial gain penalty on the actor (agents.regularized.GainPenaltyPolicy): E||dmu/ds||^2, the
#   policy's feedback gain, is priced in the loss;
# - delay randomization: a third of the envs fly `default` with its actuation and sensing latency ranges widened
#   to 0-25 ms each, and the action history spans them;
# - margin-aware selection (agents.selection): the checkpoint with the best worst-case delay cell against the
#   PID, on validation seeds, is the result.
#   python scripts/train_ppo.py --hyperparams robust --seed S --out DIR
#   python scripts/train_ppo.py --hyperparams robust --seeds 0-4 --out DIR      # a training-seed study
QuadAttitude-v0:
  algo: ppo
  max_wall_s: 60         # training wall-clock budget [s], selection evaluations included
  mix: ["default:85"]    # of 256 envs; the other 171 on `default` as it is
  mix_kwargs:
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
  policy: 'agents.regularized.GainPenaltyPolicy'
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
  policy_kwargs: "dict(gain_penalty=0.01, gain_sigma=0.05, log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
