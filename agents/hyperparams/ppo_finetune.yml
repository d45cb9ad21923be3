# Fine-tuning of a PPO agent trained on `default` with ppo_v1's observation (no past actions) on the
# domain-randomized `train` scenario, with twice the action authority (agents.warm_start absorbs the scale
# change exactly):
#   python scripts/train_ppo.py --hyperparams ppo_finetune --scenario train --init-from ppo_v1 --out runs/ppo_ft
QuadAttitude-v0:
  env_kwargs:
    scenario: train
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.wrappers.HistoryFeatures:
        integral_tau: 1.0
        fine_scale: 0.01
    - agents.wrappers.ScaledAction:
        scale: 0.4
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
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
