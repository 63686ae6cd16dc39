uvms_gym/HoverConfig-v1:
  n_timesteps: 20000
  policy: MlpPolicy
  learning_rate: 0.0001
  n_steps: 1024
  batch_size: 256
  n_epochs: 5
  gamma: 0.0
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
  bc:
    epochs: 300
    min_updates: 3000  # at least this many Adam steps, whatever the dataset size (uvms_gym.train.policy.bc_epochs)
    batch_size: 256
    learning_rate: 0.001
