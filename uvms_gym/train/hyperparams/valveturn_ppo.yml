# rl-zoo3 layout: one entry per environment id. `bc` is a uvms_gym extension (behaviour cloning of
# the actor on the `--demos` expert episodes before RL); rl-zoo3 ignores it.
uvms_gym/ValveTurn-v1:
  n_timesteps: 1000000
  policy: MlpPolicy
  learning_rate: 0.0003
  n_steps: 1024         # per worker
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0  # std 0.37 of the unit action: exploration that does not undo behaviour cloning at once
  bc:
    epochs: 50
    batch_size: 256
    learning_rate: 0.001
