# PPO warm-started by imitating the shipped robust cascade PID (DAgger, agents.imitation), then refined on the
# batched native vector env with a small step size and exploration, so the policy stays near the loop it imitated:
# the PID's crossover, and with it most of its delay margin. Training envs as the earlier ppo_imitation runs, in
# proportion: `train` (wide randomization, 0-12 / 0-14 ms latency), `default` with 8-28 ms actuation latency, the
# rest `default`. In rl-zoo3's format; rl-zoo3 has no imitation step.
#   python scripts/train_ppo.py --hyperparams fast_imitation --imitate pid --seed S --out DIR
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
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0    # leaky angle-error integral (the I term)
        fine_scale: 0.01     # tanh(error / 10 mrad) features
        action_history: 3    # the actions still in flight under latency
    - agents.wrappers.ScaledAction:
        scale: 1.0           # full authority: the PID it imitates saturates holding a weak rotor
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
