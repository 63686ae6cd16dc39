# rl-zoo3 layout: one entry per environment id; `bc` as in valveturn_ppo.yml. With --demos the expert
# transitions also go into the replay buffer.
uvms_gym/ValveTurn-v1:
  n_timesteps: 300000
  policy: MlpPolicy
  learning_rate: 0.0003
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  noise_type: normal
  noise_std: 0.1
  policy_kwargs:
    net_arch: [64, 64]
  bc:
    epochs: 50
    batch_size: 256
    learning_rate: 0.001
