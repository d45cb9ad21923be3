# Fine-tuning of a residual agent trained on `default` (residual_v1 observation layout) on the domain-randomized
# `train` scenario:
#   python scripts/train_residual.py --hyperparams residual_finetune --scenario train --init-from residual_v1 --out runs/residual_ft
QuadAttitude-v0:
  env_kwargs:
    scenario: train
    reward:
      angle_scale: 0.5
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: ppn_pi
        base_params: tuned
        beta: 0.1
        include_base_action: true
    - agents.wrappers.HistoryFeatures:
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
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
