# rl-zoo3 layout: one entry per environment id. `bc` is a uvms_gym extension (behaviour cloning
# of the actor on the expert data before RL fine-tuning); rl-zoo3 ignores unknown env ids only.
uvms_gym/HoverConfig-v1:
  n_timesteps: 20000
  policy: MlpPolicy
  learning_rate: 0.0001
  buffer_size: 100000
  learning_starts: 500
  batch_size: 256
  gamma: 0.0            # one-step episodes: the return is the reward
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  noise_type: normal
  noise_std: 0.05
  policy_kwargs:
    net_arch: [64, 64]
  bc:
    epochs: 300
    min_updates: 3000  # at least this many Adam steps, whatever the dataset size (uvms_gym.train.policy.bc_epochs)
    batch_size: 256
    learning_rate: 0.001
